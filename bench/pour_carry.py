"""Paired A/B of carrying Pour's particles with the container until the tilt (`World.carry_particles`).

    python bench/pour_carry.py --episodes 20 --seed 1000

Runs each Pour seed twice in one process, interleaved: in a world that carries the particles (the
default) and in one that simulates their contacts throughout. Interleaving puts both arms of the A/B
under the same machine load (on a shared machine separate runs minutes apart differ by 20%). Prints one
JSON line per seed (success, quantity tag, CPU seconds of each) and a summary: CPU seconds per pour
(physics and expert, no rendering), their ratio, successes, and how often the two gave the same tag.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

from dataset_builder.episode import WorldPool, run_episode  # noqa: E402
from dataset_builder.language.schema import Task  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=1000)
    args = p.parse_args()
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1; got {args.episodes}")
    arms = {"carried": WorldPool(carry_particles=True), "simulated": WorldPool(carry_particles=False)}
    worlds = {name: pool.get(Task.POUR) for name, pool in arms.items()}  # compiled outside the timing
    cpu = dict.fromkeys(arms, 0.0)
    ok = dict.fromkeys(arms, 0)
    same_tag = 0
    for seed in range(args.seed, args.seed + args.episodes):
        line: dict = {"seed": seed}
        for name, world in worlds.items():
            t0 = time.process_time()
            ep = run_episode(world, Task.POUR, seed, render=False)
            dt = time.process_time() - t0
            cpu[name] += dt
            ok[name] += ep.success
            line[name] = {"success": ep.success, "quantity": ep.tags.get("quantity"), "cpu_s": round(dt, 3)}
        same_tag += line["carried"]["quantity"] == line["simulated"]["quantity"]
        print(json.dumps(line), flush=True)
    n = args.episodes
    summary = {
        "episodes": n,
        "cpu_s_per_pour": {k: round(v / n, 3) for k, v in cpu.items()},
        "ratio_carried_to_simulated": round(cpu["carried"] / cpu["simulated"], 3),
        "successes": ok,
        "same_quantity_tag": f"{same_tag}/{n}",
    }
    print(json.dumps(summary), flush=True)
    for pool in arms.values():
        pool.close()


if __name__ == "__main__":
    main()
