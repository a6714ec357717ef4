"""Pour: one robot picks a container of particles with a side grasp and pours it into a bowl.

1. Side grasp of the container's solid lower body on the table: horizontal approach radially away from
   the robot's base, fingers closing horizontally, on the collision-free "wrist up" IK branch
   (multi-seed IK), as the Twist holder does. The hand goes `GRASP_DEPTH` past the container's axis, so
   the axis sits mid-pad: at the pads' front edge the container creeps out of the fingertips.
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

from dataclasses import dataclass, replace

import numpy as np

from dataset_builder.faults import FaultKind
from dataset_builder.language.schema import Agent
from dataset_builder.language.steps import StepKind
from dataset_builder.world.ik import grip_rotation
from dataset_builder.world.pour_objects import pour_cavity
from policies_free_scripts.common import CLOSED, Actions, Motion, PlanningError, release_during

UP = np.array([0.0, 0.0, 1.0])
MISSED = 0.08  # m: a container this far from the grip site is not in the hand (faults only)
GRASP_HEIGHT = 0.06  # grip site above the container's bottom (on the solid lower body)
# The grip site goes this far past the container's axis, along the approach: the axis then sits mid-pad
# (the pads span ~27 mm behind the site to ~7 mm ahead of it; the palm face is 55 mm behind it). Grasped
# with the site on the axis, the container sat at the pads' front edge (the arm stops ~5 mm short) and crept
# out along the approach through carry, tilt and rise (+5..25 mm more by the end); the tall bottle, whose
# tilt torque is the largest, slipped out of the fingertips (3 of 39 bottles dropped, seeds 1000-1199).
GRASP_DEPTH = 0.015
LIP_CLEARANCE = 0.02  # the opening's lowest point stays this far above the bowl's rim
# The particles start to leave at ~90-95 deg (the bottle: ~125 deg, through its neck): the
# pour pose puts the lip, at that tilt, `AIM_SHORT` short of the bowl's centre (they fly on a little).
AIM_TILT = np.deg2rad(95.0)
AIM_TILT_NECK = np.deg2rad(125.0)
AIM_SHORT = 0.015
AIM_SHORT_NECK = 0.06  # out of the bottle's neck they come faster, after sliding ~10 cm


@dataclass(frozen=True)
class PourPlan:
    """A pour watched as a person watches one.

    Tilt fast to `start` (nothing slides yet), then on by `rate` per step up to `max_tilt`, but hold
    the tilt while particles are flowing (until none has left for `flow_wait` steps), until
    `stop_fraction` of them have left the container (or `hold` steps at `max_tilt` have passed); then
    back upright: `snap` first (an angle in a few steps), the rest in `back` steps. The expert reads how
    many particles are out of the container's outline (simulator state) between steps; the task still
    measures where they landed.
    """

    start: float
    start_steps: int
    rate: float
    max_tilt: float
    stop_fraction: float
    hold: int
    back: int
    snap: tuple[float, int] = (0.0, 0)  # first (angle, steps) of the way back: out of the flow range fast
    flow_wait: int = 0  # once particles flow, hold the tilt until none has left for this many steps


_PARTIAL = PourPlan(np.deg2rad(60.0), 15, np.deg2rad(1.0), np.deg2rad(160.0), 0.12, 20, 12)
_FULL = PourPlan(np.deg2rad(60.0), 15, np.deg2rad(2.0), np.deg2rad(160.0), 1.0, 40, 30)
POUR_PLAN = {  # (plan, necked) -> PourPlan
    ("partial", False): replace(_PARTIAL, stop_fraction=0.3, flow_wait=6, snap=(np.deg2rad(40.0), 4)),
    ("full", False): _FULL,
    # Through the neck the particles come in bursts after sliding ~10 cm: tilt slowly, keep the tilt at
    # which they start to flow, and snap back out of the flow range.
    ("partial", True): replace(
        _PARTIAL, rate=np.deg2rad(0.6), stop_fraction=0.3, hold=40, flow_wait=6, snap=(np.deg2rad(40.0), 4)
    ),
    ("full", True): replace(_FULL, rate=np.deg2rad(1.0), hold=60, flow_wait=6),
}
BOTTOM_CLEARANCE = 0.012  # the upright container's bottom stays this far above the bowl's rim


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


def _pour_pose(world, spec, side: Agent, plan: PourPlan, beside: float = 0.0):
    """Where the grip site goes to pour, planned on the container as it sits in the hand.

    `beside` (a POUR_BESIDE fault) moves the aim that much further short of the bowl.

    Returns:
        (site position, site rotation, the roll's sign that tips the top towards the bowl, the direction
        c the opening swings to).
    """
    site, R_site = world.site_pose(side)
    c_pos, c_R = world.pose(spec.body)
    p_rel, R_rel = R_site.T @ (c_pos - site), R_site.T @ c_R  # container in the site frame
    bowl, _ = world.pose(spec.bowl_body)
    rim = bowl[2] + world.body(spec.bowl_body).half_height
    a, c = pour_frame(world, side, bowl[:2])
    R_pour = grip_rotation(a, -np.cross(UP, a))  # fingers horizontal, site y down (like R_side)
    up = R_pour @ R_rel @ UP
    s = 1.0 if (R_pour @ _rot_z(0.1) @ R_rel @ UP - up) @ c > 0 else -1.0  # roll that tips the top to c
    shape = spec.cup(world)
    ring = _rim(p_rel, R_rel, shape.height, pour_cavity(shape)[0])

    def lip(tilt: float) -> np.ndarray:  # the rim's lowest point at a tilt, from the grip site (world)
        pts = ring @ (R_pour @ _rot_z(s * tilt)).T
        return pts[int(np.argmin(pts[:, 2]))]

    aim = lip(min(AIM_TILT_NECK if spec.necked else AIM_TILT, plan.max_tilt))
    low = min(lip(t)[2] for t in np.linspace(0.0, plan.max_tilt, 12))
    below = site[2] - (c_pos[2] - world.body(spec.body).half_height)  # grip site above the bottom
    z = max(rim + LIP_CLEARANCE - low, rim + BOTTOM_CLEARANCE + below)
    short = AIM_SHORT_NECK if spec.necked else AIM_SHORT
    short = short + beside if beside else short
    target = bowl[:2] - short * c[:2]  # where the lip should be when the particles start to flow
    return np.array([target[0] - aim[0], target[1] - aim[1], z]), R_pour, s, c


def expert(world, spec, steps=None, fault=None) -> Actions:
    """Scripted Pour for a `dataset_builder.tasks.pour.PourSpec`, marking its steps in `steps`.

    `fault`: a `dataset_builder.faults.Fault` to make (None: none): the side grasp off the container,
    the gripper opening during the carry, a tilt that stops short (POUR_SHALLOW) or an aim beside the
    bowl (POUR_BESIDE); with one, a container that is not in the hand after the lift ends the episode.
    """
    mo = Motion(world, steps, fault)
    side = spec.agent
    release_during(mo, side, StepKind.CARRY)
    pos, _ = world.pose(spec.body)
    bottom = pos[2] - world.body(spec.body).half_height
    # Radial approach from the base. Fingers close horizontally with site y pointing down: wrist_3 then
    # starts near -pi/2, and the tilts of both robots (-140 deg for the right one, +140 for the left)
    # stay inside its +-2 pi range (site y up starts it at -3 pi/2: the right robot's full pour ran into
    # the joint limit at 90 deg).
    a0 = np.array([*(pos[:2] - base_xy(world, side)), 0.0])
    a0 /= np.linalg.norm(a0)
    if spec.approach_yaw:  # motion variation: the approach turned about z (the task kept its corridor clear)
        a0 = _rot_z(spec.approach_yaw) @ a0
    R_side = grip_rotation(a0, -np.cross(UP, a0))
    grasp = np.array([pos[0], pos[1], bottom + GRASP_HEIGHT]) + GRASP_DEPTH * a0
    if fault is not None:
        grasp = grasp + fault.offset()
    # 1. side grasp of the solid lower body: pre-grasp 13 cm back and 5 cm up, 7 cm back, grasp
    mo.begin(StepKind.APPROACH_SIDE, side)
    yield from mo.hold(6)  # the particles settle in the cavity
    # the particles ride with the container until the tilt: at rest, their contacts were most of a pour's
    # physics (`World.carry_particles`; a world made with carry_particles=False simulates them throughout)
    world.carry_particles(spec.body, spec.n_particles)
    yield from mo.to_pose(side, grasp - 0.13 * a0 + (0, 0, 0.05), R_side, 40, best=True)
    yield from mo.to_pose(side, grasp - 0.07 * a0, R_side, 20)
    yield from mo.to_pose(side, grasp, R_side, 20)
    mo.begin(StepKind.GRASP_SIDE, side)
    yield from mo.grip(side, CLOSED, 15)
    # 2. straight up; then plan on the container as it sits in the hand (the fingers may have pushed it
    #    off-centre along the closing direction, which is the tilt plane at the pour)
    site, _ = world.site_pose(side)
    mo.begin(StepKind.LIFT, side)
    yield from mo.line(side, site + (0, 0, 0.12), R_side, 30)
    plan = POUR_PLAN[spec.plan, spec.necked]
    beside = 0.0
    if fault is not None:
        if np.linalg.norm(world.site_pose(side)[0] - world.pose(spec.body)[0]) > MISSED:
            world.release_particles()
            yield from mo.hold(20)  # nothing in the hand: nothing to pour
            return
        if fault.kind is FaultKind.POUR_SHALLOW:
            plan = replace(plan, start=min(plan.start, fault.amount), max_tilt=fault.amount)
        beside = fault.amount if fault.kind is FaultKind.POUR_BESIDE else 0.0
    pour, R_pour, s, c = _pour_pose(world, spec, side, plan, beside)
    mo.begin(StepKind.CARRY, side)
    yield from mo.line(side, pour, R_pour, 50)
    world.release_particles()  # the contact physics again, to settle for the hold and flow at the tilt
    yield from mo.hold(5)
    yield from _tilt_and_back(world, spec, mo, plan, s)
    # 4. a short rise away from the bowl, hold
    mo.begin(StepKind.WITHDRAW, side)
    yield from mo.line(side, pour + (0, 0, 0.05) - 0.04 * c, R_pour, 20)
    yield from mo.hold(10)


def _tilt_and_back(world, spec, mo: Motion, plan: PourPlan, s: float) -> Actions:
    """3. The pour: tilt until the plan's share of the particles has left the container, then upright.

    The roll is about the approach axis (wrist_3 only), in the direction (`s`, from `_pour_pose`) that
    swings the opening to the bowl.
    """
    side = spec.agent
    q_up = mo.q[side].copy()
    sign = s * _joint_sign(mo, side, q_up)
    lo, hi = world.arms[side].lo[5], world.arms[side].hi[5]
    if not lo + 0.05 < q_up[5] + sign * plan.max_tilt < hi - 0.05:
        raise PlanningError(f"{side.value}: the tilt needs wrist_3 beyond its range")
    q_tilt = q_up.copy()
    q_tilt[5] += sign * plan.start
    mo.begin(StepKind.POUR, side)
    yield from mo.move({side: q_tilt}, plan.start_steps)
    tilt, waited, last, quiet = plan.start, 0, 0.0, 0
    while (out := _out_fraction(world, spec)) < plan.stop_fraction - 1e-9 and waited < plan.hold:
        quiet = 0 if out > last else quiet + 1
        last = out
        if out == 0.0 or quiet >= plan.flow_wait:  # keep the tilt while it flows, tip further when it stops
            tilt = min(plan.max_tilt, tilt + plan.rate)
        waited += tilt >= plan.max_tilt
        mo.q[side] = q_up.copy()
        mo.q[side][5] += sign * tilt
        yield mo.action()
    mo.begin(StepKind.UPRIGHT, side)
    if plan.snap[1]:
        q_snap = q_up.copy()
        q_snap[5] += sign * max(0.0, tilt - plan.snap[0])
        yield from mo.move({side: q_snap}, plan.snap[1])
    yield from mo.move({side: q_up}, plan.back)


def _out_fraction(world, spec) -> float:
    """Share of the episode's particles outside the container's outline (in its own frame)."""
    pos, R = world.pose(spec.body)
    shape = spec.cup(world)
    out = 0
    for p in world.particles[: spec.n_particles]:
        local = R.T @ (world.d.xpos[p.body] - pos)
        out += bool(np.hypot(local[0], local[1]) > shape.radius or abs(local[2]) > shape.height / 2 + 0.003)
    return out / spec.n_particles


def _rot_z(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rim(p_rel: np.ndarray, R_rel: np.ndarray, height: float, r_open: float, n: int = 48) -> np.ndarray:
    """(n, 3) points of the opening's edge in the grip-site frame, from the container's pose in the hand."""
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    local = np.stack([r_open * np.cos(phi), r_open * np.sin(phi), np.full(n, height / 2)], axis=1)
    return p_rel + local @ R_rel.T


def _joint_sign(mo: Motion, side: Agent, q: np.ndarray) -> float:
    """+1 if raising wrist_3 rolls the grip site positively about its own z axis, else -1."""
    ik = mo.ik[side]
    _, R0 = ik._fk(q)
    q_probe = q.copy()
    q_probe[5] += 0.1
    _, R1 = ik._fk(q_probe)
    return 1.0 if (R0.T @ R1)[1, 0] > 0 else -1.0
