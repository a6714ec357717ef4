"""Joint-trace standardisation fitted on the training set and saved with the model.

Raw joint angles are a poor input: the trajectories of different episodes differ by a few hundredths of a
radian around a large shared motion (every pick lifts the same way), and the gripper channels are on
another scale. Each (step, joint) entry is standardised by the training set's mean and standard deviation
(``RobodescModel.fit_data_statistics``); ``docs/design.md`` says what that changes. The captioner and M2T
both read the trace through this module.

The statistics are buffers, so ``save_pretrained``/``from_pretrained`` carry them in ``model.safetensors``
(the way lerobot's policies carry their normalisation stats).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

# Entries that barely vary over the training set (an idle arm's first steps) are divided by at least this
# (radians, or the gripper's own unit), so noise in them is not blown up at test time.
MIN_STD = 1e-2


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
