"""Fitted trace probes (ours, not in the thesis): what the joint trace alone says, decided before decoding.

The tags a robot's own motion fixes (which object it held, how far it poured) are in the 14-D trace, and a
softmax regression on the standardised trace reads them off better than the captioner, trained end to end,
learns to name them. So beside the trained model sits one small regression per (task, tag key), fitted
once on the training episodes before training starts (full batch, seconds; no gradient ever reaches the
captioner from it):

    features  x = [vec(J); max_t J; min_t J; bins(g)]        J the trace standardised per (step, joint)
                                                              over all training episodes, g each gripper's
                                                              most-closed value (its grasp width)
    per task a and key k:  logits_k = W_k^a x + b_k^a         values never seen with a: never predicted

Which feature set a (task, key) uses (the grasp widths alone, the trace alone, or both) and how good it is
are chosen by k-fold cross-validation on the training episodes; only a probe whose cross-validated accuracy
reaches ``CaptionerConfig.trace_probe_min_accuracy`` answers. Where it answers (per example, for the action
the tag heads name), decoding may not write the words of the key's other values: the probe decides the
key, the decoder writes the sentence. Colours are never probed (the trace does not see them), nor keys with
a single value per task. What was held (``HELD_KEYS``) is named only for a grasp like the action's training
grasps (each gripper's most-closed value within ``SUPPORT_TOLERANCE`` of one seen in training): an object
of another size closes the gripper elsewhere, and there the heads and the images decide.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from robodesc.models.captioner.tags import IGNORE_TAG, encode_tag_targets
from robodesc.models.normalize import JointNormalizer

# Gripper openings in the 14-D trace (left arm first: 6 joints + gripper per arm), and their range
# (1 = open; the Robotiq fingers overshoot to ~1.034) that the grasp-width bins cover.
GRIPPER_CHANNELS = (6, 13)
GRASP_RANGE = (-0.05, 1.1)
# Tag keys a trace probe may answer for: what was held and how much was poured, never a colour.
PROBE_KEYS = ("quantity", "object", "object1", "object2")
# Keys naming what a gripper held: their probes answer only for grasps like the training ones (below).
HELD_KEYS = ("object", "object1")
# Bins of the grasp-width features per gripper (fine enough to tell objects a few mm apart).
PROBE_GRASP_BINS = 256
# The logit of a value the task never had in training (never predicted).
UNSEEN_LOGIT = -1e4
# The grasps seen per action: each gripper's most-closed value on this many bins over its range, marked
# within SUPPORT_TOLERANCE of a training episode of the action (one object's scripted grasp closes the
# gripper to within a few thousandths; docs/design.md).
SUPPORT_BINS = 1024
SUPPORT_TOLERANCE = 0.0025


def most_closed(raw_trace: Tensor) -> Tensor:
    """(B, 2): each gripper's most-closed value over the (B, T, D) trace (how wide what it held was)."""
    return raw_trace[..., list(GRIPPER_CHANNELS)].amin(dim=1).clamp(*GRASP_RANGE)


def grasp_bins(raw_trace: Tensor, centers: Tensor) -> Tensor:
    """(B, 2 * n): each gripper's most-closed value over the (B, T, D) trace on Gaussian bins at ``centers``.

    Each gripper's n bins sum to ~1 (the bin width is the spacing of ``centers``).
    """
    closed = most_closed(raw_trace)  # (B, 2)
    width = centers[1] - centers[0]
    bins = torch.exp(-0.5 * ((closed[..., None] - centers) / width) ** 2)  # (B, 2, n)
    return (bins / bins.sum(dim=-1, keepdim=True).clamp_min(1e-6)).flatten(1)


class TraceProbe(nn.Module):
    """One softmax regression per (action, tag key) on fixed trace features, fitted with ``fit``.

    Args:
        classes: ``{key: values}`` of the tag heads (``tag_classes_of``); must have an "action" key.
        n_steps: Trace length T the model reads.
        joint_dim: Values per step D.
        keys: The keys it may answer for (those absent from ``classes`` are ignored).
        grasp_bins: Bins of the grasp-width features per gripper.

    Raises:
        ValueError: If ``classes`` has no "action" key.
    """

    def __init__(
        self,
        classes: Mapping[str, Sequence[str]],
        n_steps: int,
        joint_dim: int,
        keys: Sequence[str] = PROBE_KEYS,
        grasp_bins: int = PROBE_GRASP_BINS,
    ) -> None:
        super().__init__()
        if "action" not in classes:
            raise ValueError(f"A trace probe is per action; the tag keys are {list(classes)}.")
        self.actions = list(classes["action"])
        self.keys = [k for k in classes if k in keys]
        self.classes = {k: list(classes[k]) for k in self.keys}
        self.sizes = [len(classes[k]) for k in self.keys]
        self.n_trace = (n_steps + 2) * joint_dim
        n_features = self.n_trace + len(GRIPPER_CHANNELS) * grasp_bins
        self.norm = JointNormalizer(n_steps, joint_dim)
        self.register_buffer("grasp_centers", torch.linspace(*GRASP_RANGE, grasp_bins), persistent=False)
        A, S = len(self.actions), sum(self.sizes)
        self.register_buffer("weight", torch.zeros(A, n_features, S))  # (A, F, S)
        self.register_buffer("bias", torch.zeros(A, S))  # (A, S)
        # cross-validated accuracy of each (action, key) probe; 0 = not fitted (never answers)
        self.register_buffer("accuracy", torch.zeros(A, len(self.keys)))  # (A, K)
        # the keys naming what was held, and the grasp widths seen per action and gripper
        held = torch.tensor([k in HELD_KEYS for k in self.keys], dtype=torch.bool)
        self.register_buffer("held", held, persistent=False)  # (K,)
        support = torch.ones(A, len(GRIPPER_CHANNELS), SUPPORT_BINS, dtype=torch.bool)
        self.register_buffer("grasp_support", support)  # (A, 2, bins)
        self.register_buffer("support_centers", torch.linspace(*GRASP_RANGE, SUPPORT_BINS), persistent=False)

    def supported(self, raw_trace: Tensor, action: Tensor) -> Tensor:
        """(B,) whether both grippers' most-closed values lie near training grasps of the action."""
        closed = most_closed(raw_trace)  # (B, 2)
        step = self.support_centers[1] - self.support_centers[0]
        bins = ((closed - self.support_centers[0]) / step).round().long().clamp(0, SUPPORT_BINS - 1)  # (B, 2)
        support = self.grasp_support[action]  # (B, 2, bins)
        return support.gather(2, bins[..., None]).squeeze(2).all(dim=1)  # (B,)

    def features(self, raw_trace: Tensor) -> Tensor:
        """(B, T, D) raw joint trace -> (B, F) features: standardised trace, its max and min, grasp bins."""
        z = self.norm(raw_trace)
        grasp = grasp_bins(raw_trace, self.grasp_centers)
        return torch.cat([z.flatten(1), z.amax(dim=1), z.amin(dim=1), grasp], dim=1)

    def forward(self, raw_trace: Tensor, action: Tensor) -> tuple[list[Tensor], Tensor]:
        """Each key's logits under the given actions.

        Args:
            raw_trace: (B, T, D) joint trace before standardisation.
            action: (B,) index of each example's action in ``classes["action"]``.

        Returns:
            Logits per key [(B, n_k)] and the (B, K) cross-validated accuracy of the probe that produced
            them (0 where none was fitted, and for what was held when the grasp is unlike the training
            grasps of the action).
        """
        x = self.features(raw_trace)  # (B, F)
        logits = torch.einsum("bf,bfs->bs", x, self.weight[action]) + self.bias[action]  # (B, S)
        # what was held is not named from a grasp unlike every training grasp of the action
        seen = ~self.held | self.supported(raw_trace, action)[:, None]  # (B, K)
        return list(logits.split(self.sizes, dim=-1)), self.accuracy[action] * seen

    def answering(self, min_accuracy: float) -> dict[str, dict[str, float]]:
        """``{action: {key: cross-validated accuracy}}`` of the probes that answer at ``min_accuracy``."""
        report: dict[str, dict[str, float]] = {}
        for a, k in (self.accuracy >= min_accuracy).nonzero().tolist():
            report.setdefault(self.actions[a], {})[self.keys[k]] = round(float(self.accuracy[a, k]), 4)
        return report

    @torch.no_grad()
    def fit(
        self,
        traces: Tensor,
        tags: Sequence[str | Mapping[str, str]],
        folds: int = 5,
        l2: float = 1e-3,
        iters: int = 100,
        lr: float = 1.0,
        seed: int = 0,
    ) -> dict[str, dict[str, float]]:
        """Fit the standardisation and every (action, key) probe on training episodes.

        For each action and key with at least two values among that action's episodes, the feature set
        (grasp widths alone, trace alone, or both) with the best ``folds``-fold cross-validated accuracy
        is fitted on all of them (L-BFGS from zero, L2 ``l2``); the accuracy is stored.

        Args:
            traces: (N, T, D) raw joint traces as the model reads them.
            tags: The N episodes' stored tags (JSON strings or dicts).
            folds: Cross-validation folds (fewer with fewer episodes; a pair with under 4 is skipped).
            l2: L2 penalty on the weights.
            iters: L-BFGS iterations per fit.
            lr: L-BFGS step size.
            seed: Seed of the fold assignment.

        Returns:
            ``{action: {key: cross-validated accuracy}}`` of the fitted probes.

        Raises:
            ValueError: If ``traces`` and ``tags`` differ in length.
        """
        if len(traces) != len(tags):
            n_traces, n_tags = len(traces), len(tags)
            raise ValueError(f"Fitting trace probes needs one tag set per trace: {n_traces} vs {n_tags}.")
        self.norm.fit(traces)
        x = self.features(traces.to(self.weight.device, torch.float32))  # (N, F)
        targets = encode_tag_targets(tags, {"action": self.actions, **self.classes}, x.device)  # (N, 1+K)
        trace_only = torch.zeros(x.shape[1], dtype=torch.bool, device=x.device)
        trace_only[: self.n_trace] = True
        masks = (~trace_only, trace_only, torch.ones_like(trace_only))  # the smallest set first
        offsets = [sum(self.sizes[:k]) for k in range(len(self.keys))]
        self.weight.zero_(), self.bias.zero_(), self.accuracy.zero_()
        closed = most_closed(traces.to(x))  # (N, 2)
        report: dict[str, dict[str, float]] = {}
        gen = torch.Generator().manual_seed(seed)
        for a, action in enumerate(self.actions):
            widths = closed[targets[:, 0] == a]  # (N_a, 2)
            near = (widths[:, :, None] - self.support_centers).abs() <= SUPPORT_TOLERANCE  # (N_a, 2, bins)
            self.grasp_support[a] = near.any(dim=0)
            for k, key in enumerate(self.keys):
                rows = ((targets[:, 0] == a) & (targets[:, 1 + k] != IGNORE_TAG)).nonzero().squeeze(1)
                y_all = targets[rows, 1 + k]
                seen = sorted(set(y_all.tolist()))
                if len(seen) < 2 or len(rows) < 4:
                    continue
                y = torch.tensor([seen.index(v) for v in y_all.tolist()], device=x.device)
                fold = torch.randperm(len(rows), generator=gen).to(x.device) % min(folds, len(rows))
                scores = [_cv_accuracy(x[rows] * m, y, len(seen), fold, l2, iters, lr) for m in masks]
                best = max(range(len(masks)), key=lambda i: (scores[i], -i))  # ties: the smaller set
                w, b = _softmax_regression(x[rows] * masks[best], y, len(seen), l2, iters, lr)
                cols = torch.tensor([offsets[k] + v for v in seen], device=x.device)
                self.weight[a][:, cols] = w * masks[best][:, None]
                self.bias[a, offsets[k] : offsets[k] + self.sizes[k]] = UNSEEN_LOGIT
                self.bias[a, cols] = b
                self.accuracy[a, k] = scores[best]
                report.setdefault(action, {})[key] = scores[best]
        return report


def _softmax_regression(
    x: Tensor, y: Tensor, n_classes: int, l2: float, iters: int, lr: float
) -> tuple[Tensor, Tensor]:
    """(F, C) weights and (C,) bias of an L2-regularised softmax regression (L-BFGS from zero).

    The objective is convex: L-BFGS goes to its one minimum (Adam, moving every weight by about ``lr``
    per step whatever its gradient's size, let a hundred uninformative trace values outvote the four
    that tell Pour's quantity on small training sets).
    """
    with torch.enable_grad():
        w = torch.zeros(x.shape[1], n_classes, device=x.device, requires_grad=True)
        b = torch.zeros(n_classes, device=x.device, requires_grad=True)
        opt = torch.optim.LBFGS([w, b], lr=lr, max_iter=iters, line_search_fn="strong_wolfe")

        def closure() -> Tensor:
            opt.zero_grad()
            loss = F.cross_entropy(x @ w + b, y) + l2 * w.square().sum()
            loss.backward()
            return loss

        opt.step(closure)
    return w.detach(), b.detach()


def _cv_accuracy(
    x: Tensor, y: Tensor, n_classes: int, fold: Tensor, l2: float, iters: int, lr: float
) -> float:
    """Accuracy of held-out predictions over the folds (each episode predicted once, by the others' fit)."""
    right = 0
    for f in fold.unique().tolist():
        held = fold == f
        if held.all():
            continue
        w, b = _softmax_regression(x[~held], y[~held], n_classes, l2, iters, lr)
        right += int(((x[held] @ w + b).argmax(dim=1) == y[held]).sum())
    return right / len(y)


def format_probe_report(report: Mapping[str, Mapping[str, float]]) -> str:
    """``pick/object 100.0%, pour/quantity 98.0%, ...`` (or "none" when no pair had two values)."""
    parts = [f"{a}/{k} {100 * acc:.1f}%" for a, keys in report.items() for k, acc in keys.items()]
    return ", ".join(parts) or "none (no task had two values of a probed key)"
