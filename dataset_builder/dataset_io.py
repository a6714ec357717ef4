"""The recorder's dataset I/O: create or resume the LeRobotDataset, append an episode to it.

Episodes are appended with lerobot's own `add_frame` / `save_episode`, the camera frames handed to the
encoder in memory, the pixel statistics counted per value, and lerobot's image embedding skipped where
no column holds images (each measured to write the same bytes, faster).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator

import numpy as np

from dataset_builder import features as F
from dataset_builder.provenance import video_encoder_of, write_provenance
from dataset_builder.record_config import RecordConfig, RecordError


def open_dataset(cfg: RecordConfig, prov: dict | None):
    """Creates the dataset, or resumes the robodesc dataset there (checked by `root_guard.claim_root`).

    Args:
        cfg: What to record.
        prov: The provenance of the dataset at the root (None: a new or empty folder).

    Returns:
        (dataset, the next episode slot to record).

    Raises:
        RecordError: The dataset there cannot be resumed (killed mid-write).
    """
    from lerobot.datasets import LeRobotDataset

    root = cfg.dataset_root()
    if prov is not None:
        encoder = video_encoder_of(root)
        try:
            ds = LeRobotDataset.resume(
                cfg.repo_id, root=root, video_backend="pyav", rgb_encoder=encoder, encoder_threads=1
            )
        except Exception as e:  # e.g. parquet files without footers after a SIGKILL
            raise RecordError(
                f"--root {root} holds a dataset that cannot be resumed ({type(e).__name__}: {e}); it was "
                "probably killed mid-write. Move it aside; `--workers N` records crash-safe shards."
            ) from None
        return ds, int(prov.get("next_slot", cfg.first_slot + ds.meta.total_episodes))
    if root.exists():
        root.rmdir()  # an empty folder: LeRobotDataset.create wants to make it itself
    ds = LeRobotDataset.create(
        cfg.repo_id,
        fps=cfg.fps,
        features=F.features(cfg.camera_size, language=cfg.language),
        root=root,
        robot_type=F.ROBOT_TYPE,
        use_videos=True,
        rgb_encoder=F.encoder_for(None),
        encoder_threads=1,
        video_backend="pyav",
    )
    write_provenance(root, cfg, episodes_done=0, next_slot=cfg.first_slot)
    return ds, cfg.first_slot


@contextlib.contextmanager
def keep_scheduling() -> Iterator[None]:
    """Restores this thread's scheduling policy after the block.

    lerobot encodes the videos with SVT-AV1 (libsvtav1), which switches the calling thread to SCHED_FIFO
    at priority 99 where it may (as root): a recorder then starves every other process of the machine
    (a training run beside it got ~10% of a core).
    """
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        yield
    finally:
        if (os.sched_getscheduler(0), os.sched_getparam(0)) != (policy, param):
            os.sched_setscheduler(0, policy, param)


def quiet_ffmpeg() -> None:
    """FFmpeg's native log at warnings: libx264 prints a dozen info lines per video file it closes.

    lerobot routes libav's log to Python only while it encodes and then restores FFmpeg's own callback,
    which prints at FFmpeg's level (info by default) what the encoder logs when it is freed afterwards.
    """
    import av.logging

    av.logging.set_libav_level(av.logging.WARNING)


@contextlib.contextmanager
def skip_noop_embedding() -> Iterator[None]:
    """Skips lerobot's image embedding of an episode's rows where no column holds images.

    `save_episode` runs `embed_images` on every episode: a per-row `datasets.map` of `embed_table_storage`,
    which rewrites only the columns whose features need their storage embedded (`datasets.Image` and the
    like). Our camera is a video, kept outside the parquet, so the map leaves the rows as they are, at ~4
    ms a frame: more than encoding the video (cProfile of 8 Pick episodes, 248 frames: 0.96 s against
    0.71 s). Inside the block `embed_images` runs only when
    `datasets.features.features.require_storage_embed` says a feature needs it; without that hook (another
    lerobot) the block changes nothing.
    """
    from datasets.features.features import require_storage_embed
    from lerobot.datasets import dataset_writer

    original = getattr(dataset_writer, "embed_images", None)
    if original is None:
        yield
        return

    def embed_images(dataset):
        return original(dataset) if require_storage_embed(dataset.features) else dataset

    dataset_writer.embed_images = embed_images
    try:
        yield
    finally:
        dataset_writer.embed_images = original


def write_episode(ds, ep, captions) -> None:
    """Appends one episode to the dataset: `captions.canonical` is its task.

    A dataset without tags and captions (`--language false`) gets neither; its `captions` are those of
    the intended instruction (`dataset_builder.rollout`).
    """
    from dataset_builder.memory_frames import frames_in_memory
    from dataset_builder.pixel_stats import count_pixel_stats

    tags = json.dumps(ep.tags, sort_keys=True)
    caps = json.dumps(captions.paraphrases)
    seed = np.array([ep.seed], dtype=np.int64)
    # A resumed dataset already declares lerobot's language columns; they are filled after finalize()
    # (lerobot drops values given at record time), so frames carry None for them.
    language = {k: None for k in ds.features if ds.features[k]["dtype"] == "language"}
    labels = {F.TAGS: tags, F.CAPTIONS: caps} if F.TAGS in ds.features else {}
    with frames_in_memory():  # the frames reach the encoder without a PNG round trip
        for t in range(len(ep.states)):
            ds.add_frame(
                {
                    **language,
                    F.OBS_STATE: ep.states[t],
                    F.ACTION: ep.actions[t],
                    F.OBS_IMAGE: ep.frames[t],
                    **labels,
                    F.SEED: seed,
                    F.TASK: captions.canonical,
                }
            )
        with keep_scheduling(), skip_noop_embedding(), count_pixel_stats():
            ds.save_episode(parallel_encoding=False)
