"""Exchange: the giver grasps the object top-down, lifts it to a handover point, the receiver grasps it.

The receiver takes the object from *below* (gripper pointing up, fingers on the lower part) while the
giver still holds its upper part, so the two grippers never share a height band whatever the object's
shape; a mug's handle stays between the fingers' sides because both grippers close across it. A side
grasp by the receiver needs an object of about 20 cm to leave room for both grippers; ours are 11-17 cm.
"""

from __future__ import annotations

import numpy as np

from dataset_builder.faults import FaultKind
from dataset_builder.language.schema import Agent
from dataset_builder.language.steps import StepKind
from policies_free_scripts.common import CLOSED, OPEN, Actions, Motion, grip_rotation, release_during
from policies_free_scripts.pick import grasp_and_lift, grasp_height

HANDOVER_BOTTOM = np.array([-0.04, 0.0, 1.17])  # object bottom at the handover (world frame)
# An up-pointing UR5e gripper needs its site above z = 1.1 here, or the upper arm hits its pedestal.
UP = np.array([0.0, 0.0, 1.0])
MISSED = 0.08  # m: an object this far from where the expert expects it is not in its hand (faults only)
RECEIVER_HEIGHT = (
    0.03  # receiver grip site above the bottom: the pads (site-27 mm..site+7 mm) hold the lowest 3 cm
)
GIVER_DEPTH = (
    0.028  # giver grip site below the top: its pads hold the top ~3.5 cm, the rim clear of the links
)


def expert(world, spec, steps=None, fault=None) -> Actions:
    """Scripted Exchange for a `dataset_builder.tasks.exchange.ExchangeSpec`, marking its steps in `steps`.

    `fault`: a `dataset_builder.faults.Fault` to make (None: none); with one, an object that is not in
    the giver's hand leaves the arms on their planned path (the handover point) instead of re-planning
    on where it lies.
    """
    mo = Motion(world, steps, fault)
    giver, receiver = spec.giver, spec.receiver
    release_during(mo, giver, StepKind.CARRY)
    if fault is not None and fault.kind is FaultKind.LATE_CLOSE:
        mo.open_until(receiver, StepKind.HAND_OVER, int(round(fault.amount)))
    height, depth = grasp_height(spec.object.value, world.shapes)
    depth = GIVER_DEPTH
    pos0, R_obj = world.pose(spec.body)
    R_give = mo.top_down(float(np.arctan2(R_obj[1, 0], R_obj[0, 0])))
    # The giver keeps its wrist as it picked (turning a hanging object makes it swing about the pads);
    # the receiver closes along the same horizontal axis, on the object's lower part.
    R_up = grip_rotation(UP, R_give[:, 0])
    handover = HANDOVER_BOTTOM + (0, 0, height / 2)  # object centre at the handover
    below = HANDOVER_BOTTOM + (0, 0, RECEIVER_HEIGHT - 0.10)
    # 1. receiver below the handover point, gripper up, via a high waypoint so that the wrist flip
    #    happens far above anything on the table
    p_home, R_home = world.site_pose(receiver)
    mo.begin(StepKind.WAIT_BELOW, receiver)
    yield from mo.to_pose(receiver, p_home + (0.12, 0.0, 0.25), R_home, 25)
    yield from mo.to_pose(receiver, below, R_up, 40, best=True)
    # 2. giver picks the object and carries it (translation only) to the handover point
    mo.begin(StepKind.REACH, giver)
    yield from grasp_and_lift(mo, giver, spec.body, spec.object.value, lift=0.12, depth=depth)
    site, _ = world.site_pose(giver)
    offset = site - world.pose(spec.body)[0]  # the object may have settled in the fingers
    if fault is not None and np.linalg.norm(offset) > MISSED:  # not in the hand: as if it were
        offset = np.array([0.0, 0.0, height / 2 - depth])
    # arrive from above: the object's path never crosses the receiver's open fingers
    mo.begin(StepKind.CARRY, giver)
    yield from mo.to_pose(giver, handover + offset + (0, 0, 0.06), R_give, 45)
    yield from mo.to_pose(giver, handover + offset, R_give, 15)
    yield from mo.hold(8)
    # 3. receiver re-plans on the measured object pose and rises onto its lower part
    pos, _ = world.pose(spec.body)
    if fault is not None and np.linalg.norm(pos - handover) > MISSED:  # dropped: reach for the point
        pos = handover
    bottom = pos - (0, 0, height / 2)
    mo.begin(StepKind.TAKE, receiver)
    yield from mo.to_pose(receiver, bottom + (0, 0, RECEIVER_HEIGHT - 0.05), R_up, 15)
    yield from mo.to_pose(receiver, bottom + (0, 0, RECEIVER_HEIGHT), R_up, 20)
    yield from mo.grip(receiver, CLOSED, 15)
    # 4. giver lets go while the receiver draws the object 1.5 cm down, out of the giver's finger links
    p, _ = world.site_pose(receiver)
    mo.begin(StepKind.HAND_OVER, giver)
    yield from mo.move({receiver: mo.solve(receiver, p - (0, 0, 0.015), R_up)}, 25, grips={giver: OPEN})
    p, _ = world.site_pose(giver)
    yield from mo.to_pose(giver, p + (0, 0, 0.08), R_give, 15)
    # 5. receiver brings the object towards its own side, then the giver goes home (notes: the giver's
    #    home path otherwise hits the object)
    p, _ = world.site_pose(receiver)
    toward = 0.12 if receiver is Agent.LEFT else -0.12
    mo.begin(StepKind.BRING, receiver)
    yield from mo.to_pose(receiver, p + (0, toward, -0.03), R_up, 30)
    mo.begin(StepKind.RETURN, giver)
    yield from mo.move({giver: mo.home[giver]}, 35)
    yield from mo.hold(10)
