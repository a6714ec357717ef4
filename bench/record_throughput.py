"""Recording throughput: episodes per hour with 1 and 2 workers, and the physics+render floor.

    python bench/record_throughput.py --episodes 10

Records `--episodes` episodes of every implemented task (balanced) at the default settings (128 px,
5 fps) with one process, splitting its time into simulation, rendering and encoding/writing; records
the same number again with 2 workers (datatrove shards + merge); and runs the same episodes once more
with physics and rendering only (no dataset), the floor. Prints JSON lines and the ratios. `--no-carry`
simulates Pour's particles throughout instead of carrying them with the container until the tilt
(`World.carry_particles`): run both back to back for the A/B on one machine.
Goal (issue): 10,000 episodes with video in <= 4 h on this 2-core machine; per-episode cost <= 1.5x floor.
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
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from dataset_builder.distributed import record_sharded  # noqa: E402
from dataset_builder.episode import WorldPool, run_episode  # noqa: E402
from dataset_builder.record import CONTROL_HZ, RecordConfig, record  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--tasks", default="all")
    p.add_argument(
        "--no-carry",
        action="store_true",
        help="Pour: simulate the particles' contacts throughout (the A/B of carrying them until the tilt)",
    )
    args = p.parse_args()
    carry = not args.no_carry
    tmp = Path(tempfile.mkdtemp(prefix="robodesc-throughput-"))

    cfg = RecordConfig(
        tasks=args.tasks, episodes=args.episodes, root=str(tmp / "one"), seed=0, carry_particles=carry
    )
    t0 = time.perf_counter()
    summary = record(cfg, progress=False)
    wall1 = time.perf_counter() - t0
    n1 = sum(summary.recorded.values())
    t = summary.timings
    one = {
        "workers": 1,
        "carry_particles": carry,
        "episodes": n1,
        "wall_s": wall1,
        "episodes_per_hour": 3600 * n1 / wall1,
        "sim_s": t["sim_s"],
        "render_s": t["render_s"],
        "write_s": t["write_s"],
        "other_s": wall1 - t["sim_s"] - t["render_s"] - t["write_s"],
    }
    print(json.dumps(one), flush=True)

    cfg2 = RecordConfig(
        tasks=args.tasks,
        episodes=args.episodes,
        root=str(tmp / "two"),
        seed=0,
        workers=2,
        shard_size=max(1, args.episodes // 4),
        carry_particles=carry,
    )
    t0 = time.perf_counter()
    record_sharded(cfg2)
    wall2 = time.perf_counter() - t0
    two = {
        "workers": 2,
        "episodes": args.episodes,
        "wall_s": wall2,
        "episodes_per_hour": 3600 * args.episodes / wall2,
    }
    print(json.dumps(two), flush=True)

    worlds = WorldPool(camera_size=cfg.camera_size, carry_particles=carry)
    tasks = cfg.task_list()
    for task in tasks:
        worlds.get(task)  # compile outside the timing, like a long recording amortises it
    t0 = time.perf_counter()
    for k in range(args.episodes):
        run_episode(
            worlds.get(tasks[k % len(tasks)]),
            tasks[k % len(tasks)],
            cfg.slot_seed(k),
            record_every=CONTROL_HZ // cfg.fps,
        )
    floor = time.perf_counter() - t0
    worlds.close()
    print(json.dumps({"floor": "physics+render", "episodes": args.episodes, "wall_s": floor}), flush=True)
    print(f"cost_vs_floor_1worker={wall1 / floor:.2f}")
    print(f"episodes_per_hour_2workers={two['episodes_per_hour']:.0f}")
    print(f"hours_for_10000_at_2workers={10000 / two['episodes_per_hour']:.2f}")


if __name__ == "__main__":
    main()
