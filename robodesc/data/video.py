"""Single frames of an episode video: only the frames asked for are decoded.

With torchcodec, one decoder per video file is kept open (one ffmpeg thread: a 128 px frame is decoded
faster than threads start) and asked for the frames by index, as lerobot's own torchcodec path does;
opening a file per lookup cost more than the decoding. With pyav (lerobot's decoder), each timestamp is
its own lookup: given several, it seeks to the first and decodes every frame up to the last. Both give
the same frames (``tests/robodesc/test_annotate.py``); ``bench/annotate_speed.py`` times them.
"""

from __future__ import annotations

import functools
import importlib.util
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor

TOLERANCE_S = 1e-4  # a frame farther than this from the timestamp asked for is an error


def default_backend() -> str:
    """The decoder to use: torchcodec where it is installed (the faster), else pyav."""
    return "torchcodec" if importlib.util.find_spec("torchcodec") else "pyav"


@functools.lru_cache(maxsize=8)
def _decoder(path: str):
    from torchcodec.decoders import VideoDecoder

    return VideoDecoder(path, seek_mode="exact", num_ffmpeg_threads=1)


def close_decoders() -> None:
    """Drops this process's open decoders (a forked process must not read through its parent's files)."""
    _decoder.cache_clear()


def decode_frames(path: Path | str, timestamps: Sequence[float], backend: str) -> Tensor:
    """The frames shown at ``timestamps`` (s) of the video at ``path``: (N, 3, H, W) uint8.

    Raises:
        ValueError: No frame within ``TOLERANCE_S`` of a timestamp (lerobot's ``FrameTimestampError``).
    """
    if backend != "torchcodec":
        from lerobot.datasets.video_utils import decode_video_frames

        return torch.cat(
            [decode_video_frames(path, [t], TOLERANCE_S, backend, return_uint8=True) for t in timestamps]
        )
    decoder = _decoder(str(path))
    fps = decoder.metadata.average_fps
    batch = decoder.get_frames_at(indices=[round(t * fps) for t in timestamps])
    off = (batch.pts_seconds.double() - torch.tensor(timestamps, dtype=torch.float64)).abs()
    if bool((off >= TOLERANCE_S).any()):
        raise ValueError(f"no frame within {TOLERANCE_S} s of {list(timestamps)} ({off.tolist()} s away)")
    return batch.data.contiguous()
