"""Joint-trace standardisation fitted on the training set and saved with the model.

Raw joint angles are a poor input: the trajectories of different episodes differ by a few hundredths of a
radian around a large shared motion (every pick lifts the same way), and the gripper channels are on
another scale. A linear probe on raw resampled traces tells the grasped object in 45% of the test picks;
after standardising each (step, joint) entry by the training set's mean and standard deviation, in 97.5%
(``bench/joint_probe.py``, which also shows pick location 85 -> 100% and pour quantity at 100% either way).
The captioner and M2T both read the trace through this module.

The statistics are buffers, so ``save_pretrained``/``from_pretrained`` carry them in ``model.safetensors``
(the way lerobot's policies carry their normalisation stats).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

# Entries that barely vary over the training set (an idle arm's first steps) are divided by at least this
# (radians, or the gripper's own unit), so noise in them is not blown up at test time.
MIN_STD = 1e-2
# Bound of the per-task standardised trace (``TaskJointNormalizer``), in standard deviations.
TASK_Z_CLIP = 5.0


class JointNormalizer(nn.Module):
    """``(joints - mean) / std`` per (step, joint), with statistics from ``fit``.

    Args:
        n_steps: Trace length T the model reads.
        joint_dim: Values per step D.
    """

    def __init__(self, n_steps: int, joint_dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(n_steps, joint_dim))
        self.register_buffer("std", torch.ones(n_steps, joint_dim))

    @torch.no_grad()
    def fit(self, traces: Tensor) -> None:
        """Set the statistics from training traces.

        Args:
            traces: (N, T, D) joint traces as the model reads them (resampled or padded).

        Raises:
            ValueError: If ``traces`` does not have the shape the model reads, or is empty.
        """
        if traces.dim() != 3 or tuple(traces.shape[1:]) != tuple(self.mean.shape) or traces.shape[0] == 0:
            raise ValueError(
                f"Joint statistics need (N >= 1, {self.mean.shape[0]}, {self.mean.shape[1]}) traces. "
                f"Got {tuple(traces.shape)}."
            )
        traces = traces.to(self.mean.device, torch.float32)
        self.mean.copy_(traces.mean(0))
        std = traces.std(0, unbiased=False) if traces.shape[0] > 1 else torch.ones_like(self.std)
        self.std.copy_(std.clamp_min(MIN_STD))

    def forward(self, joints: Tensor) -> Tensor:
        """(B, T, D) raw joints -> (B, T, D) standardised joints (identity before ``fit``)."""
        return (joints - self.mean) / self.std


def fit_joint_normalizers(model: nn.Module, traces: Tensor) -> int:
    """Fit every ``JointNormalizer`` inside ``model`` on ``traces``; returns how many there were."""
    normalizers = [m for m in model.modules() if isinstance(m, JointNormalizer)]
    for m in normalizers:
        m.fit(traces)
    return len(normalizers)


class TaskJointNormalizer(nn.Module):
    """``(joints - mean_a) / std_a`` per (step, joint) for every task ``a``, each fitted on its own episodes.

    One set of statistics over all tasks spreads each entry over five different motions: a gripper's
    closed value at a Pick's grasp (mug 0.637, soda can 0.612, jar 0.650 on the v3 data, each within
    0.002) sits 0.07 standard deviations apart, because at that step other tasks' grippers are open or
    closed on other things. Standardised within Pick the same values lie several deviations apart: a
    linear probe on the per-task standardised trace names Pick's object in 97.5% of the test episodes,
    on the one standardised over all tasks in 90% (``bench/joint_probe.py``).

    Args:
        n_tasks: Number of tasks A (the tag classes of "action").
        n_steps: Trace length T the model reads.
        joint_dim: Values per step D.
    """

    def __init__(self, n_tasks: int, n_steps: int, joint_dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(n_tasks, n_steps, joint_dim))
        self.register_buffer("std", torch.ones(n_tasks, n_steps, joint_dim))

    @torch.no_grad()
    def fit(self, traces: Tensor, tasks: Tensor) -> None:
        """Set each task's statistics from its training traces (a task without two episodes keeps 0 and 1).

        Args:
            traces: (N, T, D) joint traces as the model reads them.
            tasks: (N,) task index of each trace, in ``[0, n_tasks)``.

        Raises:
            ValueError: On shapes that do not match the module or task indices out of range.
        """
        n_tasks = self.mean.shape[0]
        if traces.dim() != 3 or tuple(traces.shape[1:]) != tuple(self.mean.shape[1:]) or traces.shape[0] == 0:
            raise ValueError(
                f"Per-task joint statistics need (N >= 1, {self.mean.shape[1]}, {self.mean.shape[2]}) "
                f"traces. Got {tuple(traces.shape)}."
            )
        tasks = torch.as_tensor(tasks, dtype=torch.long)
        if tasks.shape != (traces.shape[0],) or bool((tasks < 0).any()) or bool((tasks >= n_tasks).any()):
            raise ValueError(
                f"`tasks` must hold one index in [0, {n_tasks}) per trace ({traces.shape[0]}). "
                f"Got shape {tuple(tasks.shape)}, values {sorted(set(tasks.tolist()))[:10]}."
            )
        traces = traces.to(self.mean.device, torch.float32)
        for a in range(n_tasks):
            own = traces[tasks.to(traces.device) == a]
            if own.shape[0] < 2:
                continue
            self.mean[a].copy_(own.mean(0))
            self.std[a].copy_(own.std(0, unbiased=False).clamp_min(MIN_STD))

    def forward(self, joints: Tensor) -> Tensor:
        """(B, T, D) raw joints -> (B, A, T, D): the trace standardised with every task's statistics.

        Values are clipped to +-``TASK_Z_CLIP``: read with another task's statistics, an entry that stays
        put within that task (its deviation clamped to ``MIN_STD``) lies hundreds of deviations off, and
        unclipped such entries made the heads' loss and gradient norm explode (loss 7 at step 540).
        """
        return ((joints[:, None] - self.mean) / self.std).clamp(-TASK_Z_CLIP, TASK_Z_CLIP)


def fit_task_normalizers(model: nn.Module, traces: Tensor, tasks: Tensor) -> int:
    """Fit every ``TaskJointNormalizer`` inside ``model``; returns how many there were."""
    normalizers = [m for m in model.modules() if isinstance(m, TaskJointNormalizer)]
    for m in normalizers:
        m.fit(traces, tasks)
    return len(normalizers)
