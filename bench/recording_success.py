"""Expert success rates per task and per object, measured by a recording itself.

    python bench/recording_success.py data/robodesc [--log record.log]

A recording tries each slot's seed and retries a failed one with a new seed; the failures are in the
shards' stats files (`meta/robodesc_shard_stats.json`, recordings made with --workers) or in the log the
recorder wrote (`--log`, its "slot ... failed" warnings). Successes come from the dataset's own tags. The
object of a failed seed is re-derived by drawing the episode's spec from its seed (no simulation).
Prints one JSON line per task and `min_success_rate=<x>` over tasks and objects.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dataset_builder.distributed import SHARD_STATS, shard_dir  # noqa: E402
from dataset_builder.language.schema import Task  # noqa: E402
from dataset_builder.record import RecordConfig  # noqa: E402
from dataset_builder.tasks import TASKS  # noqa: E402

FAILED = re.compile(r"slot (\d+) (\w+) seed (\d+) failed: (.*)$")


def object_of(tags: dict) -> str:
    return tags.get("object1") or tags.get("object") or "-"


def failures(root: Path, log: Path | None) -> list[dict]:
    found = []
    for stats in sorted(shard_dir(root).glob(f"shard-*/meta/{SHARD_STATS}")):
        found += json.loads(stats.read_text())["failures"]
    if log is not None:
        for line in log.read_text(errors="replace").splitlines():
            m = FAILED.search(line)
            if m:
                found.append({"slot": int(m[1]), "task": m[2], "seed": int(m[3]), "reason": m[4]})
    return list({(f["task"], f["seed"]): f for f in found}.values())  # a log may repeat a warning


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", type=Path)
    p.add_argument("--log", type=Path, default=None)
    args = p.parse_args()
    from lerobot.datasets import LeRobotDataset

    prov = json.loads((args.root / "meta" / "robodesc.json").read_text())
    rc = prov["record_config"]
    cfg = RecordConfig(**{k: v for k, v in rc.items() if k in RecordConfig.__dataclass_fields__})
    ds = LeRobotDataset("local/stats", root=args.root)
    first = ds.meta.episodes["dataset_from_index"]
    tags = ds.hf_dataset.select_columns(["annotation.tags"])
    ok, tries = defaultdict(Counter), defaultdict(Counter)
    for a in first:
        t = json.loads(tags[int(a)]["annotation.tags"])
        ok[t["task"]][object_of(t)] += 1
        tries[t["task"]][object_of(t)] += 1
    reasons = defaultdict(Counter)
    for f in failures(args.root, args.log):
        task = Task(f["task"])
        spec = TASKS[task]().sample(np.random.default_rng(f["seed"]), cfg.choices().for_task(task))
        obj = getattr(spec, "object", None)
        if obj is not None:
            obj = obj.value
        else:  # Twist and Open have one object (jar lid, saucepan lid): the one their successes name
            obj = next(iter(ok[task.value])) if len(ok[task.value]) == 1 else "-"
        tries[task.value][obj] += 1
        reasons[task.value][f["reason"].split(":")[0][:50]] += 1
    rates = []
    for task in sorted(tries):
        n, k = sum(tries[task].values()), sum(ok[task].values())
        per_obj = {o: round(ok[task][o] / tries[task][o], 4) for o in sorted(tries[task])}
        line = {"task": task, "attempts": n, "successes": k, "success_rate": round(k / n, 4)}
        print(json.dumps(line | {"per_object": per_obj, "failures": dict(reasons[task])}), flush=True)
        rates += [k / n, *per_obj.values()]
    print(f"min_success_rate={min(rates):.4f}")


if __name__ == "__main__":
    main()
