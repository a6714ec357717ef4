"""Motion primitives shared by the scripted experts (no learning, no torch).

An expert is a generator: it yields one 14-d action (joint-position targets + gripper openings, left arm
first) per 20 Hz control step, and may read the simulator between yields to re-plan on measured poses:
every target is taken from the object's measured pose, never from where it was placed. Segments move in joint
space with a smoothstep over 80% of their steps and hold for the rest.
"""

from __future__ import annotations

from collections.abc import Iterator

import mujoco
import numpy as np

from dataset_builder.language.schema import Agent
from dataset_builder.language.steps import StepKind, StepLog
from dataset_builder.world.ik import ArmIK, grip_rotation

Actions = Iterator[np.ndarray]
OPEN, CLOSED = 1.0, 0.0
OFFSET = {Agent.LEFT: 0, Agent.RIGHT: 7}
DOWN = np.array([0.0, 0.0, -1.0])


class PlanningError(RuntimeError):
    """The expert found no reachable, collision-free motion; the episode is reported as failed."""


def other(side: Agent) -> Agent:
    """The other robot."""
    return Agent.RIGHT if side is Agent.LEFT else Agent.LEFT


def closing_dir(yaw: float) -> np.ndarray:
    """Finger closing direction for a top-down grasp of an object with heading `yaw`.

    Fingers close across the object's local y axis (a mug's handle points along local +x), wrapped to
    within +-90 degrees of world y so the wrist never turns more than a quarter turn.
    """
    a = (yaw + np.pi / 2) % np.pi  # closing along local y = yaw + 90 deg; symmetric under +-180 deg
    if a > np.pi / 2 + 1e-9:
        a -= np.pi
    # a is now in (-pi/2, pi/2] measured from world x; prefer directions near world y (a = +-pi/2)
    return np.array([np.cos(a), np.sin(a), 0.0])


class Motion:
    """Joint-space motion for both arms of a `World`, keeping the current targets.

    Args:
        world: The `World` the arms move in.
        steps: Where the expert's `begin` marks land (the episode runner's log); None: unmarked.
        fault: A `dataset_builder.faults.Fault` the expert makes (None: none). The experts apply the
            geometric ones themselves; the gripper timing ones (`open_at`, `open_until`) act here, on
            every action.
    """

    def __init__(self, world, steps: StepLog | None = None, fault=None):
        self.w = world
        self.steps = steps
        self.fault = fault
        self.ik = {side: ArmIK(world, side) for side in Agent}
        self.q = {side: world.arm_q(side) for side in Agent}
        self.home = {side: self.q[side].copy() for side in Agent}
        self.g = dict.fromkeys(Agent, OPEN)
        self._since: dict[tuple[StepKind, Agent], int] = {}  # actions since each step began (faults only)
        self._open_at: tuple[Agent, StepKind, int] | None = None
        self._open_until: tuple[Agent, StepKind, int] | None = None
        self._opened = False

    def begin(self, kind: StepKind, side: Agent) -> None:
        """Marks that robot `side` starts step `kind` with the next action (`StepLog.begin`)."""
        if self.steps is not None:
            self.steps.begin(kind, side)
        if self.fault is not None:
            self._since[(kind, side)] = 0

    def open_at(self, side: Agent, kind: StepKind, n: int) -> None:
        """Fault: the gripper of `side` opens `n` actions into step `kind` and stays open."""
        self._open_at = (side, kind, n)

    def open_until(self, side: Agent, kind: StepKind, n: int) -> None:
        """Fault: the gripper of `side` stays open until `n` actions into step `kind` (it closes late)."""
        self._open_until = (side, kind, n)

    def action(self) -> np.ndarray:
        """The current 14-d target (with a gripper fault applied)."""
        a = np.empty(14, dtype=np.float32)
        for side, off in OFFSET.items():
            a[off : off + 6] = self.q[side]
            a[off + 6] = self.g[side]
        if self.fault is not None:
            self._apply_gripper_fault(a)
        return a

    def _apply_gripper_fault(self, a: np.ndarray) -> None:
        if self._open_at is not None:
            side, kind, n = self._open_at
            if self._since.get((kind, side), -1) >= n and not self._opened:
                self._opened = True
                self.w.release_particles()  # carried particles fall with the container (no-op otherwise)
            if self._opened:
                a[OFFSET[side] + 6] = OPEN
        if self._open_until is not None:
            side, kind, n = self._open_until
            if self._since.get((kind, side), -1) < n:
                a[OFFSET[side] + 6] = OPEN
        for key in self._since:
            self._since[key] += 1

    def solve(self, side: Agent, pos, R, best: bool = False, ignore=None) -> np.ndarray:
        """IK from the current target of `side`; raises PlanningError when unreachable."""
        ik = self.ik[side]
        r = ik.solve_best(pos, R, self.q[side], ignore=ignore) if best else ik.solve(pos, R, self.q[side])
        if not r.ok:
            raise PlanningError(
                f"{side.value}: no IK solution for {np.round(pos, 3).tolist()} (err {r.pos_err:.3f} m)"
            )
        return r.q

    def move(
        self, goals: dict[Agent, np.ndarray], steps: int, grips: dict[Agent, float] | None = None
    ) -> Actions:
        """Moves the arms in `goals` to their joint targets over `steps` control steps."""
        start = {side: self.q[side].copy() for side in goals}
        n_move = max(1, int(round(0.8 * steps)))
        for t in range(steps):
            s = min(1.0, (t + 1) / n_move)
            s = s * s * (3 - 2 * s)  # smoothstep
            for side, goal in goals.items():
                self.q[side] = start[side] + s * (np.asarray(goal) - start[side])
            if grips:
                self.g.update(grips)
            yield self.action()

    def grip(self, side: Agent, opening: float, steps: int) -> Actions:
        """Sets a gripper's opening and waits `steps` steps for the fingers."""
        self.g[side] = opening
        for _ in range(steps):
            yield self.action()

    def hold(self, steps: int) -> Actions:
        """Keeps every target for `steps` steps."""
        for _ in range(steps):
            yield self.action()

    def to_pose(self, side: Agent, pos, R, steps: int, best: bool = False, ignore=None) -> Actions:
        """Moves one arm's grip site to a Cartesian pose (IK once, then a joint-space segment)."""
        q = self.solve(side, pos, R, best=best, ignore=ignore)
        yield from self.move({side: q}, steps)

    def top_down(self, yaw: float) -> np.ndarray:
        """Grip rotation pointing down, fingers closing across an object of heading `yaw`."""
        return grip_rotation(DOWN, closing_dir(yaw))

    def line(self, side: Agent, pos, R, steps: int) -> Actions:
        """Moves one arm's grip site along a straight line, orientation slerped, over `steps` steps.

        IK at every control step, warm-started from the previous solution, so the tool keeps a controlled
        orientation on the way (a joint-space segment between two upright poses tilts in between, which
        spills what an open container holds). Smoothstep timing over 80% of the steps, like `move`. The
        whole line is planned before the first step, so a PlanningError leaves the arm where it was.
        """
        for q in self.plan_line(side, pos, R, steps):
            self.q[side] = q
            yield self.action()

    def plan_line(self, side: Agent, pos, R, steps: int) -> list[np.ndarray]:
        """The joint targets of `line` (nothing moves); raises PlanningError if a step has no IK solution."""
        ik = self.ik[side]
        q_prev = self.q[side]
        p0, R0 = ik._fk(q_prev)
        p1 = np.asarray(pos, float)
        q0, q1 = _quat(R0), _quat(np.asarray(R, float))
        n_move = max(1, int(round(0.8 * steps)))
        out = []
        for t in range(steps):
            s = min(1.0, (t + 1) / n_move)
            s = s * s * (3 - 2 * s)
            Rs = np.empty(9)
            mujoco.mju_quat2Mat(Rs, _slerp(q0, q1, s))
            r = ik.solve(p0 + s * (p1 - p0), Rs.reshape(3, 3), q_prev)
            if not r.ok:
                raise PlanningError(f"{side.value}: no IK solution on the line to {np.round(p1, 3).tolist()}")
            q_prev = r.q
            out.append(r.q)
        return out


def release_during(mo: Motion, side: Agent, kind: StepKind) -> None:
    """Sets up a CARRY_RELEASE fault of `mo` (if it has one): `side` opens that many actions into `kind`."""
    from dataset_builder.faults import FaultKind

    if mo.fault is not None and mo.fault.kind is FaultKind.CARRY_RELEASE:
        mo.open_at(side, kind, int(round(mo.fault.amount)))


def faulty_grasp(fault, above: np.ndarray, grasp: np.ndarray) -> np.ndarray:
    """Where a faulty top-down descent ends: off the object, or part of the way down."""
    from dataset_builder.faults import FaultKind

    if fault.kind is FaultKind.GRASP_OFFSET:
        return grasp + fault.offset()
    if fault.kind is FaultKind.EARLY_CLOSE:
        return above + fault.amount * (grasp - above)
    return grasp


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(-1))
    return q


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (shortest way)."""
    d = float(q0 @ q1)
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - s) * th) * q0 + np.sin(s * th) * q1) / np.sin(th)
