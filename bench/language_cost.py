"""Paired A/B of the step-by-step language's cost per recorded episode (CPU seconds).

    python bench/language_cost.py --episodes 20 --seed 0

Records each seed twice in one process, interleaved (the order alternates), into two datasets: "plain"
(the episode as the recorder wrote it before step language: simulate, render, `write_episode`) and
"language" (the same, plus `episode_language`, which renders the segmentation for the boxes and builds
the rows, and `append_language`). Both arms share one world pool, so the comparison is the language
alone. Then both datasets are finalized and get their rows (`write_language_rows`: paraphrases only for
"plain", every style for "language"), timed too. Prints one JSON line per seed and a summary: CPU
seconds per episode of each arm (record + its share of the row writing), the difference and its 95%
interval, the language's own CPU seconds (timed alone inside its arm), and the 10,000-episode time on 2
cores that the README's measured rate becomes at the ratio of the two arms. Also checks that both arms
wrote the same bytes in every column but the language ones, and the same video.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from dataset_builder import features as F  # noqa: E402
from dataset_builder.episode import WorldPool, run_episode  # noqa: E402
from dataset_builder.language import generate  # noqa: E402
from dataset_builder.language_rows import append_language, episode_language, write_language_rows  # noqa: E402
from dataset_builder.record import CONTROL_HZ, RecordConfig, open_dataset, quiet_ffmpeg, write_episode  # noqa: E402
from dataset_builder.tasks import TASKS  # noqa: E402
from dataset_builder.world.camera import Poses  # noqa: E402

RATE = 2697  # episodes/hour measured at scale with 2 workers before step language (README, Benchmarks)


def _record(ds, world, task, seed, fps: int, language: bool) -> tuple[float, float, bool]:
    """(CPU s of the whole episode, CPU s of its language alone, success)."""
    t0 = time.process_time()
    ep = run_episode(world, task, seed, record_every=CONTROL_HZ // fps)
    lang = 0.0
    if ep.success:
        if language:
            t1 = time.process_time()
            append_language(ds.root, episode_language(world, ep, fps))
            lang = time.process_time() - t1
        write_episode(ds, ep, generate(ep.tags, seed=ep.seed))
    return time.process_time() - t0, lang, ep.success


def _columns(root: Path) -> dict:
    tables = [pq.read_table(p) for p in sorted((root / "data").rglob("*.parquet"))]
    keep = [c for c in tables[0].column_names if c not in (F.LANGUAGE_PERSISTENT, F.LANGUAGE_EVENTS)]
    return {c: [v for t in tables for v in t.column(c).to_pylist()] for c in keep}


def _videos(root: Path) -> list[bytes]:
    return [p.read_bytes() for p in sorted((root / "videos").rglob("*.mp4"))]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fps", type=int, default=5)
    args = p.parse_args()
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1; got {args.episodes}")
    quiet_ffmpeg()
    tmp = Path(tempfile.mkdtemp(prefix="robodesc-langcost-"))
    arms = ("plain", "language")
    datasets = {
        a: open_dataset(RecordConfig(root=str(tmp / a), fps=args.fps, episodes=args.episodes))[0]
        for a in arms
    }
    pool = WorldPool()
    tasks = list(TASKS)
    for (
        task
    ) in tasks:  # worlds and renderers (a GL context each, ~1 s once per world) made outside the timing
        world = pool.get(task)
        world.render(), world.geometry.segment(Poses.of(world.d))
    cpu = {a: [] for a in arms}
    alone = []
    for k in range(args.episodes):
        seed, task = args.seed + k, tasks[k % len(tasks)]
        order = arms if k % 2 == 0 else arms[::-1]
        line = {"seed": seed, "task": task.value}
        for arm in order:
            dt, lang, ok = _record(datasets[arm], pool.get(task), task, seed, args.fps, arm == "language")
            cpu[arm].append(dt)
            line[arm] = {"cpu_s": round(dt, 3), "success": ok}
            if arm == "language":
                alone.append(lang)
                line[arm]["language_cpu_s"] = round(lang, 4)
        print(json.dumps(line), flush=True)
    rows_s = {}
    for arm in arms:
        datasets[arm].finalize()
        t0 = time.process_time()
        write_language_rows(tmp / arm)
        rows_s[arm] = time.process_time() - t0
    n = args.episodes
    per = {a: float(np.mean(cpu[a])) + rows_s[a] / n for a in arms}
    diff = np.asarray(cpu["language"]) - np.asarray(cpu["plain"]) + (rows_s["language"] - rows_s["plain"]) / n
    half = 1.96 * float(diff.std(ddof=1)) / np.sqrt(n) if n > 1 else float("nan")
    cost = float(diff.mean())
    hours = 10000 / (RATE * per["plain"] / per["language"])  # the measured rate, slowed by the CPU ratio
    same = _columns(tmp / "plain") == _columns(tmp / "language") and _videos(tmp / "plain") == _videos(
        tmp / "language"
    )
    summary = {
        "episodes": n,
        "cpu_s_per_episode": {a: round(v, 3) for a, v in per.items()},
        "row_writing_cpu_s_per_episode": {a: round(rows_s[a] / n, 4) for a in arms},
        "language_cost_cpu_s_per_episode": round(cost, 3),
        "language_cost_95ci": [round(cost - half, 3), round(cost + half, 3)],
        "language_alone_cpu_s_per_episode": round(
            float(np.mean(alone)) + (rows_s["language"] - rows_s["plain"]) / n, 4
        ),
        "relative_cost": round(cost / per["plain"], 3),
        "hours_for_10000_on_2_cores_at_the_measured_rate": round(hours, 2),
        "same_bytes_outside_the_language_columns": same,
        "datasets": str(tmp),
    }
    print(json.dumps(summary), flush=True)
    pool.close()


if __name__ == "__main__":
    main()
