"""An episode's camera frames kept in memory for lerobot's video encode instead of written as PNGs.

lerobot's `add_frame` writes every video frame as a PNG (zlib level 1) into a temporary folder, and
`save_episode` reads them back to encode the episode's mp4 and deletes them: for 69 frames of 128 px
~0.14 CPU-s of writing and ~0.05 s of reading per episode here (scratch timing), a quarter of what saving
an episode costs once the video is H.264. Inside `frames_in_memory()` the frames stay in memory: the PNG
write keeps the array instead, and the encode of that folder takes the arrays in frame order into the
same encoder settings (`VideoEncoderConfig.get_codec_options`, pix_fmt) as lerobot's `encode_video_frames`
does, RGB frames only; anything else (depth, a folder with files on disk) goes to lerobot's own. The
episode's statistics, which sample the frames from their PNG paths, read the kept arrays. The pixels are
the same (PNG is lossless); `tests/dataset_builder/test_memory_frames.py` compares the recordings.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np


def encode_frames(frames: list[np.ndarray], video_path: Path, fps: int, video_encoder, encoder_threads=None):
    """Encodes (H, W, 3) uint8 frames into `video_path` with lerobot's encoder settings."""
    import av

    if not frames:
        raise ValueError(f"no frames to encode into {video_path}")
    height, width = frames[0].shape[:2]
    options = video_encoder.get_codec_options(encoder_threads, as_strings=True)
    with av.open(str(video_path), "w") as out:
        stream = out.add_stream(video_encoder.vcodec, fps, options=options)
        stream.pix_fmt = video_encoder.pix_fmt
        stream.width, stream.height = width, height
        for frame in frames:
            out.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")))
        out.mux(stream.encode())  # flush


@contextlib.contextmanager
def frames_in_memory() -> Iterator[dict[str, np.ndarray]]:
    """Inside the block lerobot's video frames skip the PNG round trip; yields the frames kept, by path.

    Without lerobot 0.6's hooks (`dataset_writer.write_image`, `dataset_writer.encode_video_frames`)
    nothing changes.
    """
    from lerobot.configs.video import DepthEncoderConfig
    from lerobot.datasets import compute_stats, dataset_writer

    write = getattr(dataset_writer, "write_image", None)
    encode = getattr(dataset_writer, "encode_video_frames", None)
    load = getattr(compute_stats, "load_image_as_numpy", None)
    kept: dict[str, np.ndarray] = {}
    if write is None or encode is None or load is None:
        yield kept
        return

    def write_image(image, fpath, compress_level=1):
        array = np.asarray(image)
        rgb = array.dtype == np.uint8 and array.ndim == 3 and array.shape[-1] == 3
        if Path(fpath).suffix.lower() != ".png" or not rgb:
            return write(image, fpath, compress_level=compress_level)
        kept[str(fpath)] = array
        return None

    def encode_video_frames(imgs_dir, video_path, fps, video_encoder=None, encoder_threads=None, **kwargs):
        folder = Path(imgs_dir)
        mine = sorted(p for p in kept if Path(p).parent == folder)
        on_disk = folder.is_dir() and any(folder.iterdir())
        if not mine or on_disk or isinstance(video_encoder, DepthEncoderConfig):
            for p in mine:  # never encode half of an episode from memory
                write(kept.pop(p), p)
            return encode(imgs_dir, video_path, fps, video_encoder, encoder_threads, **kwargs)
        if video_encoder is None:
            from lerobot.configs.video import rgb_encoder_defaults

            video_encoder = rgb_encoder_defaults()
        if Path(video_path).exists() and not kwargs.get("overwrite", False):
            return encode(imgs_dir, video_path, fps, video_encoder, encoder_threads, **kwargs)
        Path(video_path).parent.mkdir(parents=True, exist_ok=True)
        encode_frames([kept.pop(p) for p in mine], Path(video_path), fps, video_encoder, encoder_threads)
        return None

    def load_image_as_numpy(fpath, dtype=np.float32, channel_first=True):
        array = kept.get(str(fpath))
        if array is None:
            return load(fpath, dtype=dtype, channel_first=channel_first)
        array = array.astype(dtype)  # a copy, as PIL's would be
        if np.issubdtype(dtype, np.floating):
            array /= 255.0
        return np.transpose(array, (2, 0, 1)) if channel_first else array

    dataset_writer.write_image, dataset_writer.encode_video_frames = write_image, encode_video_frames
    compute_stats.load_image_as_numpy = load_image_as_numpy  # the episode's stats sample the kept frames
    try:
        yield kept
    finally:
        dataset_writer.write_image, dataset_writer.encode_video_frames = write, encode
        compute_stats.load_image_as_numpy = load
        kept.clear()
