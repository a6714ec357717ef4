"""The fitted trace probes on their own: cross-validated and test accuracy per (task, key), and fit time.

    python bench/trace_probe.py --train TRAIN_ROOT --test TEST_ROOT [--steps 64] [--threads 1]

Fits ``robodesc.models.captioner.trace_probe.TraceProbe`` on the training episodes exactly as
``robodesc.train`` does before training (the trace resampled to ``--steps``), then scores each (task, key)
probe on the test episodes under their true action. Prints one line per fitted pair (the 5-fold
cross-validated accuracy on train, the test accuracy, and whether it answers at the default threshold)
and, last, ``fit_s=<seconds>``. This is where the README's trace-probe numbers come from.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", required=True, help="training dataset root")
    p.add_argument("--test", required=True, help="test dataset root")
    p.add_argument("--steps", type=int, default=64, help="trace length after resampling (the model's)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    args = p.parse_args()

    import torch

    from robodesc.data.episodes import DatasetConfig, EpisodeIndex, resample_joints
    from robodesc.models.captioner import CaptionerConfig
    from robodesc.models.captioner.tags import IGNORE_TAG, encode_tag_targets, tag_classes_of
    from robodesc.models.captioner.trace_probe import TraceProbe

    torch.set_num_threads(args.threads)

    def load(root: str) -> tuple[torch.Tensor, list[str]]:
        index = EpisodeIndex.load(DatasetConfig(root=root))
        traces = torch.stack([resample_joints(index.joints(i), args.steps) for i in range(len(index))])
        return traces, list(index.tags)

    (x_tr, t_tr), (x_te, t_te) = load(args.train), load(args.test)
    classes = tag_classes_of(t_tr)
    probe = TraceProbe(classes, args.steps, x_tr.shape[-1])
    start = time.perf_counter()
    report = probe.fit(x_tr, t_tr)
    fit_s = time.perf_counter() - start
    threshold = CaptionerConfig.trace_probe_min_accuracy
    keys = list(classes)
    targets = encode_tag_targets(t_te, classes, torch.device("cpu"))
    action = targets[:, keys.index("action")]
    with torch.no_grad():
        logits, _ = probe(x_te, action)
    for task, scores in report.items():
        for key, cv in scores.items():
            truth = targets[:, keys.index(key)]
            rows = (action == classes["action"].index(task)) & (truth != IGNORE_TAG)
            pred = logits[probe.keys.index(key)].argmax(dim=1)
            test = float((pred[rows] == truth[rows]).float().mean()) if rows.any() else float("nan")
            print(
                f"{task:8s} {key:9s} cv={cv:.3f} test={test:.3f} (n={int(rows.sum())}) "
                f"answers={'yes' if cv >= threshold else 'no'}",
                flush=True,
            )
    print(f"fit_s={fit_s:.1f}")


if __name__ == "__main__":
    main()
