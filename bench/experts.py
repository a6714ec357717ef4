"""Success rate of the scripted experts per task and per object over N seeded episodes.

    python bench/experts.py --tasks pick,exchange --episodes 200
    python bench/experts.py --condition motion_variation --episodes 20   # a generalization condition
    python bench/experts.py --tasks pour --episodes 200 --substeps pour=20   # another physics step

Prints one JSON line per task (episodes, successes, rate, per-object rates and counts, failure reasons,
each failed episode's seed, object and reason, tag value counts over the successes, seconds per episode
of physics) and, last, `min_success_rate=<x>` over tasks and objects. Seeds are the recorder's train
slots 0..N-1 of each task (a failure is reported, never retried here). With `--condition`, the episodes
are those the recorder makes under it (its perturbations, its (task, object) pairs). `--substeps
TASK=N,...` runs those tasks with N MuJoCo steps per 20 Hz control step instead of their own
(`TaskBase.substeps`): how each task's step was chosen. `--no-carry` simulates Pour's particles from
the start instead of carrying them with the container until the tilt (`World.carry_particles`): the A/B
of that choice. `--integrator implicitfast` steps MuJoCo with robosuite's integrator instead of ours
(`dataset_builder.world.sim.INTEGRATOR`): the A/B of that one.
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

from dataset_builder.conditions import CONDITIONS, condition_choices, condition_tasks  # noqa: E402
from dataset_builder.episode import WorldPool, run_episode  # noqa: E402
from dataset_builder.language.schema import Task  # noqa: E402
from dataset_builder.tasks import TASKS, Choices  # noqa: E402
from dataset_builder.world.sim import INTEGRATOR, INTEGRATORS  # noqa: E402


def object_of(spec) -> str:
    for attr in ("object", "object1", "container"):
        value = getattr(spec, attr, None)
        if value is not None:
            return getattr(value, "value", str(value))
    return "-"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default=",".join(t.value for t in TASKS))
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--condition", choices=CONDITIONS, default=None, help="recording condition")
    p.add_argument("--substeps", default="", help="TASK=N,...: physics steps per control step to try")
    p.add_argument(
        "--no-carry",
        action="store_true",
        help="Pour: simulate the particles' contacts from the start (not carried with the container)",
    )
    p.add_argument(
        "--integrator",
        choices=sorted(INTEGRATORS),
        default=INTEGRATOR,
        help=f"MuJoCo integrator (default {INTEGRATOR}, the recorder's)",
    )
    args = p.parse_args()
    for item in filter(None, args.substeps.split(",")):
        name, _, value = item.partition("=")
        if not value.isdigit() or int(value) < 1 or name not in {t.value for t in Task}:
            p.error(
                f"--substeps takes TASK=N with a task of {[t.value for t in Task]} and N >= 1; got {item!r}"
            )
        TASKS[Task(name)].substeps = int(value)
    worlds = WorldPool(carry_particles=not args.no_carry, integrator=args.integrator)
    rates = []
    condition = args.condition or "standard"
    choices = None if args.condition is None else condition_choices(condition, Choices())
    tasks = [t.value for t in condition_tasks(condition, [Task(t) for t in args.tasks.split(",")])]
    for task in tasks:
        ok, n, per_obj, reasons, failed, tags = 0, 0, defaultdict(Counter), Counter(), [], Counter()
        t0 = time.perf_counter()
        for k in range(args.episodes):
            seed = args.seed + k
            world = worlds.for_episode(task, seed, condition)
            ep = run_episode(world, task, seed, choices, render=False, condition=condition)
            n += 1
            ok += ep.success
            tags.update(f"{k}={v}" for k, v in ep.tags.items())
            obj = object_of(ep.spec)
            per_obj[obj]["n"] += 1
            per_obj[obj]["ok"] += int(ep.success)
            if not ep.success:
                reasons[ep.reason.split(":")[0][:60]] += 1
                failed.append({"seed": seed, "object": obj, "reason": ep.reason[:160]})
        obj_rates = {o: c["ok"] / c["n"] for o, c in sorted(per_obj.items())}
        line = {
            "task": task,
            "condition": condition,
            "substeps": TASKS[Task(task)].substeps,
            "episodes": n,
            "successes": ok,
            "success_rate": ok / n,
            "per_object": obj_rates,
            "per_object_counts": {o: f"{c['ok']}/{c['n']}" for o, c in sorted(per_obj.items())},
            "failures": dict(reasons),
            "failed_episodes": failed,  # rerun one with run_episode(world, task, seed)
            "tag_counts": dict(sorted(tags.items())),  # over the successes
            "carry_particles": not args.no_carry,
            "integrator": args.integrator,
            "s_per_episode": (time.perf_counter() - t0) / n,
        }
        print(json.dumps(line), flush=True)
        rates += [ok / n, *obj_rates.values()]
    worlds.close()
    print(f"min_success_rate={min(rates):.4f}")


if __name__ == "__main__":
    main()
