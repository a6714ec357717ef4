"""Share of injected faults that make an episode fail, per task and fault kind, read from the simulator.

    python bench/failure_faults.py --tasks pick --episodes 10
    python bench/failure_faults.py --tasks pick --kinds early_close --episodes 5 --seed 100

Each episode is the recorder's train slot seed (0..N-1 from --seed) run with a fault of the given kind,
its amount drawn from the seed as the recorder draws it (`dataset_builder.faults.draw_fault`). Prints one
JSON line per (task, kind): episodes, failures the simulator names (and their share), successes (the
fault did not matter), unnamed failures (planning, an ambiguous end: retried by the recorder), the
(phase, result) counts, and the seeds of each (phase, result), for pinning tests.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

from dataset_builder.episode import WorldPool, run_episode  # noqa: E402
from dataset_builder.faults import FAULT_RANGES, draw_fault  # noqa: E402
from dataset_builder.language.schema import Task  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default=",".join(t.value for t in Task))
    p.add_argument("--kinds", default="", help="comma-separated fault kinds (default: each of the task's)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    worlds = WorldPool()
    for task in (Task(t) for t in args.tasks.split(",")):
        kinds = [k for k in FAULT_RANGES[task] if not args.kinds or k.value in args.kinds.split(",")]
        for kind in kinds:
            counts, modes, seeds, reasons = Counter(), Counter(), defaultdict(list), Counter()
            t0 = time.perf_counter()
            for seed in range(args.seed, args.seed + args.episodes):
                fault = draw_fault(task, seed, kind)
                ep = run_episode(worlds.get(task), task, seed, render=False, fault=fault)
                if ep.failure is not None:
                    counts["failed"] += 1
                    mode = f"{ep.failure[0].value}/{ep.failure[1].value}"
                    modes[mode] += 1
                    seeds[mode].append(seed)
                elif ep.success:
                    counts["success"] += 1
                else:
                    counts["unnamed"] += 1
                    reasons[ep.reason[:70]] += 1
            n = args.episodes
            line = {
                "task": task.value,
                "kind": kind.value,
                "episodes": n,
                "failed": counts["failed"],
                "failed_share": round(counts["failed"] / n, 3),
                "success": counts["success"],
                "unnamed": counts["unnamed"],
                "modes": dict(modes),
                "seeds": dict(seeds),
                "unnamed_reasons": dict(reasons),
                "s_per_episode": round((time.perf_counter() - t0) / n, 2),
            }
            print(json.dumps(line), flush=True)  # noqa: T201
    worlds.close()


if __name__ == "__main__":
    main()
