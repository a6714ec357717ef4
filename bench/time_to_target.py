"""Training time to a tag-metric target: every saved checkpoint of a training run, evaluated on a test set.

    python bench/time_to_target.py RUN_DIR --test ROOT [--target 93.2] [--strategy beam]

RUN_DIR is a `robodesc.train` output folder (its `checkpoints/<step>/` folders). Each checkpoint is decoded
on the test set and scored with the thesis' "all" metric; its training time is the time from the run's
start (`train_config.json` written) to the checkpoint's save, as the file system recorded them, so it is the
wall time of that run on that machine with whatever else ran beside it (say so when reporting it). Prints
one line per checkpoint and, last, `time_to_target_s=<seconds>` (or `not reached`).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from robodesc.checkpoints import TRAINING_STATE_DIR, TRAINING_STEP_FILE  # noqa: E402
from robodesc.constants import TRAIN_CONFIG_FILE, WEIGHTS_FILE  # noqa: E402


def checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """(step, folder) of every saved checkpoint of a run, by step."""
    folder = run_dir / "checkpoints"
    if not folder.is_dir():
        raise SystemExit(f"{run_dir} is not a robodesc.train output folder: no checkpoints/ inside.")
    found = [(int(p.name), p) for p in folder.iterdir() if p.name.isdigit() and (p / WEIGHTS_FILE).is_file()]
    if not found:
        raise SystemExit(f"{folder} holds no saved checkpoint.")
    return sorted(found)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--test", required=True, help="test dataset root")
    p.add_argument("--target", type=float, default=93.2, help="the 'all' tag metric to reach (%%)")
    p.add_argument("--strategy", default="beam", choices=("beam", "greedy"))
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()

    import torch

    from robodesc.data import DatasetConfig
    from robodesc.evaluate import eval_dataset, load_checkpoint
    from robodesc.metrics import compute_tag_metrics
    from robodesc.predict import predict

    torch.set_num_threads(args.threads)
    start_file = args.run_dir / TRAIN_CONFIG_FILE
    if not start_file.is_file():
        raise SystemExit(f"{args.run_dir} has no {TRAIN_CONFIG_FILE}: not a robodesc.train output folder.")
    t_start = start_file.stat().st_mtime
    reached = None
    dataset = None
    for step, folder in checkpoints(args.run_dir):
        model, train_config = load_checkpoint(str(folder), "cpu")
        if dataset is None:  # same model inputs for every checkpoint of a run
            dataset = eval_dataset(model, train_config, DatasetConfig(root=args.test), None, False)
        predictions = predict(model, dataset, args.strategy, 32, None, False)
        score = compute_tag_metrics(predictions, [dataset.index.tags[i] for i, _ in dataset.samples])["all"]
        # written with the weights at each save, and never rewritten after
        elapsed = (folder / TRAINING_STATE_DIR / TRAINING_STEP_FILE).stat().st_mtime - t_start
        print(f"step {step:6d}  train time {elapsed:7.0f} s  all {score:6.2f}%", flush=True)
        if reached is None and score >= args.target:
            reached = elapsed
    print(f"episodes={len(dataset)} target={args.target}")
    print(f"time_to_target_s={reached:.0f}" if reached is not None else "time_to_target_s=not reached")


if __name__ == "__main__":
    main()
