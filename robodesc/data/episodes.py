"""Per-episode view of a robodesc LeRobotDataset: joint trace, first/last frame, captions and tags.

``EpisodeIndex`` reads everything that is small once (``meta/episodes``, the per-episode string features and
the whole ``observation.state`` column, straight from the parquet without touching the videos) and decodes
only the two frames of an episode, on request (``robodesc.data.video``).

Example:
    >>> index = EpisodeIndex.load(DatasetConfig(root="data/robodesc"))  # doctest: +SKIP
    >>> index.joints(0).shape, index.captions(0)[0] == index.tasks[0]  # doctest: +SKIP
    (torch.Size([131, 14]), True)
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field, replace
from enum import StrEnum
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from dataset_builder.dataset_files import missing_files_message
from dataset_builder.features import CAPTIONS, LANGUAGE_PERSISTENT, OBS_IMAGE, OBS_STATE, SEED, TAGS
from robodesc.data.local import LocalFrames
from robodesc.data.video import default_backend

logger = logging.getLogger(__name__)

# Features every robodesc captioning dataset must carry (the task string is lerobot's own).
REQUIRED_FEATURES = (OBS_STATE, TAGS, CAPTIONS, SEED)


class DatasetFormatError(ValueError):
    """A dataset that is missing, not a LeRobotDataset, or lacks the features robodesc needs."""


class JointSampling(StrEnum):
    """How a joint trace of any length becomes the model's fixed ``n_joint_steps``."""

    # Linear interpolation over time; first and last state are kept exactly.
    RESAMPLE = "resample"
    # Keep the trace at the dataset's rate, repeat the last state to fill (truncate longer traces).
    PAD = "pad"


@dataclass
class DatasetConfig:
    """Where a dataset comes from: a local LeRobotDataset folder or a Hub repo id.

    Attributes:
        root: Local dataset folder (the ``--root`` of ``dataset_builder.record``). When set, nothing is
            downloaded.
        repo_id: Hub dataset id; with ``root`` unset, loaded from ``$HF_LEROBOT_HOME/<repo_id>`` or the Hub.
        episodes: Episode indices to use; None means all.
        revision: Hub revision (branch, tag or commit) for ``repo_id``.
        video_backend: Video decoder, "torchcodec" (the default where installed) or "pyav" (always there).
        cache_dir: Folder of the frozen-backbone feature cache; default ``<root>/cache/robodesc``.
    """

    # Local dataset folder (a LeRobotDataset root); takes precedence over the Hub.
    root: str | None = None
    # Hub dataset repo id, used when `root` is unset.
    repo_id: str | None = None
    # Episode indices to use (default: all).
    episodes: list[int] | None = None
    # Hub revision of `repo_id`.
    revision: str | None = None
    # Video decoding backend: "torchcodec" (default where installed) or "pyav".
    video_backend: str = field(default_factory=default_backend)
    # Feature cache folder (default: <root>/cache/robodesc).
    cache_dir: str | None = None

    def __post_init__(self) -> None:
        if self.root is None and self.repo_id is None:
            raise ValueError(
                "A dataset needs `root` (a local folder) or `repo_id` (a Hub dataset). Got neither."
            )
        if self.video_backend not in ("pyav", "torchcodec"):
            raise ValueError(f"`video_backend` must be 'pyav' or 'torchcodec'. Got {self.video_backend!r}.")
        if self.episodes is not None and (
            not self.episodes or any(not isinstance(e, int) or e < 0 for e in self.episodes)
        ):
            raise ValueError(
                f"`episodes` must be a non-empty list of episode indices. Got {self.episodes!r}."
            )

    @property
    def name(self) -> str:
        """How error messages and results name this dataset."""
        return str(self.root) if self.root is not None else str(self.repo_id)


def resample_joints(
    trace: Tensor, n_steps: int, mode: JointSampling | str = JointSampling.RESAMPLE
) -> Tensor:
    """Bring a joint trace to a fixed length.

    Args:
        trace: (T, D) states of one episode.
        n_steps: Output length.
        mode: "resample" (linear interpolation, endpoints kept) or "pad" (repeat the last state; a longer
            trace is truncated, so its end is lost).

    Returns:
        (n_steps, D) float32.
    """
    trace = trace.float()
    length = trace.shape[0]
    if length == 0:
        raise ValueError("Cannot resample an empty joint trace.")
    if JointSampling(mode) == JointSampling.PAD:
        if length >= n_steps:
            return trace[:n_steps].clone()
        return torch.cat([trace, trace[-1:].expand(n_steps - length, -1)])  # (n_steps, D)
    if length == 1:
        return trace.expand(n_steps, -1).clone()
    out = F.interpolate(trace.T[None], size=n_steps, mode="linear", align_corners=True)  # (1, D, n_steps)
    return out[0].T.contiguous()  # (n_steps, D)


class EpisodeIndex:
    """Metadata, joint traces, captions and tags of a dataset's episodes; frames decoded on demand.

    Build it with ``EpisodeIndex.load``. Positions ``i`` run over the selected episodes; ``episode_ids[i]`` is
    the dataset's own episode index.

    Attributes:
        config: Where the dataset came from.
        root: Local folder of the dataset.
        fps: Frame rate.
        features: The dataset's feature schema (``meta/info.json``).
        episode_ids: Dataset episode index of each position.
        tasks: Canonical sentence of each episode (lerobot's ``task``).
        paraphrases: The 4 paraphrases of each episode.
        tags: Tags of each episode, as the JSON string stored in the dataset.
        seeds: The seed that regenerates each episode (``episode.seed``).
    """

    def __init__(
        self, config: DatasetConfig, dataset: object, required: tuple[str, ...] = REQUIRED_FEATURES
    ) -> None:
        self.config = config
        self._ds = dataset
        self._required = required
        meta = dataset.meta
        self.root = Path(dataset.root)
        self.fps = int(meta.fps)
        self.features = dict(meta.features)
        _check_features(self.features, config.name, required)
        episodes = meta.episodes
        total = len(episodes)
        wanted = list(range(total)) if config.episodes is None else list(config.episodes)
        bad = [e for e in wanted if not 0 <= e < total]
        if bad:
            raise DatasetFormatError(
                f"Dataset {config.name} has episodes 0..{total - 1}; `episodes` asks for {bad[:10]}."
            )
        if not wanted:
            raise DatasetFormatError(f"Dataset {config.name} has no episodes.")
        self.episode_ids = wanted
        ep_rows = [episodes[e] for e in wanted]
        index_col = self._column("index").to_numpy()  # column access decodes no video
        starts = np.searchsorted(index_col, [r["dataset_from_index"] for r in ep_rows])
        self._starts = starts.astype(np.int64)
        self._lengths = np.array([r["length"] for r in ep_rows], dtype=np.int64)
        ep_col = self._column("episode_index").to_numpy()
        for e, s, n in zip(wanted, self._starts, self._lengths, strict=True):
            if s + n > len(ep_col) or ep_col[s] != e or ep_col[s + n - 1] != e:
                raise DatasetFormatError(
                    f"Dataset {config.name}: rows of episode {e} are not where meta says."
                )
        states = _fixed_list_to_numpy(self._column(OBS_STATE))  # (N_frames, 14)
        self._states = torch.from_numpy(states)
        self._timestamps = self._column("timestamp").to_numpy()
        first_rows = self._starts.tolist()
        # an unlabeled dataset (`required`) may lack the language features
        tags, seeds, captions = (self._column(k) for k in (TAGS, SEED, CAPTIONS))
        self.tags: list[str] = [tags[r].as_py() if tags is not None else "" for r in first_rows]
        seeds = seeds.to_numpy() if seeds is not None else np.full(len(index_col), -1)
        self.seeds: list[int] = [int(np.asarray(seeds[r]).reshape(-1)[0]) for r in first_rows]
        self.paraphrases: list[list[str]] = [
            json.loads(captions[r].as_py() or "[]") if captions is not None else [] for r in first_rows
        ]
        self.tasks: list[str] = [_first_task(r["tasks"]) for r in ep_rows]
        self._video_key = OBS_IMAGE if OBS_IMAGE in meta.video_keys else None
        self._video = (
            [
                (self.root / meta.get_video_file_path(e, OBS_IMAGE), r[f"videos/{OBS_IMAGE}/from_timestamp"])
                for e, r in zip(wanted, ep_rows, strict=True)
            ]
            if self._video_key
            else None
        )

    @classmethod
    def load(cls, config: DatasetConfig, required: tuple[str, ...] = REQUIRED_FEATURES) -> EpisodeIndex:
        """Open a dataset (local folder or Hub) and index its episodes.

        ``required`` names the features it must carry (an annotator reads unlabeled ones: the state only).

        Raises:
            DatasetFormatError: If the folder does not exist, is not a LeRobotDataset, or lacks a robodesc
                feature (the message names the dataset and the missing keys).
        """
        from lerobot.datasets import LeRobotDataset

        repo_id = config.repo_id
        if config.root is not None:
            root = Path(config.root)
            if not root.is_dir():
                raise DatasetFormatError(f"Dataset root {root} does not exist.")
            info = root / "meta" / "info.json"
            if not info.is_file():
                raise DatasetFormatError(f"Dataset root {root} is not a LeRobotDataset: no meta/info.json.")
            try:
                features = json.loads(info.read_text(encoding="utf-8"))["features"]
            except (ValueError, KeyError, TypeError) as e:
                raise DatasetFormatError(
                    f"Dataset root {root}: meta/info.json has no readable features ({e})."
                ) from e
            # before lerobot, whose errors would not name the feature
            _check_features(features, config.name, required)
            missing = missing_files_message(root)  # else lerobot reports the Hub, not the file
            if missing is not None:
                raise DatasetFormatError(f"Dataset {missing}")
            repo_id = repo_id or f"local/{root.name}"
        try:
            if config.root is not None and features.get(OBS_IMAGE, {"dtype": "video"})["dtype"] == "video":
                ds = LocalFrames.open(repo_id, Path(config.root), REQUIRED_FEATURES, config.revision)
            else:  # a Hub dataset, or frames stored as images: lerobot decodes them
                ds = LeRobotDataset(
                    repo_id, root=config.root, revision=config.revision, video_backend=config.video_backend
                )
        except Exception as e:
            raise DatasetFormatError(f"Could not open dataset {config.name}: {type(e).__name__}: {e}") from e
        return cls(config, ds, required)

    def __len__(self) -> int:
        return len(self.episode_ids)

    def _column(self, name: str) -> object:
        """Column ``name`` of every frame (a pyarrow ``ChunkedArray``), or None if the dataset has none."""
        if isinstance(self._ds, LocalFrames):
            return self._ds.column(name)
        table = self._ds.hf_dataset.data
        return table.column(name) if name in table.column_names else None

    def with_episodes(self, episodes: list[int] | None) -> EpisodeIndex:
        """The same dataset with another episode selection (None: all), without reopening it."""
        return EpisodeIndex(replace(self.config, episodes=episodes), self._ds, self._required)

    def held_pairs(self) -> list[tuple[str, str]]:
        """(task, held object) of every position (``dataset_builder.language.roles``: the object held)."""
        from dataset_builder.language.roles import Role, roles_of

        return [(t["task"], roles_of(t)[Role.HELD_OBJECT]) for t in map(json.loads, self.tags)]

    def with_pairs(self, pairs: list[tuple[str, str]], keep: bool) -> EpisodeIndex:
        """The episodes whose (task, held object) is in ``pairs`` (``keep``) or is not (not ``keep``).

        Raises:
            DatasetFormatError: No episode is left.
        """
        wanted = set(pairs)
        ids = [
            e for e, pair in zip(self.episode_ids, self.held_pairs(), strict=True) if (pair in wanted) == keep
        ]
        if not ids:
            raise DatasetFormatError(
                f"Dataset {self.config.name} has no episode {'with' if keep else 'without'} the pairs "
                f"{pairs}."
            )
        return self.with_episodes(ids)

    @property
    def meta_dir(self) -> Path:
        """The dataset's ``meta`` folder (its content fingerprints the feature cache)."""
        return self.root / "meta"

    @property
    def has_video(self) -> bool:
        """Whether the dataset carries the front camera."""
        return OBS_IMAGE in self.features

    def length(self, i: int) -> int:
        """Number of frames of episode position ``i``."""
        return int(self._lengths[i])

    def joints(self, i: int) -> Tensor:
        """(T, 14) float32 joint trace of episode position ``i`` (no video decoding)."""
        s = int(self._starts[i])
        return self._states[s : s + self.length(i)]

    def subtasks(self, i: int) -> list[tuple[float, str]]:
        """The recorded subtask rows of episode position ``i``: (start time in s, sentence), in order.

        Empty for a dataset recorded without them (or without lerobot's language columns).
        """
        column = self._column(LANGUAGE_PERSISTENT)
        if column is None:
            return []
        rows = column[int(self._starts[i])].as_py() or []
        return sorted((float(r["timestamp"]), r["content"]) for r in rows if r["style"] == "subtask")

    def captions(self, i: int) -> list[str]:
        """Canonical sentence followed by the paraphrases: the references of episode position ``i``."""
        return [self.tasks[i], *self.paraphrases[i]]

    def frames(self, i: int) -> Tensor:
        """First and last frame of episode position ``i``.

        Only the two frames are decoded (``robodesc.data.video``).

        Returns:
            (2, 3, H, W) uint8.

        Raises:
            DatasetFormatError: If the dataset has no front camera, or its video does not decode there.
        """
        if not self.has_video:
            raise DatasetFormatError(f"Dataset {self.config.name} has no {OBS_IMAGE!r} feature.")
        s, n = int(self._starts[i]), self.length(i)
        rows = (s, s + n - 1)
        if self._video is None:  # stored as images in the parquet, not as video
            return torch.stack([_to_uint8(self._ds.hf_dataset[r][OBS_IMAGE]) for r in rows])
        from robodesc.data.video import decode_frames

        path, offset = self._video[i]
        times = [offset + float(self._timestamps[r]) for r in rows]
        try:
            return decode_frames(path, times, self.config.video_backend)  # (2, 3, H, W)
        except Exception as e:  # a truncated or damaged file: name it, whatever the decoder raised
            raise DatasetFormatError(
                f"Dataset {self.config.name}: {path} does not decode at {times[0]:.3f} and {times[1]:.3f} s "
                f"({type(e).__name__}: {e})."
            ) from e


def _check_features(features: dict, name: str, required: tuple[str, ...] = REQUIRED_FEATURES) -> None:
    missing = [k for k in required if k not in features]
    if missing:
        raise DatasetFormatError(
            f"Dataset {name} lacks feature(s) {missing} that robodesc needs (record it with "
            f"`python -m dataset_builder.record`); it has {sorted(features)}."
        )
    shape = tuple(features[OBS_STATE]["shape"])
    if len(shape) != 1:
        raise DatasetFormatError(
            f"Dataset {name}: {OBS_STATE!r} must be a vector per frame. Got shape {shape}."
        )


def _fixed_list_to_numpy(column: object) -> np.ndarray:
    """A (fixed size) list<float> arrow column -> (N, D) float32 array."""
    import pyarrow.compute as pc

    flat = pc.list_flatten(column).to_numpy().astype(np.float32)  # a writable copy of arrow's buffers
    return flat.reshape(len(column), -1)


def _first_task(tasks: object) -> str:
    if isinstance(tasks, str):
        return tasks
    return str(list(tasks)[0])


def _to_uint8(image: Tensor) -> Tensor:
    if image.dtype == torch.uint8:
        return image
    return (image.float().clamp(0, 1) * 255).round().to(torch.uint8)


def parse_pairs(pairs: list[str], name: str) -> list[tuple[str, str]]:
    """``["exchange:bottle", ...]`` as (task, held object) pairs, checked against the schema.

    Raises:
        ValueError: Naming ``name`` and the bad pair.
    """
    from dataset_builder.language.roles import Role, admissible

    out = []
    for text in pairs:
        task, _, obj = text.partition(":")
        try:
            ok = obj in admissible(task, Role.HELD_OBJECT)
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(f"`{name}` takes task:object pairs such as exchange:bottle. Got {text!r}.")
        out.append((task, obj))
    return out
