"""Whether and how an episode failed, read from the simulator: where it went wrong, what became of the object.

While an episode with a fault runs, `Trace` keeps, at every control step, who holds the task's object
(both fingers on it, `World.holds`) and where it is. `read_failure` reads the failure from that trace,
the expert's step marks and the final state, with the same rules for every fault and for the expert's
own mistakes; it never looks at the fault. A failure it cannot name honestly (the arm planned no motion,
the object hangs on a robot, an ambiguous amount poured) gives None: such a try is retried, not
recorded.

    never lifted (held LIFT_MIN above its rest)  -> grasp: in place / pushed aside / knocked over
    lifted, held by no one at the end            -> the step it fell in: carry / handover / release / pour
                                                    (Exchange: loose in the receiver's open hand)
    Pour, held to the end                        -> pour: spilled (beside the bowl) / not poured
    Twist, lid turned too little                 -> twist (the lid was held) or grasp (it never was)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dataset_builder.language.schema import FAILURE_MODES, Agent, FailurePhase, Result, Task
from dataset_builder.language.steps import Step, StepKind

LIFT_MIN = 0.03  # m: held this far above where it rested, the object was lifted
PUSH_MIN = 0.04  # m: moved this far in the plane without being lifted, it was pushed aside
TIP_MIN = np.deg2rad(45.0)  # tilted this far from upright, it was knocked over
P, X, K = FailurePhase, Result, StepKind
# The step an object falls in -> the phase (per task; the step active when no robot held it any more).
FALL_PHASE: dict[Task, dict[StepKind, FailurePhase]] = {
    Task.PICK: {K.LIFT: P.CARRY, K.HOLD: P.CARRY},
    Task.EXCHANGE: {K.LIFT: P.CARRY, K.CARRY: P.CARRY, K.TAKE: P.HANDOVER, K.HAND_OVER: P.HANDOVER},
    Task.OPEN: {K.LIFT: P.CARRY, K.CARRY: P.CARRY, K.PUT_DOWN: P.RELEASE, K.RELEASE: P.RELEASE},
    Task.POUR: {K.LIFT: P.CARRY, K.CARRY: P.CARRY, K.POUR: P.POUR, K.UPRIGHT: P.POUR, K.WITHDRAW: P.POUR},
}


def watched_body(task: Task, spec) -> str:
    """The model name of the object a task's failure is about (Open: the lid; Twist: the jar and lid)."""
    from dataset_builder.tasks.open import LID

    return LID if task is Task.OPEN else spec.body


@dataclass
class Trace:
    """Per control step: which robots hold the object, its position and its tilt from upright."""

    body: str
    t: list[int] = field(default_factory=list)
    holders: list[frozenset[Agent]] = field(default_factory=list)
    pos: list[np.ndarray] = field(default_factory=list)
    tilt: list[float] = field(default_factory=list)

    def record(self, t: int, world) -> None:
        """Appends the state after control step `t` (only reads the simulator)."""
        pos, R = world.pose(self.body)
        self.t.append(t)
        self.holders.append(frozenset(a for a in Agent if world.holds(a, self.body)))
        self.pos.append(pos)
        self.tilt.append(float(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))


def step_at(marks: list[tuple[int, Step]], t: int) -> Step | None:
    """The step begun last at or before control step `t` (None before the first)."""
    out = None
    for start, step in marks:
        if start > t:
            break
        out = step
    return out


def _rest_result(trace: Trace) -> Result:
    """What became of an object that was never lifted: knocked over, pushed aside or in place."""
    if trace.tilt[-1] > TIP_MIN:
        return X.KNOCKED_OVER
    if np.linalg.norm(trace.pos[-1][:2] - trace.pos[0][:2]) > PUSH_MIN:
        return X.PUSHED
    return X.IN_PLACE


def read_failure(task: Task, impl, world, spec, trace: Trace, marks) -> tuple[FailurePhase, Result] | None:
    """The (phase, result) of a failed episode, or None where the simulator shows no nameable failure.

    Args:
        task: The task.
        impl: Its `TaskBase` (after the episode: Twist's start heading, Pick's rest height).
        world: The world at the end of the episode.
        spec: The episode's spec.
        trace: The episode's `Trace`.
        marks: The expert's step marks (`StepLog.marks`).
    """
    if not trace.t:
        return None
    mode = (
        _twist(impl, world, spec, trace) if task is Task.TWIST else _lifted(task, world, spec, trace, marks)
    )
    return mode if mode in FAILURE_MODES[task] else None


def _twist(impl, world, spec, trace: Trace) -> tuple[FailurePhase, Result] | None:
    from dataset_builder.tasks.twist import JAR, MIN_TURN

    if abs(impl.lid_angle(world)) >= MIN_TURN or not world.holds(spec.holder, JAR):
        return None  # turned enough (the jar spun or tilted), or the jar itself fell: not named here
    held = any(spec.agent in h for h in trace.holders)
    return (P.TWIST if held else P.GRASP), X.IN_PLACE


def _lifted(task: Task, world, spec, trace: Trace, marks) -> tuple[FailurePhase, Result] | None:
    z0 = trace.pos[0][2]
    lifted = [
        i for i, (h, p) in enumerate(zip(trace.holders, trace.pos, strict=True)) if h and p[2] - z0 > LIFT_MIN
    ]
    body = world.body(trace.body)
    if not lifted:
        if task is Task.OPEN:  # the lid is still on the pan, or was knocked off it: only the first is named
            from dataset_builder.tasks.open import PAN

            return (P.GRASP, X.IN_PLACE) if world.contacts(body.geoms, world.body(PAN).geoms) else None
        return P.GRASP, _rest_result(trace)
    if trace.holders[-1]:
        if task is not Task.POUR:
            return None  # held to the end, and yet a failure (held too low, by the wrong robot)
        return _pour_amount(world, spec)
    last = max(i for i, h in enumerate(trace.holders) if h)
    step = step_at(marks, trace.t[min(last + 1, len(trace.t) - 1)])
    phase = FALL_PHASE[task].get(step.kind) if step is not None else None
    if task is Task.EXCHANGE and phase is P.CARRY and any(spec.receiver in h for h in trace.holders):
        return None  # the receiver had it and lost it: no one's carry
    on_table = world.contacts(body.geoms, np.array([world.table_geom])) > 0
    if task is Task.OPEN:
        from dataset_builder.tasks.open import PAN

        on_pan = world.contacts(body.geoms, world.body(PAN).geoms) > 0
        result = X.ON_PAN if on_pan else X.DROPPED if on_table else None
    elif task is Task.POUR:
        result = X.DROPPED
    elif task is Task.EXCHANGE and not on_table:  # resting in the receiver's hand, in no grasp
        loose = world.contacts(world.arms[spec.receiver].gripper_geoms, body.geoms) > 0
        result = X.LOOSE if loose else None
    else:
        result = X.DROPPED if on_table else None
    return None if phase is None or result is None else (phase, result)


def _pour_amount(world, spec) -> tuple[FailurePhase, Result] | None:
    from dataset_builder.tasks.pour import MAX_SPILL, N_PARTICLES, PARTIAL_MIN, particle_counts

    n = particle_counts(world, spec)
    if n["spilled"] > MAX_SPILL * N_PARTICLES:
        return P.POUR, X.SPILLED
    if n["bowl"] < PARTIAL_MIN * N_PARTICLES:
        return P.POUR, X.NOT_POURED
    return None
