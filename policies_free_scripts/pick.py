"""Pick: the named robot grasps the named object top-down from its table location and lifts it."""

from __future__ import annotations

import numpy as np

from dataset_builder.language.steps import StepKind
from dataset_builder.world.objects import STANDARD_SHAPES, SceneShapes
from policies_free_scripts.common import CLOSED, Actions, Motion, faulty_grasp, release_during

# How far below an object's top the grip site goes (bottle: below the neck, on the body).
GRASP_DEPTH: dict[str, float] = {}  # the bottle is held by its neck like the rest: by the top 3 cm
DEFAULT_DEPTH = 0.025
LIFT = 0.20


def grasp_height(kind: str, shapes: SceneShapes = STANDARD_SHAPES) -> tuple[float, float]:
    """(object height, grip-site depth below its top) for a graspable kind (e.g. "soda can").

    `shapes` are the world's object dimensions (`World.shapes`; object variation changes them).
    """
    from dataset_builder.language.schema import GraspObject

    return shapes.grasp[GraspObject(kind)].height, GRASP_DEPTH.get(kind, DEFAULT_DEPTH)


def grasp_and_lift(
    mo: Motion, side, name: str, kind: str, lift: float = LIFT, depth: float | None = None
) -> Actions:
    """Top-down grasp of object `name` (kind `kind`) by arm `side`, then a straight lift of `lift` m.

    `depth` (how far below the top the grip site goes) defaults to the kind's pick depth. The move above
    the object is the caller's reach step (marked by the caller); the descent, grasp and lift are marked
    here. A fault of `mo` (`dataset_builder.faults`) may put the descent off the object (GRASP_OFFSET)
    or stop it part of the way down (EARLY_CLOSE).
    """
    pos, R_obj = mo.w.pose(name)
    yaw = float(np.arctan2(R_obj[1, 0], R_obj[0, 0]))
    height, default_depth = grasp_height(kind, mo.w.shapes)
    depth = default_depth if depth is None else depth
    top = pos[2] + height / 2
    R = mo.top_down(yaw)
    above = np.array([pos[0], pos[1], top + 0.10])
    yield from mo.to_pose(side, above, R, 40)
    grasp = np.array([pos[0], pos[1], top - depth])
    lowered = grasp if mo.fault is None else faulty_grasp(mo.fault, above, grasp)
    mo.begin(StepKind.LOWER, side)
    yield from mo.to_pose(side, lowered, R, 25)
    mo.begin(StepKind.GRASP, side)
    yield from mo.grip(side, CLOSED, 15)
    mo.begin(StepKind.LIFT, side)
    # straight up from where the fingers closed, to the planned height (an early close lifts no higher)
    yield from mo.to_pose(side, [lowered[0], lowered[1], grasp[2] + lift], R, 30)


def expert(world, spec, steps=None, fault=None) -> Actions:
    """Scripted Pick for a `dataset_builder.tasks.pick.PickSpec`, marking its steps in `steps`.

    `fault`: a `dataset_builder.faults.Fault` to make (None: none).
    """
    mo = Motion(world, steps, fault)
    release_during(mo, spec.agent, StepKind.LIFT)
    mo.begin(StepKind.REACH, spec.agent)
    yield from mo.hold(3)
    yield from grasp_and_lift(mo, spec.agent, spec.body, spec.object)
    mo.begin(StepKind.HOLD, spec.agent)
    yield from mo.hold(10)
