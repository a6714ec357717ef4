"""The experts' steps: what each robot does, step by step, in the order each task's expert takes them.

Every expert marks its steps as it takes them (`StepLog`, driven by `policies_free_scripts`): a step is a
`StepKind` done by one robot. `TASK_STEPS` is each task's fixed sequence of steps and who performs each
(the tag role of that robot), so a recorded step sequence is checked against it; `step_sentences` turns
steps into sentences and reads sentences back into steps and tags.
"""

from __future__ import annotations

import dataclasses
from enum import Enum

from .schema import Agent, Tag, Task
from .tagsets import other_agent


class StepKind(str, Enum):
    """The steps the experts take (which robot takes them is the step's `agent`)."""

    REACH = "reach"
    LOWER = "lower"
    GRASP = "grasp"
    LIFT = "lift"
    HOLD = "hold"
    WAIT_BELOW = "wait below"
    CARRY = "carry"
    TAKE = "take"
    HAND_OVER = "hand over"
    BRING = "bring"
    RETURN = "return"
    APPROACH_SIDE = "approach side"
    GRASP_SIDE = "grasp side"
    TWIST = "twist"
    RELEASE = "release"
    RISE = "rise"
    PUT_DOWN = "put down"
    POUR = "pour"
    UPRIGHT = "upright"
    WITHDRAW = "withdraw"


class Role(str, Enum):
    """Who performs a step, named by the task's tags; the Twist holder is the robot that is not `agent`."""

    AGENT = Tag.AGENT.value
    GIVER = Tag.AGENT1.value
    RECEIVER = Tag.AGENT2.value
    HOLDER = "holder"


@dataclasses.dataclass(frozen=True)
class Step:
    """One step of an episode: `agent` (an `Agent` value) does `kind`."""

    kind: StepKind
    agent: str


def _by(role: Role, *kinds: StepKind) -> tuple[tuple[StepKind, Role], ...]:
    """Steps `kinds`, in order, all taken by `role`: a run of `TASK_STEPS` by one robot."""
    return tuple((kind, role) for kind in kinds)


K, R = StepKind, Role
TASK_STEPS: dict[Task, tuple[tuple[StepKind, Role], ...]] = {
    Task.PICK: _by(R.AGENT, K.REACH, K.LOWER, K.GRASP, K.LIFT, K.HOLD),
    Task.EXCHANGE: (
        *_by(R.RECEIVER, K.WAIT_BELOW),
        *_by(R.GIVER, K.REACH, K.LOWER, K.GRASP, K.LIFT, K.CARRY),
        *_by(R.RECEIVER, K.TAKE),
        *_by(R.GIVER, K.HAND_OVER),
        *_by(R.RECEIVER, K.BRING),
        *_by(R.GIVER, K.RETURN),
    ),
    Task.TWIST: (
        *_by(R.HOLDER, K.APPROACH_SIDE, K.GRASP_SIDE),
        *_by(R.AGENT, K.REACH, K.LOWER, K.GRASP, K.TWIST, K.RELEASE, K.RISE),
    ),
    Task.OPEN: _by(R.AGENT, K.REACH, K.LOWER, K.GRASP, K.LIFT, K.CARRY, K.PUT_DOWN, K.RELEASE, K.RISE),
    Task.POUR: _by(R.AGENT, K.APPROACH_SIDE, K.GRASP_SIDE, K.LIFT, K.CARRY, K.POUR, K.UPRIGHT, K.WITHDRAW),
}
"""Each task's steps in the order its expert takes them, with the role of the robot taking each."""


def task_steps(task: Task | str, main: Agent | str) -> list[Step]:
    """The steps of `task`'s expert when `main` is its agent (the giver of an Exchange, the twister)."""
    main = Agent(main).value
    return [
        Step(kind, main if role in (Role.AGENT, Role.GIVER) else other_agent(main))
        for kind, role in TASK_STEPS[Task(task)]
    ]


class StepLog:
    """Where an expert marks the steps it starts, read by the episode runner at each control step.

    The expert calls `begin` before the first action of a step; the runner calls `stamp(t, state)` once
    it has received action `t` (before applying it), which dates every step begun since the previous
    action to control step `t` and keeps the state the step starts from.

    Attributes:
        marks: (control step, step) of every step begun, in order.
        states: The state each marked step starts from (whatever `stamp`'s `state` returns).
    """

    def __init__(self) -> None:
        self.marks: list[tuple[int, Step]] = []
        self.states: list = []
        self._pending: list[Step] = []

    def begin(self, kind: StepKind, agent: Agent | str) -> None:
        """Marks the start of a step (it begins with the next action the expert yields)."""
        self._pending.append(Step(StepKind(kind), Agent(agent).value))

    def stamp(self, t: int, state) -> None:
        """Dates the steps begun since the last action to control step `t`; `state()` is their start state."""
        if self._pending:
            now = state()
            self.marks += [(t, s) for s in self._pending]
            self.states += [now] * len(self._pending)
            self._pending.clear()
