"""Twist: the holder grasps the jar from the side, the twister grasps the lid top-down and turns it.

The holder approaches along +x (away from the robots) at mid-jar height with its fingers closing along
world y, on the collision-free "wrist up" IK branch (multi-seed IK); the twister is planned on the
*measured* lid position after the holder has closed (its fingers push the jar by a few mm), grasps the lid
top-down and turns only wrist_3, whose axis is then the tool axis and passes through the hinge axis. The
two grippers never share a height band: the holder's palm tops out ~4 cm above mid-jar, the twister's
fingertips stay on the lid, 6 cm above it.
"""

from __future__ import annotations

import numpy as np

from dataset_builder.faults import FaultKind
from dataset_builder.language.steps import StepKind
from dataset_builder.world.ik import grip_rotation
from policies_free_scripts.common import CLOSED, OPEN, Actions, Motion

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
TWIST_ANGLE = np.deg2rad(95.0)  # wrist_3 turn commanded to the twister (success needs >= 60 deg of lid)
TWIST_STEPS = 50
LID_BODY = "twist_jar_lid_main"  # the lid's body in the compiled model (robosuite naming)
LID_GRIP_DEPTH = 0.004  # twister grip site below the lid centre (pads then cover the 2 cm lid)


def expert(world, spec, steps=None, fault=None) -> Actions:
    """Scripted Twist for a `dataset_builder.tasks.twist.TwistSpec`, marking its steps in `steps`.

    `fault`: a `dataset_builder.faults.Fault` to make (None: none): the lid grasp off the lid
    (GRASP_OFFSET) or a turn of only part of the angle (TWIST_SHORT).
    """
    mo = Motion(world, steps, fault)
    turn = TWIST_ANGLE
    grasp_offset = np.zeros(3)
    if fault is not None:
        grasp_offset = fault.offset()
        if fault.kind is FaultKind.TWIST_SHORT:
            turn = TWIST_ANGLE * fault.amount
    holder, twister = spec.holder, spec.agent
    body = spec.body
    pos, _ = world.pose(body)
    R_side = grip_rotation(X, Y)
    pre, back = np.array([-0.13, 0.0, 0.05]), np.array([-0.07, 0.0, 0.0])
    if spec.approach_yaw:  # motion variation: the side approach turned about z
        Rz = _rot_z(spec.approach_yaw)
        R_side, pre, back = Rz @ R_side, Rz @ pre, Rz @ back
    # 1. holder: pre-grasp 13 cm back and 5 cm up, 7 cm back, then onto the jar's middle
    mo.begin(StepKind.APPROACH_SIDE, holder)
    yield from mo.to_pose(holder, pos + pre, R_side, 40, best=True)
    yield from mo.to_pose(holder, pos + back, R_side, 20)
    yield from mo.to_pose(holder, pos, R_side, 20)
    mo.begin(StepKind.GRASP_SIDE, holder)
    yield from mo.grip(holder, CLOSED, 15)
    # 2. twister: re-planned on the lid where it is now
    lid = world.d.xpos[world.m.body(LID_BODY).id].copy()
    R_top = mo.top_down(spec.approach_yaw)  # standard: top_down(0.0)
    mo.begin(StepKind.REACH, twister)
    yield from mo.to_pose(twister, lid + (0, 0, 0.10), R_top, 40, best=True)
    mo.begin(StepKind.LOWER, twister)
    yield from mo.to_pose(twister, lid - (0, 0, LID_GRIP_DEPTH) + grasp_offset, R_top, 25)
    mo.begin(StepKind.GRASP, twister)
    yield from mo.grip(twister, CLOSED, 15)
    # 3. turn wrist_3 only (the tool axis is the lid's axis)
    q = mo.q[twister].copy()
    q[5] += turn
    mo.begin(StepKind.TWIST, twister)
    yield from mo.move({twister: q}, TWIST_STEPS)
    yield from mo.hold(5)
    # 4. let go of the lid and rise straight up, slowly at first
    mo.begin(StepKind.RELEASE, twister)
    yield from mo.grip(twister, OPEN, 20)
    p, R = world.site_pose(twister)
    mo.begin(StepKind.RISE, twister)
    yield from mo.to_pose(twister, p + (0, 0, 0.02), R, 15)
    yield from mo.to_pose(twister, p + (0, 0, 0.10), R, 20)
    yield from mo.hold(10)


def _rot_z(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
