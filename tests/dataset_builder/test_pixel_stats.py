"""The camera statistics counted from pixel values against lerobot's own reductions."""

from __future__ import annotations

import json

import numpy as np
import pytest
from lerobot.datasets import compute_stats
from PIL import Image

from dataset_builder.pixel_stats import PixelCountStats, count_pixel_stats, image_stats


def _images(seed: int, n: int = 12, size: int = 32) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(120, 40, (n, 3, size, size)).clip(0, 255).astype(np.uint8)
    x[:, 1, :4] = 255  # saturated rows and a channel that never reaches 0 or 255
    x[:, 2] = x[:, 2] // 3 + 40
    return x


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_counted_stats_are_lerobots_bins_and_the_exact_moments(seed):
    images = _images(seed)
    theirs = compute_stats.get_feature_stats(images, axis=(0, 2, 3), keepdims=True)
    ours = image_stats(images)
    assert list(ours) == list(theirs)
    for k in theirs:
        assert ours[k].shape == theirs[k].shape and ours[k].dtype == theirs[k].dtype, k
    for k in ("min", "max", "count", "q01", "q10", "q50", "q90", "q99"):  # the same histogram bins
        np.testing.assert_array_equal(ours[k], theirs[k], err_msg=k)
    pixels = images.transpose(1, 0, 2, 3).reshape(3, -1).astype(np.float64)
    np.testing.assert_allclose(ours["mean"].ravel(), pixels.mean(axis=1), rtol=1e-6)
    np.testing.assert_allclose(ours["std"].ravel(), pixels.std(axis=1), rtol=1e-5)
    np.testing.assert_allclose(ours["mean"], theirs["mean"], rtol=1e-4)  # theirs: float32 sums
    np.testing.assert_allclose(ours["std"], theirs["std"], rtol=1e-2)


def test_a_constant_image_and_bad_input():
    flat = np.full((3, 3, 8, 8), 7, np.uint8)
    theirs = compute_stats.get_feature_stats(flat, axis=(0, 2, 3), keepdims=True)
    ours = image_stats(flat)
    for k in theirs:
        np.testing.assert_array_equal(ours[k], theirs[k], err_msg=k)
    with pytest.raises(ValueError, match="uint8"):
        image_stats(flat.astype(np.float32))
    s = PixelCountStats()
    with pytest.raises(ValueError, match="same positive number"):
        s.update_counts(np.array([[1] * 256, [2] * 256]))
    s.update_counts(np.ones((3, 256)))
    with pytest.raises(ValueError, match="once"):
        s.update_counts(np.ones((3, 256)))


def test_inside_the_block_only_the_camera_stats_change_and_the_key_order_holds(tmp_path):
    from lerobot.datasets import dataset_writer

    images = _images(3, n=5, size=16)
    paths = []
    for i, im in enumerate(images):
        p = tmp_path / f"frame-{i:06d}.png"
        Image.fromarray(im.transpose(1, 2, 0)).save(p)
        paths.append(str(p))
    features = {
        "observation.state": {"dtype": "float32", "shape": (2,), "names": None},
        "observation.images.front": {"dtype": "video", "shape": (16, 16, 3), "names": None},
        "index": {"dtype": "int64", "shape": (1,), "names": None},
        "task": {"dtype": "string", "shape": (1,), "names": None},
    }
    data = {
        "observation.state": np.random.default_rng(0).normal(size=(5, 2)).astype(np.float32),
        "observation.images.front": paths,
        "index": np.arange(5),
        "task": ["t"] * 5,
    }
    original = dataset_writer.compute_episode_stats
    theirs = original(data, features)
    with count_pixel_stats():
        assert dataset_writer.compute_episode_stats is not original
        ours = dataset_writer.compute_episode_stats(data, features)
    assert dataset_writer.compute_episode_stats is original
    assert list(ours) == list(theirs) == ["observation.state", "observation.images.front", "index"]
    for key in ("observation.state", "index"):
        for k in theirs[key]:
            np.testing.assert_array_equal(ours[key][k], theirs[key][k])
    cam_t, cam_o = theirs["observation.images.front"], ours["observation.images.front"]
    for k in cam_t:
        assert cam_o[k].shape == cam_t[k].shape == ((1,) if k == "count" else (3, 1, 1)), k
    for k in ("min", "max", "q01", "q50", "q99", "count"):
        np.testing.assert_array_equal(cam_o[k], cam_t[k], err_msg=k)
    assert cam_o["min"].min() >= 0.0 and cam_o["max"].max() <= 1.0  # normalised by 255 as lerobot does


@pytest.mark.sim
def test_a_recorded_episode_has_lerobots_camera_stats_but_exact_moments(record_both_ways):
    import contextlib

    import pyarrow.parquet as pq

    from dataset_builder import pixel_stats

    def episode_stats(root):
        row = pq.read_table(next((root / "meta" / "episodes").rglob("*.parquet"))).to_pylist()[0]
        return {k: np.asarray(v, dtype=np.float64) for k, v in row.items() if k.startswith("stats/")}

    counted, reduced = record_both_ways(pixel_stats, "count_pixel_stats", contextlib.nullcontext)
    ours, theirs = episode_stats(counted), episode_stats(reduced)
    assert list(ours) == list(theirs)  # the same metadata columns in the same order
    cam = "stats/observation.images.front/"
    assert {k for k in ours if k.startswith(cam)} >= {cam + s for s in ("min", "max", "mean", "std", "q50")}
    for k in ours:
        if k in (cam + "mean", cam + "std"):
            np.testing.assert_allclose(ours[k], theirs[k], rtol=1e-2, err_msg=k)
        else:  # every other feature, and the camera's bins, extremes and count, exactly as lerobot's
            np.testing.assert_array_equal(ours[k], theirs[k], err_msg=k)
    assert (ours[cam + "max"] <= 1).all() and (ours[cam + "max"] > ours[cam + "min"]).all()
    dataset = json.loads((counted / "meta" / "stats.json").read_text())["observation.images.front"]
    np.testing.assert_allclose(np.ravel(dataset["std"]), ours[cam + "std"].ravel(), rtol=1e-6)
