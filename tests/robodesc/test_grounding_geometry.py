"""The event geometry of hand-made joint traces: how far and how fast the held object turned."""

import numpy as np
import torch

from dataset_builder.world.sim import scene_geometry
from robodesc.data.grounding import GEOMETRY_NAMES, episode_grounding
from robodesc.models.captioner.grounded import RoleHeads


def _tilt(peak_deg: float, deg_per_step: float, n: int = 120) -> dict[str, float]:
    """A left-arm trace: grasp at step 5, wrist_3 turned to `peak_deg` at `deg_per_step`, back."""
    states = np.zeros((n, 14))
    states[:, [6, 13]] = 1.0
    states[5:, 6] = 0.3
    up = np.minimum(np.arange(n - 10) * deg_per_step, peak_deg)
    states[10:, 5] = np.deg2rad(up)
    g = episode_grounding(states, None, 5.0, scene_geometry(128))
    return dict(zip(GEOMETRY_NAMES, g["geometry"], strict=True))


def test_the_turn_is_measured_in_size_and_speed():
    full, partial = _tilt(112.0, 2.0), _tilt(90.0, 1.0)
    assert abs(full["turn_deg"] * 180 - 112.0) < 1.0 and abs(partial["turn_deg"] * 180 - 90.0) < 1.0
    assert abs(full["turn_rate"] * 180 - 2.0 * 5.0) < 0.5  # deg/s at 5 fps
    assert full["turn_rate"] > 1.8 * partial["turn_rate"]
    assert _tilt(0.0, 1.0)["turn_rate"] == 0.0  # nothing turned


def test_the_trace_roles_read_the_geometry_itself():
    heads = RoleHeads(trunk_dim=8 + len(GEOMETRY_NAMES), crops=False, geometry_dim=len(GEOMETRY_NAMES))
    heads.eval()
    trunk = torch.zeros(2, 8 + len(GEOMETRY_NAMES), requires_grad=True)
    logits = heads(trunk)
    logits[next(r for r in heads.roles if r.value == "quantity")].sum().backward()
    # through the skip, every geometry column moves the quantity logits even where the trunk's ReLU is off
    grad = trunk.grad[:, 8:]
    assert grad.abs().sum() > 0 and heads.heads["quantity"].in_features == 128 + len(GEOMETRY_NAMES)
