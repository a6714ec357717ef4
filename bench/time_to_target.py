"""Training time to a tag-metric target on the validation split, and the test score of the step chosen.

    python bench/time_to_target.py RUN_DIR --val VAL_ROOT [--test TEST_ROOT] [--target 93.2]

RUN_DIR is a `robodesc.train` output folder (its `checkpoints/<step>/` folders). Each checkpoint is decoded
on the validation set and scored with the thesis' "all" metric; its training time is the time from the
run's start (`train_config.json` written) to the checkpoint's save, as the file system recorded them, so it
is the wall time of that run on that machine with whatever else ran beside it (say so when reporting it).
The first checkpoint that reaches the target on val is the chosen one; with `--test` it alone is scored on
the test set (test never chooses). Prints one line per checkpoint, then `time_to_target_s=<seconds>` (or
`not reached`) and `test_all_at_target=<percent>`.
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
    p.add_argument("--val", required=True, help="validation dataset root (chooses the step)")
    p.add_argument("--test", default=None, help="test dataset root (scores the chosen step only)")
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

    def score(folder: Path, root: str) -> tuple[float, int]:
        model, train_config = load_checkpoint(str(folder), "cpu")
        dataset = eval_dataset(model, train_config, DatasetConfig(root=root), None, False)
        predictions = predict(model, dataset, args.strategy, 32, None, False)
        tags = [dataset.index.tags[i] for i, _ in dataset.samples]
        return compute_tag_metrics(predictions, tags)["all"], len(dataset)

    reached = None
    for step, folder in checkpoints(args.run_dir):
        val_all, n_val = score(folder, args.val)
        # written with the weights at each save, and never rewritten after
        elapsed = (folder / TRAINING_STATE_DIR / TRAINING_STEP_FILE).stat().st_mtime - t_start
        print(f"step {step:6d}  train time {elapsed:7.0f} s  val all {val_all:6.2f}%", flush=True)
        if reached is None and val_all >= args.target:
            reached = (elapsed, folder)
    print(f"val_episodes={n_val} target={args.target}")
    if reached is None:
        print("time_to_target_s=not reached")
        return
    print(f"time_to_target_s={reached[0]:.0f} step={reached[1].name}")
    if args.test is not None:
        test_all, n_test = score(reached[1], args.test)
        print(f"test_all_at_target={test_all:.2f} test_episodes={n_test}")


if __name__ == "__main__":
    main()
