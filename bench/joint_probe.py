"""What the joint trace alone tells: a linear probe per (task, tag) on four readings of the trace.

    python bench/joint_probe.py --train TRAIN_ROOT --test TEST_ROOT [--steps 64] [--gru]

For each (task, tag) pair below, a softmax regression is fitted on the training episodes and scored on the
test episodes, once per reading of the trace (resampled to `--steps`): standardised per (step, joint) with
the statistics of the task's own training episodes (`task_std`), with those of all training episodes (what
the captioner's joint encoder and trace probes read, ``robodesc.models.normalize``: `all_tasks_std`), the
raw trace (`raw`), and each gripper's most-closed value on `--grasp-bins` bins (the grasp-width features of
``robodesc.models.captioner.trace_probe``: `grasp`). Prints one line per pair with the four test accuracies.

With `--gru`, two small recurrent readers of the standardised trace are trained per pair as the
captioner's joint encoder is (ReLU(Linear) -> GRU of width 256, minibatches of 6 for 1,200 Adam steps at
1e-3): one classifies from the GRU's last state (what the thesis decoder starts from), one from the max over
time of its outputs (``--model.joint_max_pool``). Slow: ~80 s per reader and pair.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

PAIRS = (
    ("pick", "direction"),
    ("pick", "object"),
    ("exchange", "object"),
    ("pour", "direction"),
    ("pour", "object1"),
    ("pour", "quantity"),
)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", required=True, help="training dataset root")
    p.add_argument("--test", required=True, help="test dataset root")
    p.add_argument("--steps", type=int, default=64, help="trace length after resampling")
    p.add_argument("--iters", type=int, default=300, help="full-batch Adam steps")
    p.add_argument("--gru", action="store_true", help="also train GRU readers (last state vs max-pool)")
    p.add_argument("--grasp-bins", type=int, default=256, help="bins of the grasp-width features")
    args = p.parse_args()

    import torch
    import torch.nn.functional as F  # noqa: N812

    from robodesc.data.episodes import DatasetConfig, EpisodeIndex, resample_joints
    from robodesc.models.captioner.trace_probe import GRASP_RANGE, grasp_bins
    from robodesc.models.normalize import JointNormalizer

    torch.manual_seed(0)
    indexes = {
        name: EpisodeIndex.load(DatasetConfig(root=root))
        for name, root in (("train", args.train), ("test", args.test))
    }

    def data(index: EpisodeIndex, task: str, key: str) -> tuple[torch.Tensor, list[str]]:
        rows = [(i, json.loads(t)) for i, t in enumerate(index.tags)]
        rows = [(i, t) for i, t in rows if t["task"] == task]
        traces = torch.stack([resample_joints(index.joints(i), args.steps) for i, _ in rows])
        return traces, [t[key] for _, t in rows]

    # the trace probes' grasp-width features: each gripper's most-closed value on bins
    centers = torch.linspace(*GRASP_RANGE, args.grasp_bins)
    grasp = lambda x: grasp_bins(x, centers)  # noqa: E731
    train_index = indexes["train"]
    every = torch.stack([resample_joints(train_index.joints(i), args.steps) for i in range(len(train_index))])
    overall = JointNormalizer(args.steps, every.shape[-1])
    overall.fit(every)
    for task, key in PAIRS:
        x_tr, y_tr = data(indexes["train"], task, key)
        x_te, y_te = data(indexes["test"], task, key)
        classes = sorted(set(y_tr))
        t_tr = torch.tensor([classes.index(v) for v in y_tr])
        t_te = torch.tensor([classes.index(v) if v in classes else -1 for v in y_te])
        norm = JointNormalizer(args.steps, x_tr.shape[-1])
        norm.fit(x_tr)
        accs = {}
        features = (
            ("task_std", norm),
            ("all_tasks_std", overall),
            ("raw", lambda x: x),
            ("grasp", grasp),
        )
        for name, f in features:
            a, b = f(x_tr).flatten(1), f(x_te).flatten(1)
            w = torch.zeros(a.shape[1], len(classes), requires_grad=True)
            bias = torch.zeros(len(classes), requires_grad=True)
            opt = torch.optim.Adam([w, bias], lr=1e-2)
            for _ in range(args.iters):
                loss = F.cross_entropy(a @ w + bias, t_tr) + 1e-3 * (w**2).sum()
                opt.zero_grad()
                loss.backward()
                opt.step()
            accs[name] = ((b @ w + bias).argmax(1) == t_te).float().mean().item()
        if args.gru:
            for readout in ("last", "max"):
                accs[f"gru_{readout}"] = gru_probe(norm(x_tr), t_tr, norm(x_te), t_te, len(classes), readout)
        extra = "".join(f" {k}={v:.3f}" for k, v in accs.items() if k.startswith("gru_"))
        print(
            f"{task:5s} {key:10s} classes={len(classes):2d} train={len(y_tr):4d} test={len(y_te):3d} "
            f"task_std={accs['task_std']:.3f} all_tasks_std={accs['all_tasks_std']:.3f} "
            f"raw={accs['raw']:.3f} grasp={accs['grasp']:.3f}{extra}",
            flush=True,
        )


def gru_probe(z_tr, t_tr, z_te, t_te, n_classes: int, readout: str, steps: int = 1200) -> float:
    """Test accuracy of ReLU(Linear) -> GRU -> (last state | max over time) -> Linear, minibatch Adam."""
    import torch
    import torch.nn.functional as F  # noqa: N812
    from torch import nn

    torch.manual_seed(0)
    width = 256
    proj, gru = nn.Linear(z_tr.shape[-1], width), nn.GRU(width, width, batch_first=True)
    out = nn.Linear(width, n_classes)
    params = [*proj.parameters(), *gru.parameters(), *out.parameters()]
    drop = nn.Dropout(0.2)

    def logits(z):
        states, last = gru(drop(F.relu(proj(z))))
        return out(last[0] if readout == "last" else states.max(dim=1).values)

    opt = torch.optim.Adam(params, lr=1e-3)
    for _ in range(steps):
        b = torch.randint(0, len(z_tr), (6,))
        loss = F.cross_entropy(logits(z_tr[b]), t_tr[b])
        opt.zero_grad()
        loss.backward()
        opt.step()
    drop.eval()
    with torch.no_grad():
        return (logits(z_te).argmax(1) == t_te).float().mean().item()


if __name__ == "__main__":
    main()
