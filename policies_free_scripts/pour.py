"""Pour: one robot picks a container of particles with a side grasp and pours it into a bowl.

1. Side grasp of the container's solid lower body on the table: horizontal approach radially away from
   the robot's base, fingers closing horizontally, on the collision-free "wrist up" IK branch
   (multi-seed IK), as the Twist holder does.
2. A straight lift, then a straight carry (IK at every step, the container kept exactly upright: a
   joint-space segment tilts it on the way and spills) to the pour pose, where the approach again points
   radially away from the base (the heading that reaches all nine table locations for both robots,
   tilted or not).
3. The tilt turns wrist_3 only: at a horizontal approach the tool axis is the approach, so the container
   rolls about it and its opening swings sideways over the bowl. Fast to 60 deg, then slowly on, so the
   particles trickle over the lip rather than shoot off it. A partial pour stops just past horizontal
   and comes straight back; a full pour goes on far past it and holds.
4. Back upright, a short rise, hold. How much landed in the bowl is measured by the task, not assumed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset_builder.language.schema import Agent
from dataset_builder.world.ik import grip_rotation
from policies_free_scripts.common import CLOSED, Actions, Motion, PlanningError

UP = np.array([0.0, 0.0, 1.0])
GRASP_HEIGHT = 0.06  # grip site above the container's bottom (on the solid lower body)
LIP_CLEARANCE = 0.02  # the opening's lowest point stays this far above the bowl's rim
# The particles start to leave at ~90-95 deg and fly on ~2 cm: the pour pose puts the lip, at the tilt
# where the flow starts (`AIM_TILT`), this far short of the bowl's centre.
AIM_TILT = np.deg2rad(95.0)
AIM_SHORT = 0.015


@dataclass(frozen=True)
class PourPlan:
    """A commanded pour: tilt phases (angle in rad, steps), a hold at the last one, the way back."""

    phases: tuple[tuple[float, int], ...]
    hold: int
    back: int

    @property
    def max_tilt(self) -> float:
        """The largest commanded tilt (rad)."""
        return max(a for a, _ in self.phases)


# Fast to 60 deg (nothing moves yet), then slowly through the range where the particles start to slide, so
# that they trickle over the lip instead of shooting off it.
POUR_PLAN = {
    "partial": PourPlan(phases=((np.deg2rad(60.0), 15), (np.deg2rad(95.0), 35)), hold=0, back=25),
    "full": PourPlan(
        phases=((np.deg2rad(60.0), 15), (np.deg2rad(100.0), 30), (np.deg2rad(140.0), 20)), hold=25, back=30
    ),
}
BOTTOM_CLEARANCE = 0.012  # the upright container's bottom stays this far above the bowl's rim


def lip_offset(top: float, r_open: float, tilt: float) -> tuple[float, float]:
    """(sideways, vertical) offset of the opening's lowest point from the grip site at a tilt (rad).

    `top` is the container's top above the grip site, `r_open` the opening's radius.
    """
    return top * np.sin(tilt) + r_open * np.cos(tilt), top * np.cos(tilt) - r_open * np.sin(tilt)


def base_xy(world, side: Agent) -> np.ndarray:
    """The robot's base position on the floor plan."""
    robot = world.env.robots[0 if side is Agent.RIGHT else 1]  # robot0 is the right robot (scene.py)
    return world.d.xpos[world.m.body(robot.robot_model.root_body).id][:2].copy()


def pour_frame(world, side: Agent, bowl_xy) -> tuple[np.ndarray, np.ndarray]:
    """(approach, tilt direction) at the pour: radial from the base, tilting towards +y (right robot)/-y."""
    a = np.array([*(np.asarray(bowl_xy) - base_xy(world, side)), 0.0])
    a /= np.linalg.norm(a)
    c = np.cross(UP, a)
    if (c[1] > 0) != (side is Agent.RIGHT):
        c = -c
    return a, c


def expert(world, spec) -> Actions:
    """Scripted Pour for a `dataset_builder.tasks.pour.PourSpec`."""
    mo = Motion(world)
    side = spec.agent
    pos, _ = world.pose(spec.body)
    bottom = pos[2] - world.body(spec.body).half_height
    # Radial approach from the base. Fingers close horizontally with site y pointing down: wrist_3 then
    # starts near -pi/2, and the tilts of both robots (-140 deg for the right one, +140 for the left)
    # stay inside its +-2 pi range (site y up starts it at -3 pi/2: the right robot's full pour ran into
    # the joint limit at 90 deg).
    a0 = np.array([*(pos[:2] - base_xy(world, side)), 0.0])
    a0 /= np.linalg.norm(a0)
    R_side = grip_rotation(a0, -np.cross(UP, a0))
    grasp = np.array([pos[0], pos[1], bottom + GRASP_HEIGHT])
    # 1. side grasp of the solid lower body: pre-grasp 13 cm back and 5 cm up, 7 cm back, grasp
    yield from mo.hold(6)  # the particles settle in the cavity
    yield from mo.to_pose(side, grasp - 0.13 * a0 + (0, 0, 0.05), R_side, 40, best=True)
    yield from mo.to_pose(side, grasp - 0.07 * a0, R_side, 20)
    yield from mo.to_pose(side, grasp, R_side, 20)
    yield from mo.grip(side, CLOSED, 15)
    # 2. straight up, then a straight upright carry to the pour pose beside the bowl
    plan = POUR_PLAN[spec.plan]
    bowl, _ = world.pose(spec.bowl_body)
    rim = bowl[2] + world.body(spec.bowl_body).half_height
    a, c = pour_frame(world, side, bowl[:2])
    R_pour = grip_rotation(a, -np.cross(UP, a))  # fingers horizontal, site y down (like R_side)
    site, _ = world.site_pose(side)
    top = pos[2] + spec.height / 2 - site[2]  # measured: the container may sit a little off in the grasp
    dc, _ = lip_offset(top, spec.r_open, min(AIM_TILT, plan.max_tilt))
    dz = min(lip_offset(top, spec.r_open, a_)[1] for a_, _ in plan.phases)  # the lip's lowest point
    below = site[2] - (pos[2] - world.body(spec.body).half_height)  # grip site above the container's bottom
    z = max(rim + LIP_CLEARANCE - min(dz, 0.0), rim + BOTTOM_CLEARANCE + below)
    pour = np.array([bowl[0], bowl[1], z]) - (dc - AIM_SHORT) * c
    yield from mo.line(side, site + (0, 0, 0.12), R_side, 30)
    yield from mo.line(side, pour, R_pour, 50)
    yield from mo.hold(5)
    # 3. roll about the approach axis (wrist_3 only), in the direction that swings the opening to c
    q_up = mo.q[side].copy()
    sign = _tilt_sign(mo, side, q_up, c)
    lo, hi = world.arms[side].lo[5], world.arms[side].hi[5]
    if not lo + 0.05 < q_up[5] + sign * plan.max_tilt < hi - 0.05:
        raise PlanningError(f"{side.value}: the tilt needs wrist_3 beyond its range")
    for angle, steps in plan.phases:
        q_tilt = q_up.copy()
        q_tilt[5] += sign * angle
        yield from mo.move({side: q_tilt}, steps)
    yield from mo.hold(plan.hold)
    yield from mo.move({side: q_up}, plan.back)
    # 4. a short rise away from the bowl, hold
    yield from mo.line(side, pour + (0, 0, 0.05) - 0.04 * c, R_pour, 20)
    yield from mo.hold(10)


def _tilt_sign(mo: Motion, side: Agent, q: np.ndarray, c: np.ndarray) -> float:
    """+1 or -1: the wrist_3 direction that tips the (upright) container's top towards `c`."""
    ik = mo.ik[side]
    _, R = ik._fk(q)
    up_in_site = R.T @ UP
    q_probe = q.copy()
    q_probe[5] += 0.1
    _, R = ik._fk(q_probe)
    s = float(np.sign((R @ up_in_site) @ c))
    if s == 0.0:
        raise PlanningError("degenerate tilt direction")
    return s
