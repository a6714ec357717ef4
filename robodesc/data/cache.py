"""Per-episode image caches beside the dataset: frozen-backbone region features and raw start/end frames.

Both are computed once for every episode of a dataset and written as one safetensors file::

    <root>/cache/robodesc/efficientnet_lite0_160px-<fingerprint>.safetensors   regions (N, 2*25, 1280) f16
    <root>/cache/robodesc/frames_128px-<fingerprint>.safetensors               frames (N, 2, 3, S, S) uint8

``<fingerprint>`` hashes ``meta/info.json`` and every ``meta/episodes`` parquet file, and the size and
modification time of every data and video file, so re-recording, extending, editing or damaging a dataset
gives a new name and the stale file is never read. Regions are stored as float16 (EfficientNet-Lite0
features are ReLU6 outputs in [0, 6], where float16 keeps ~3 decimals) to halve the size: 10k episodes take
1.3 GB instead of 2.6 GB.
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Callable
from pathlib import Path

import torch
import torch.nn.functional as F  # noqa: N812
from safetensors.torch import load_file, save_file
from torch import Tensor
from tqdm import tqdm

from dataset_builder.features import OBS_IMAGE
from robodesc.data.episodes import EpisodeIndex

logger = logging.getLogger(__name__)

CACHE_SUBDIR = Path("cache") / "robodesc"
CACHE_VERSION = "1"  # bump when the content of a cache file changes for the same dataset


def dataset_fingerprint(meta_dir: str | Path) -> str:
    """Fingerprint of a dataset's content (16 hex digits), the key of its cache files.

    Hashes the bytes of ``meta/info.json`` and of every ``meta/episodes`` parquet file, and the path,
    size and modification time of every file under ``data/`` and ``videos/``: a re-recorded, extended,
    edited or damaged (truncated) dataset gets another name, and a stale cache is never read. Hashing
    the videos' bytes would read gigabytes at every load.

    Args:
        meta_dir: The dataset's ``meta`` folder.

    Returns:
        The fingerprint.

    Raises:
        FileNotFoundError: If ``meta/info.json`` is missing.
    """
    meta_dir = Path(meta_dir)
    root = meta_dir.parent
    h = hashlib.sha256(CACHE_VERSION.encode())
    for path in [meta_dir / "info.json", *sorted((meta_dir / "episodes").rglob("*.parquet"))]:
        h.update(str(path.relative_to(meta_dir)).encode())
        h.update(path.read_bytes())
    for folder in ("data", "videos"):
        for path in sorted(p for p in (root / folder).rglob("*") if p.is_file()):
            st = path.stat()
            h.update(f"{path.relative_to(root)}\0{st.st_size}\0{st.st_mtime_ns}\0".encode())
    return h.hexdigest()[:16]


def cache_dir_of(index: EpisodeIndex) -> Path:
    """Where the caches of ``index``'s dataset live."""
    return Path(index.config.cache_dir) if index.config.cache_dir else index.root / CACHE_SUBDIR


def cache_path(index: EpisodeIndex, name: str) -> Path:
    """Cache file of kind ``name`` (e.g. ``efficientnet_lite0_160px``) for ``index``'s dataset."""
    return cache_dir_of(index) / f"{name}-{dataset_fingerprint(index.meta_dir)}.safetensors"


def _episode_frames(index: EpisodeIndex, dataset_pos: int, size: int | None) -> Tensor:
    frames = index.frames(dataset_pos)  # (2, 3, H, W) uint8
    if size is not None and frames.shape[-2:] != (size, size):
        frames = F.interpolate(frames.float(), size=(size, size), mode="bilinear", antialias=True)
        frames = frames.round().clamp(0, 255).to(torch.uint8)
    return frames


def _full_index(index: EpisodeIndex) -> EpisodeIndex:
    """An index over every episode of the dataset (caches cover all of them, whatever the selection)."""
    return index if index.config.episodes is None else index.with_episodes(None)


def load_or_build(
    index: EpisodeIndex,
    name: str,
    key: str | None,
    build: Callable[[EpisodeIndex, bool], Tensor | dict[str, Tensor]],
    progress: bool,
) -> dict[str, Tensor]:
    """The cache file's tensors of the full dataset, building the file if needed.

    ``build`` gives one tensor (stored under ``key``) or, with ``key=None``, a dict of tensors whose first
    dimension runs over every episode of the dataset. Returns them with ``episode_index`` beside.
    """
    path = cache_path(index, name)
    full = _full_index(index)
    if path.is_file():
        data = load_file(path)
        logger.info("Loaded %s cache %s", name, path)
    else:
        logger.info("Building %s cache for %d episodes of %s", name, len(full), index.config.name)
        values = build(full, progress)
        data = (values if key is None else {key: values}) | {
            "episode_index": torch.tensor(full.episode_ids, dtype=torch.int64)
        }
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            save_file(data, tmp, metadata={"dataset": index.config.name, "kind": name})
            tmp.chmod(0o644)
            tmp.replace(path)  # atomic: a concurrent reader sees the old or the complete new file
            logger.info("Wrote %s", path)
        except OSError as e:  # read-only dataset folder: keep the features in memory only
            logger.warning("Could not write the cache %s (%s); set `cache_dir` to keep it.", path, e)
    return data


def cache_rows(data: dict[str, Tensor], index: EpisodeIndex, name: str = "cache") -> Tensor:
    """Rows of a cache's tensors that hold ``index``'s selected episodes, in its order.

    Raises:
        RuntimeError: The cache lacks a selected episode.
    """
    position = {int(e): p for p, e in enumerate(data["episode_index"].tolist())}
    missing = [e for e in index.episode_ids if e not in position]
    if missing:
        raise RuntimeError(f"The {name} cache lacks episodes {missing[:5]}; delete it to rebuild.")
    return torch.tensor([position[e] for e in index.episode_ids], dtype=torch.long)


def _selected(index: EpisodeIndex, name: str, key: str, build, progress: bool) -> Tensor:
    data = load_or_build(index, name, key, build, progress)
    return data[key].index_select(0, cache_rows(data, index, name))


def load_frames(index: EpisodeIndex, size: int | None = None, progress: bool = True) -> Tensor:
    """Start and end frames of every selected episode, from the cache (built on first use).

    Args:
        index: The episodes.
        size: Square side to resize to (default: the dataset's own size).
        progress: Show a progress bar while building.

    Returns:
        (N, 2, 3, S, S) uint8, in the order of ``index``.
    """

    def build(full: EpisodeIndex, progress: bool) -> Tensor:
        bar = tqdm(range(len(full)), desc="decoding frames", unit="ep", disable=not progress)
        return torch.stack([_episode_frames(full, i, size) for i in bar])

    side = size or int(index.features[OBS_IMAGE]["shape"][0])
    return _selected(index, f"frames_{side}px", "frames", build, progress)


def load_regions(
    index: EpisodeIndex, image_size: int = 160, batch_size: int = 32, progress: bool = True
) -> Tensor:
    """Frozen EfficientNet-Lite0 region features of every selected episode (cache built on first use).

    Args:
        index: The episodes.
        image_size: Backbone input side (160 px -> 5 x 5 regions per image).
        batch_size: Episodes per backbone forward pass while building.
        progress: Show a progress bar while building.

    Returns:
        (N, 2 * grid**2, 1280) float16: start-image regions, then end-image regions.
    """

    def build(full: EpisodeIndex, progress: bool) -> Tensor:
        from robodesc.data.regions import EfficientNetLite0Regions

        net = EfficientNetLite0Regions(image_size=image_size)
        out = []
        starts = range(0, len(full), batch_size)
        for s in tqdm(starts, desc="region features", unit="batch", disable=not progress):
            frames = torch.cat(
                [full.frames(i) for i in range(s, min(s + batch_size, len(full)))]
            )  # (2b, 3, H, W)
            regions = net.extract(frames)  # (2b, 25, 1280)
            out.append(regions.reshape(-1, 2 * net.n_regions, net.out_dim).half())  # (b, 50, 1280)
        return torch.cat(out)

    return _selected(index, f"efficientnet_lite0_{image_size}px", "regions", build, progress)
