"""Annotator speed on a recorded dataset: each stage per episode, then the whole command end to end.

    python bench/annotate_speed.py --root=DATASET --checkpoint=CKPT [--workers=2] [--batch_size=32]

Stages, warm, one thread, per episode (wall ms and CPU ms): decoding the first and last frame (the
kept-open torchcodec decoder the annotator uses, lerobot's pyav decoder as two lookups, lerobot's
torchcodec in one call), the frozen backbone on the two frames (eager vs the traced and frozen module
``extract`` runs, with their largest difference), the grounding and other inputs, beam-5 decoding with
the role heads (captions/s, batched), and writing the annotated copy. Then ``robodesc.annotate`` end to
end with ``--workers`` processes of ``--threads`` threads into a fresh folder: episodes/s from the call
to the final rename (the workers' start and model load included) and the CPU-ms of this process and its
workers per episode. Targets (issue): >= 50 episodes/s end to end on 2
cores, >= 100 captions/s batched beam search on one thread, first+last frame <= 20 ms warm.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import draccus  # noqa: E402
import torch  # noqa: E402

from dataset_builder.features import OBS_STATE  # noqa: E402
from robodesc import annotate_write as W  # noqa: E402
from robodesc.annotate import AnnotateConfig, Annotator, annotate  # noqa: E402
from robodesc.data import DatasetConfig, EpisodeIndex  # noqa: E402
from robodesc.evaluate import load_checkpoint  # noqa: E402
from robodesc.inference import _episode_part, caption_batch, make_batch, shared_backbone  # noqa: E402


@dataclass
class BenchConfig:
    # A recorded dataset
    root: str = ""
    # A robodesc checkpoint
    checkpoint: str = ""
    # Worker processes of the end-to-end run
    workers: int = 2
    # torch threads per process of the end-to-end run
    threads: int = 1
    # Episodes per batch
    batch_size: int = 32
    # Episodes timed per stage (the end-to-end run annotates them all)
    episodes: int = 32


class Clock:
    """Wall and CPU time of a block, per item."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self) -> Clock:
        self.w, self.c = time.perf_counter(), self.cpu_s()
        return self

    @staticmethod
    def cpu_s() -> float:
        t = os.times()  # this process and its finished children (the annotator's workers)
        return t.user + t.system + t.children_user + t.children_system

    def __exit__(self, *exc) -> None:
        self.wall = (time.perf_counter() - self.w) / self.n * 1000
        self.cpu = (self.cpu_s() - self.c) / self.n * 1000

    def line(self, name: str, extra: str = "") -> str:
        return f"{name:44s} {self.wall:8.2f} ms {self.cpu:8.2f} cpu-ms  {extra}"


def decoders(index: EpisodeIndex, n: int) -> None:
    from lerobot.datasets.video_utils import decode_video_frames

    spans = []
    for i in range(n):
        path, offset = index._video[i]
        s, k = int(index._starts[i]), index.length(i)
        spans.append(
            (path, offset + float(index._timestamps[s]), offset + float(index._timestamps[s + k - 1]))
        )
    ways = {
        "decode 2 frames: torchcodec kept open (ours)": lambda i: index.frames(i),
        "decode 2 frames: lerobot pyav, two lookups": lambda i: torch.cat(
            [decode_video_frames(spans[i][0], [t], 1e-4, "pyav", return_uint8=True) for t in spans[i][1:]]
        ),
        "decode 2 frames: lerobot torchcodec, one call": lambda i: decode_video_frames(
            spans[i][0], list(spans[i][1:]), 1e-4, "torchcodec", return_uint8=True
        ),
    }
    for name, f in ways.items():
        f(0)  # warm: the file opened, the decoder made
        with Clock(n) as c:
            for i in range(n):
                f(i)
        print(c.line(name, "per episode"))


def main() -> None:
    cfg = draccus.parse(BenchConfig)
    torch.set_num_threads(1)
    print(f"torch={torch.__version__}; end to end: {cfg.workers} workers x {cfg.threads} threads")
    model, train_config = load_checkpoint(cfg.checkpoint)
    index = EpisodeIndex.load(DatasetConfig(root=cfg.root), required=(OBS_STATE,))
    n = min(cfg.episodes, len(index))
    print(f"model {model.config.label}, {len(index)} episodes, {n} timed per stage")
    decoders(index, n)

    annotator = Annotator(model, train_config, index)
    raw = [annotator.read(i) for i in range(n)]
    frames = torch.cat([f for f, _ in raw])  # (2n, 3, H, W)
    net = shared_backbone(model.config.efficientnet_image_size)
    net.extract(frames[:8])  # traced and optimised on first use

    def eager() -> torch.Tensor:
        with torch.inference_mode():
            return torch.cat([net(frames[i : i + 8].float() / 255.0) for i in range(0, len(frames), 8)])

    times: dict[str, list[Clock]] = {"eager": [], "traced+frozen (extract)": []}
    for _ in range(3):  # alternated: the machine's load changes under a long run
        for name, f in (("eager", eager), ("traced+frozen (extract)", lambda: net.extract(frames))):
            with Clock(n) as c:
                out = f()
            times[name].append(c)
            if name == "eager":
                ref = out
            else:
                diff = (out - ref).abs().max().item()
    for name, clocks in times.items():
        c = sorted(clocks, key=lambda c: c.cpu)[1]  # the median of 3
        print(c.line(f"backbone, 2 frames: {name}", f"per episode, median of 3; max |diff| {diff:.1e}"))
    _episode_part(model, *raw[0], annotator.sampling, index.fps)  # the scene geometry, compiled once
    with Clock(n) as c:
        for frames_i, joints in raw:
            _episode_part(model, frames_i, joints, annotator.sampling, index.fps)
    print(c.line("grounding and other inputs", "per episode"))

    batch = make_batch(model, raw, annotator.sampling, index.fps)
    caption_batch(model, batch)
    with Clock(n) as c:
        caps = caption_batch(model, batch)
    words = sum(len(s.split()) for s in caps.sentences) / n
    print(
        c.line("beam-5 decoding + role heads (batched)", f"{1000 / c.wall:.0f} captions/s, {words:.1f} words")
    )

    preds = {index.episode_ids[i]: p for i, p in enumerate(annotator.predict(list(range(n)), raw))}
    tmp = Path(tempfile.mkdtemp(prefix="annotate-bench-"))
    try:
        with Clock(len(index)) as c:
            W.stage_copy(Path(cfg.root), tmp / "stage")
            W.apply(tmp / "stage", preds, {"format": W.FORMAT})
            W.commit(tmp / "stage", tmp / "written")
        print(c.line(f"writing the copy ({len(index)} episodes)", "per episode"))

        run = AnnotateConfig(checkpoint=cfg.checkpoint, dataset=DatasetConfig(root=cfg.root),
                             output_root=str(tmp / "out"), batch_size=cfg.batch_size, workers=cfg.workers,
                             num_threads=cfg.threads, progress=False)  # fmt: skip
        with Clock(len(index)) as c:
            summary = annotate(run)
        rate = 1000 / c.wall
        name = f"end to end, {cfg.workers} workers ({summary.predicted} episodes)"
        print(c.line(name, f"{rate:.1f} episodes/s"))
        print(json.dumps({"end_to_end_episodes_s": round(rate, 1), "cpu_ms_per_episode": round(c.cpu, 1)}))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
