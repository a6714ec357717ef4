"""Camera frames kept in memory for the encode give the dataset lerobot's PNG round trip gives."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from dataset_builder import features as F
from dataset_builder.memory_frames import encode_frames, frames_in_memory


def _decode(path) -> np.ndarray:
    import av

    with av.open(str(path)) as c:
        return np.stack([f.to_ndarray(format="rgb24") for f in c.decode(video=0)])


@pytest.mark.sim
def test_a_recording_is_the_same_with_and_without_the_png_round_trip(record_both_ways):
    import pyarrow.parquet as pq

    from dataset_builder import memory_frames

    def files(root, pattern):
        return sorted(root.rglob(pattern))

    @contextlib.contextmanager
    def pngs():
        yield {}

    kept, written = record_both_ways(memory_frames, "frames_in_memory", pngs, tasks="pick,open", episodes=2)
    a, b = files(kept, "*.mp4"), files(written, "*.mp4")
    assert len(a) == len(b) == 1
    va, vb = _decode(a[0]), _decode(b[0])
    assert len(va) > 20 and va.std() > 1
    np.testing.assert_array_equal(va, vb)  # the same decoded pixels, frame for frame
    assert a[0].read_bytes() == b[0].read_bytes()  # libx264 on one thread: the same bitstream
    for pattern in ("data/**/*.parquet", "meta/episodes/**/*.parquet"):
        (pa,), (pb,) = files(kept, pattern), files(written, pattern)
        assert pq.read_table(pa).equals(pq.read_table(pb)), pattern
    assert not [p for p in (kept / "images").rglob("*") if p.is_file()]  # no PNG left behind


def test_frames_kept_are_encoded_in_order_and_everything_else_goes_to_lerobot(tmp_path):
    from lerobot.datasets import dataset_writer

    rng = np.random.default_rng(0)
    frames = [
        np.full((32, 32, 3), 20 * i, np.uint8) + rng.integers(0, 3, (32, 32, 3), dtype=np.uint8)
        for i in range(6)
    ]
    folder = tmp_path / "images" / "cam" / "episode-000000"
    folder.mkdir(parents=True)
    original = (dataset_writer.write_image, dataset_writer.encode_video_frames)
    with frames_in_memory() as kept:
        for i in reversed(range(6)):  # written out of order: encoded by frame name
            dataset_writer.write_image(frames[i], folder / f"frame-{i:06d}.png", compress_level=1)
        chw = np.zeros((3, 8, 8), np.uint8)
        dataset_writer.write_image(chw, tmp_path / "chw.png", compress_level=1)  # not (H, W, 3): written
        assert len(kept) == 6 and not list(folder.iterdir()) and (tmp_path / "chw.png").is_file()
        out = tmp_path / "v.mp4"
        dataset_writer.encode_video_frames(folder, out, 5, F.encoder_for(None), 1, overwrite=True)
        assert not kept
    assert (dataset_writer.write_image, dataset_writer.encode_video_frames) == original
    decoded = _decode(out)
    assert len(decoded) == 6
    assert np.abs(decoded.mean(axis=(1, 2, 3)) - [f.mean() for f in frames]).max() < 2.0
    # The same frames through lerobot's own PNG round trip give the same pixels.
    for i, f in enumerate(frames):
        dataset_writer.write_image(f, folder / f"frame-{i:06d}.png", compress_level=1)
    theirs = tmp_path / "theirs.mp4"
    dataset_writer.encode_video_frames(folder, theirs, 5, F.encoder_for(None), 1, overwrite=True)
    np.testing.assert_array_equal(_decode(theirs), decoded)


def test_a_folder_partly_on_disk_is_encoded_whole_by_lerobot(tmp_path):
    from lerobot.datasets import dataset_writer

    frames = [np.full((16, 16, 3), 40 * i, np.uint8) for i in range(4)]
    folder = tmp_path / "ep"
    folder.mkdir()
    original_write = dataset_writer.write_image
    original_write(frames[0], folder / "frame-000000.png", compress_level=1)  # e.g. an image writer's
    with frames_in_memory() as kept:
        for i in range(1, 4):
            dataset_writer.write_image(frames[i], folder / f"frame-{i:06d}.png", compress_level=1)
        assert len(kept) == 3
        dataset_writer.encode_video_frames(
            folder, tmp_path / "v.mp4", 5, F.encoder_for(None), 1, overwrite=True
        )
        assert not kept and len(list(folder.glob("*.png"))) == 4
    assert len(_decode(tmp_path / "v.mp4")) == 4


def test_encode_frames_names_the_video_it_has_no_frames_for(tmp_path):
    with pytest.raises(ValueError, match="no frames to encode into .*none.mp4"):
        encode_frames([], tmp_path / "none.mp4", 5, F.encoder_for(None))
    assert not (tmp_path / "none.mp4").exists()


@pytest.mark.parametrize(("n", "size"), [(7, 16), (150, 24), (3, 320)])
def test_the_stats_sample_the_kept_frames_as_lerobot_reads_them_back(tmp_path, n, size):
    """More than 100 frames: lerobot samples some; 300 px and over: it downsamples. Both as from PNGs."""
    from lerobot.datasets import compute_stats, dataset_writer

    frames = np.random.default_rng(n).integers(0, 256, (n, size, size, 3), dtype=np.uint8)
    paths = [str(tmp_path / f"frame-{i:06d}.png") for i in range(n)]
    for f, p in zip(frames, paths, strict=True):
        dataset_writer.write_image(f, p, compress_level=1)
    from_png = compute_stats.sample_images(paths)
    floats = compute_stats.load_image_as_numpy(paths[0], dtype=np.float32, channel_first=False)
    (tmp_path / "kept").mkdir()
    kept_paths = [p.replace(str(tmp_path), str(tmp_path / "kept")) for p in paths]
    with frames_in_memory() as kept:
        for f, p in zip(frames, kept_paths, strict=True):
            dataset_writer.write_image(f, p, compress_level=1)
        assert len(kept) == n and not list((tmp_path / "kept").iterdir())
        np.testing.assert_array_equal(compute_stats.sample_images(kept_paths), from_png)
        again = compute_stats.load_image_as_numpy(kept_paths[0], dtype=np.float32, channel_first=False)
        np.testing.assert_array_equal(again, floats)
        np.testing.assert_array_equal(compute_stats.sample_images(paths), from_png)  # files: PIL's
