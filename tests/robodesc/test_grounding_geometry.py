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


def _role(heads: RoleHeads, name: str):
    return next(r for r in heads.roles if r.value == name)


def test_the_trace_roles_read_the_geometry_itself():
    g = len(GEOMETRY_NAMES)
    heads = RoleHeads(trunk_dim=8 + g, crops=False, geometry_dim=g)
    heads.eval()
    trunk = torch.randn(2, 8 + g, requires_grad=True)
    logits = heads(trunk)
    logits[_role(heads, "agent")].sum().backward()
    # through the skip, every geometry column moves the agent logits even where the trunk's ReLU is off
    assert (trunk.grad[:, 8:].abs().sum(0) > 0).all() and heads.heads["agent"].in_features == 128 + g


def test_quantity_reads_the_geometry_alone():
    g = len(GEOMETRY_NAMES)
    heads = RoleHeads(trunk_dim=8 + g, crops=False, geometry_dim=g)
    heads.eval()
    trunk = torch.randn(2, 8 + g, requires_grad=True)
    heads(trunk)[_role(heads, "quantity")].sum().backward()
    assert heads.heads["quantity"].in_features == g
    assert (
        trunk.grad[:, :8].abs().sum() == 0 and trunk.grad[:, 8:].abs().sum() > 0
    )  # the trace encoding: no say
