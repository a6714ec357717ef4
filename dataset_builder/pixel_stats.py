"""lerobot's per-episode camera statistics, counted from pixel values instead of reduced over pixels.

`save_episode` computes, for every camera, the per-channel min, max, mean, std and q01..q99 of the
episode's frames (`lerobot.datasets.compute_stats.compute_episode_stats`): `RunningQuantileStats` reduces
a (frames * H * W, 3) float32 array along its long axis, twice for the mean, and sorts it into a
5,000-bin histogram per channel. For 69 frames of 128 px that is ~0.25 s per episode here, more than
encoding the video. Pixels are uint8, so one `np.bincount` per channel holds all of it: the same bins
(each of the 256 values lands in the bin `np.histogram` puts it in), hence the same quantiles, min and
max, and the mean and std from exact integer sums: 0.017 s against 0.27 s for those 69 frames (scratch
timing), and closer to the truth than lerobot's float32 running reductions (on 1.1M pixels of std 40
theirs is 0.6% high, its mean 1e-5 off). `tests/dataset_builder/test_pixel_stats.py` holds the two
side by side.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np
from lerobot.datasets import compute_stats

_VALUES = np.arange(256)


class PixelCountStats(compute_stats.RunningQuantileStats):
    """`RunningQuantileStats` of uint8 channels, filled from per-channel counts of the 256 values."""

    def update_counts(self, counts: np.ndarray) -> None:
        """Takes (channels, 256) counts of each pixel value; once, on a fresh object."""
        if self._count:
            raise ValueError("PixelCountStats takes its counts once")
        counts = np.asarray(counts, np.int64)
        total = int(counts[0].sum())
        if total < 1 or (counts.sum(axis=1) != total).any():
            raise ValueError("every channel needs the same positive number of pixels")
        seen = counts > 0
        lo = np.argmax(seen, axis=1)
        hi = 255 - np.argmax(seen[:, ::-1], axis=1)
        self._count = total
        self._min = lo.astype(np.float32)  # lerobot reduces float32 pixels: same dtypes
        self._max = hi.astype(np.float32)
        self._mean = (counts @ _VALUES / total).astype(np.float32)
        self._mean_of_squares = (counts @ _VALUES**2 / total).astype(np.float32)
        values = _VALUES.astype(np.float32)
        self._bin_edges, self._histograms = [], []
        for c in range(len(counts)):
            # lerobot's edges from the float32 extremes, and np.histogram's rule for explicit edges:
            # bin j holds edges[j] <= v < edges[j + 1], the last bin closed on the right.
            edges = np.linspace(self._min[c] - 1e-10, self._max[c] + 1e-10, self._num_quantile_bins + 1)
            below = np.concatenate([[0], np.cumsum(counts[c])])
            at = np.concatenate(
                [values.searchsorted(edges[:-1], "left"), values.searchsorted(edges[-1:], "right")]
            )
            self._bin_edges.append(edges)
            self._histograms.append(np.diff(below[at]).astype(np.float64))


def image_stats(images: np.ndarray) -> dict[str, np.ndarray]:
    """`get_feature_stats(images, axis=(0, 2, 3), keepdims=True)` of (N, C, H, W) uint8 images."""
    if images.dtype != np.uint8 or images.ndim != 4:
        raise ValueError(f"image_stats wants (N, C, H, W) uint8 images, got {images.dtype} {images.shape}")
    counts = np.stack([np.bincount(images[:, c].ravel(), minlength=256) for c in range(images.shape[1])])
    stats = PixelCountStats()
    stats.update_counts(counts)
    out = stats.get_statistics()
    out["count"] = np.array([len(images)])
    return compute_stats._reshape_stats_by_axis(out, (0, 2, 3), True, images.shape)


def _is_rgb(feature: dict) -> bool:
    is_depth = (feature.get("info") or {}).get("is_depth_map", False)
    return feature["dtype"] in ("image", "video") and not is_depth


@contextlib.contextmanager
def count_pixel_stats() -> Iterator[None]:
    """Inside the block, `save_episode`'s camera statistics come from `image_stats`.

    The other features go through lerobot's own `compute_episode_stats`; the camera's frames are
    sampled and normalised (/255) exactly as there. Without the hook (another lerobot) nothing changes.
    """
    from lerobot.datasets import dataset_writer

    original = getattr(dataset_writer, "compute_episode_stats", None)
    if original is None:
        yield
        return

    def compute_episode_stats(episode_data, features, quantile_list=None):
        if quantile_list is not None:
            return original(episode_data, features, quantile_list)
        rgb = [k for k in episode_data if _is_rgb(features[k])]
        stats = original({k: v for k, v in episode_data.items() if k not in rgb}, features)
        for key in rgb:
            counted = image_stats(compute_stats.sample_images(episode_data[key]))  # uint8 as sampled
            stats[key] = {k: v if k == "count" else np.squeeze(v / 255.0, axis=0) for k, v in counted.items()}
        return {k: stats[k] for k in episode_data if k in stats}  # lerobot's key order: the metadata columns

    dataset_writer.compute_episode_stats = compute_episode_stats
    try:
        yield
    finally:
        dataset_writer.compute_episode_stats = original
