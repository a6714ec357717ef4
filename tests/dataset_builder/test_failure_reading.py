"""`failure_reading.read_failure` on hand-made traces: the phase and result come from the state alone.

A stand-in world answers the few questions the reader asks at the end (contacts with the table, the
pan, the receiver's gripper); the trace says who held the object and where it was at each step.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from dataset_builder.failure_reading import Trace, read_failure
from dataset_builder.language.schema import Agent, FailurePhase, Result, Task
from dataset_builder.language.steps import Step, StepKind

L, R = Agent.LEFT, Agent.RIGHT
OBJ, TABLE, PAN, RECEIVER_GRIPPER = np.array([1]), 9, np.array([5]), np.array([7])


class World:
    """The end state: which geom pairs touch (`touching`: geom ids the object touches)."""

    table_geom = TABLE

    def __init__(self, touching=()):
        self.touching = set(touching)
        self.arms = {
            L: SimpleNamespace(gripper_geoms=RECEIVER_GRIPPER),
            R: SimpleNamespace(gripper_geoms=np.array([8])),
        }

    def body(self, name):
        return SimpleNamespace(geoms=PAN if name == "saucepan" else OBJ)

    def contacts(self, a, b):
        other = set(np.asarray(b).tolist()) | set(np.asarray(a).tolist())
        return int(bool(other & self.touching))


def _trace(rows, body="mug"):
    """rows: (holders, z, xy, tilt) per control step."""
    tr = Trace(body)
    for t, (holders, z, xy, tilt) in enumerate(rows):
        tr.t.append(t)
        tr.holders.append(frozenset(holders))
        tr.pos.append(np.array([*xy, z]))
        tr.tilt.append(tilt)
    return tr


SPEC = SimpleNamespace(giver=R, receiver=L, agent=R, body="mug")
REST = [((), 0.8, (0, 0), 0.0)] * 3


def test_never_lifted_is_a_grasp_failure_and_the_end_pose_says_what_became_of_it():
    marks = [(0, Step(StepKind.REACH, R.value))]
    tipped = _trace(REST + [((), 0.77, (0.0, 0.01), 1.4)])
    pushed = _trace(REST + [((), 0.8, (0.06, 0.0), 0.1)])
    stayed = _trace(REST + [({R}, 0.81, (0.01, 0.0), 0.1)])  # held, but never lifted 3 cm
    for trace, result in ((tipped, Result.KNOCKED_OVER), (pushed, Result.PUSHED), (stayed, Result.IN_PLACE)):
        assert read_failure(Task.PICK, None, World(), SPEC, trace, marks) == (FailurePhase.GRASP, result)


def test_the_step_it_fell_in_is_the_phase():
    lifted = REST + [({R}, 0.9, (0, 0), 0.0), ({R}, 1.0, (0, 0), 0.0)]
    fell = lifted + [((), 0.8, (0, 0), 0.0)] * 3
    carry = [(0, Step(StepKind.LIFT, R.value)), (4, Step(StepKind.CARRY, R.value))]
    handover = carry + [(5, Step(StepKind.TAKE, L.value))]
    on_table = World(touching={TABLE})
    assert read_failure(Task.EXCHANGE, None, on_table, SPEC, _trace(fell), carry) == (
        FailurePhase.CARRY,
        Result.DROPPED,
    )
    assert read_failure(Task.EXCHANGE, None, on_table, SPEC, _trace(fell), handover) == (
        FailurePhase.HANDOVER,
        Result.DROPPED,
    )
    in_hand = World(touching={int(RECEIVER_GRIPPER[0])})  # resting in the receiver's open hand
    assert read_failure(Task.EXCHANGE, None, in_hand, SPEC, _trace(fell), handover) == (
        FailurePhase.HANDOVER,
        Result.LOOSE,
    )
    assert read_failure(Task.EXCHANGE, None, World(), SPEC, _trace(fell), handover) is None  # not on anything


def test_held_to_the_end_and_failed_is_not_named_but_for_pour():
    held = REST + [({R}, 0.9, (0, 0), 0.0)] * 3
    assert (
        read_failure(Task.PICK, None, World(), SPEC, _trace(held), [(0, Step(StepKind.LIFT, R.value))])
        is None
    )
