"""Open: one robot lifts the saucepan lid by its knob and puts it down beside the saucepan.

Top-down grasp of the knob (pads on the knob, fingertips clear of the lid's disk), a straight lift that
takes the disk well above the pan's rim, a carry at that height to above the target, a descent that
stops with the disk just above the table, release, and a straight retreat up. Everything is planned on
measured poses: the knob where it is after settling, the lid's offset in the fingers after the lift.
"""

from __future__ import annotations

import numpy as np

from dataset_builder.faults import FaultKind
from dataset_builder.language.steps import StepKind
from dataset_builder.world.scene import TABLE_TOP_Z
from policies_free_scripts.common import CLOSED, OPEN, Actions, Motion, faulty_grasp, release_during

KNOB_GRIP = 0.025  # grip site below the knob's top: pads on the knob's upper 3.2 cm, tips 8 mm above the disk
LIFT = 0.12  # straight lift of the lid before the carry
MISSED = 0.08  # m: a lid this far from where the expert expects it is not in its hand (faults only)
RELEASE_GAP = 0.006  # the disk's bottom stops this far above the table when the fingers open


def expert(world, spec, steps=None, fault=None) -> Actions:
    """Scripted Open for a `dataset_builder.tasks.open.OpenSpec`, marking its steps in `steps`.

    `fault`: a `dataset_builder.faults.Fault` to make (None: none): the knob grasp off the knob, a
    descent stopped part of the way down, the gripper opening during the carry, or the lid put down
    short of its place (PLACE_SHORT); with one, a lid that is not in the hand leaves the carry on its
    planned path.
    """
    mo = Motion(world, steps, fault)
    side = spec.agent
    release_during(mo, side, StepKind.CARRY)
    lid, _ = world.pose(spec.lid)
    half = world.body(spec.lid).half_height  # the knob's top is the lid's top
    knob_top = lid[2] + half
    R = mo.top_down(spec.grip_yaw)
    grasp = np.array([lid[0], lid[1], knob_top - KNOB_GRIP])
    mo.begin(StepKind.REACH, side)
    yield from mo.to_pose(side, grasp + (0, 0, 0.10), R, 40, best=True)
    if fault is not None:
        grasp = faulty_grasp(fault, grasp + (0, 0, 0.10), grasp)
    mo.begin(StepKind.LOWER, side)
    yield from mo.to_pose(side, grasp, R, 25)
    yield from mo.hold(8)  # the servos settle onto the knob before the fingers close
    mo.begin(StepKind.GRASP, side)
    yield from mo.grip(side, CLOSED, 15)
    mo.begin(StepKind.LIFT, side)
    yield from mo.to_pose(side, grasp + (0, 0, LIFT), R, 30)
    # the lid may have settled in the fingers: plan the carry on where it hangs now
    site, _ = world.site_pose(side)
    offset = site - world.pose(spec.lid)[0]
    if fault is not None and np.linalg.norm(offset) > MISSED:  # not in the hand: as if it were
        offset = np.array([0.0, 0.0, half - KNOB_GRIP])
    target = np.array([*spec.target_xy, 0.0])
    if fault is not None and fault.kind is FaultKind.PLACE_SHORT:  # put down nearer the pan, on its rim
        away = target[:2] - np.asarray(spec.pan_xy)
        target[:2] -= fault.amount * away / np.linalg.norm(away)
    target[2] = TABLE_TOP_Z + half + RELEASE_GAP
    carry_z = site[2]
    mo.begin(StepKind.CARRY, side)
    yield from mo.to_pose(side, [target[0] + offset[0], target[1] + offset[1], carry_z], R, 45, best=True)
    mo.begin(StepKind.PUT_DOWN, side)
    yield from mo.to_pose(side, target + offset, R, 30)
    mo.begin(StepKind.RELEASE, side)
    yield from mo.grip(side, OPEN, 15)
    p, _ = world.site_pose(side)
    mo.begin(StepKind.RISE, side)
    yield from mo.to_pose(side, p + (0, 0, 0.10), R, 25)
    yield from mo.hold(10)
