"""Injected faults: what an expert does wrong in an episode recorded to fail, drawn from the episode seed.

A fault is a small, physical mistake of the scripted expert (the grasp a few centimetres off, the gripper
closing too early or opening during the carry, the Exchange receiver closing too late, a twist stopped
short, a pour that tilts too little or aims beside the bowl). The expert applies it (`Motion.fault`);
whether the episode then fails, and how, is read from the simulator afterwards
(`dataset_builder.failure_reading`), never from the fault: a fault that happens not to matter gives a
success.

Which slots of a recording are failure slots is drawn from the slot's first seed, and each try's fault
from that try's seed, each from a generator of its own (`default_rng([seed, FAULT_STREAM])`), so the
episode's own draws, and every default recording, are left exactly as they are.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from dataset_builder.language.schema import Task
from dataset_builder.language.steps import StepKind

SLOT_STREAM = 3  # default_rng([first seed of a slot, SLOT_STREAM]): is the slot a failure slot
FAULT_STREAM = 2  # default_rng([seed, FAULT_STREAM]): the fault of a try (conditions use stream 1)


class FaultKind(StrEnum):
    """The mistakes an expert can be made to make."""

    GRASP_OFFSET = "grasp_offset"  # the grasp pose `amount` m off in the plane: the fingers miss
    EARLY_CLOSE = "early_close"  # the descent stops at `amount` of the way down and the gripper closes
    CARRY_RELEASE = "carry_release"  # the gripper opens `amount` control steps into the carry
    LATE_CLOSE = "late_close"  # Exchange: the receiver closes `amount` steps after the giver lets go
    PLACE_SHORT = "place_short"  # Open: the lid put down `amount` m short of its place, on the pan's rim
    TWIST_SHORT = "twist_short"  # the twist turns only `amount` of its angle
    POUR_SHALLOW = "pour_shallow"  # the tilt stops at `amount` rad
    POUR_BESIDE = "pour_beside"  # the pour pose `amount` m short of the bowl: the flow lands beside it


@dataclass(frozen=True)
class Fault:
    """One injected fault.

    Attributes:
        kind: What goes wrong.
        amount: How much (its unit depends on the kind: see `FaultKind`).
        angle: Direction of a grasp offset in the plane (rad).
    """

    kind: FaultKind
    amount: float
    angle: float = 0.0

    def offset(self) -> np.ndarray:
        """The grasp offset (3,) in the world frame (zero for other kinds)."""
        if self.kind is not FaultKind.GRASP_OFFSET:
            return np.zeros(3)
        return self.amount * np.array([np.cos(self.angle), np.sin(self.angle), 0.0])

    def to_dict(self) -> dict:
        """JSON-able form (for logs and benches)."""
        return {"kind": self.kind.value, "amount": round(self.amount, 4), "angle": round(self.angle, 4)}


# The control steps into which step the gripper opens for CARRY_RELEASE (counted from that step's start).
RELEASE_STEP: dict[Task, StepKind] = {
    Task.PICK: StepKind.LIFT,
    Task.EXCHANGE: StepKind.CARRY,
    Task.OPEN: StepKind.CARRY,
    Task.POUR: StepKind.CARRY,
}

# Per task, the faults it can be given and the range `amount` is drawn from (uniformly).
FAULT_RANGES: dict[Task, dict[FaultKind, tuple[float, float]]] = {
    Task.PICK: {
        FaultKind.GRASP_OFFSET: (0.025, 0.06),
        FaultKind.EARLY_CLOSE: (0.0, 0.6),
        FaultKind.CARRY_RELEASE: (10, 38),  # the lift is 30 steps, the hold 10 more
    },
    Task.EXCHANGE: {
        FaultKind.GRASP_OFFSET: (0.025, 0.06),
        FaultKind.EARLY_CLOSE: (0.0, 0.6),
        FaultKind.CARRY_RELEASE: (5, 60),  # the carry is 60 steps, then 8 of hold
        FaultKind.LATE_CLOSE: (5, 30),
    },
    Task.TWIST: {
        FaultKind.GRASP_OFFSET: (0.015, 0.04),
        FaultKind.TWIST_SHORT: (0.15, 0.7),  # success needs 60 of the 95 commanded degrees (0.63)
    },
    Task.OPEN: {
        FaultKind.GRASP_OFFSET: (0.015, 0.04),
        FaultKind.EARLY_CLOSE: (0.0, 0.4),  # closer to the knob, fingertips closing on it went unstable
        FaultKind.CARRY_RELEASE: (5, 45),  # the carry is 45 steps
        FaultKind.PLACE_SHORT: (0.04, 0.09),  # the lid's rim 4 cm from the pan's at its place
    },
    Task.POUR: {
        FaultKind.GRASP_OFFSET: (0.03, 0.06),
        FaultKind.CARRY_RELEASE: (5, 50),  # the carry is 50 steps
        FaultKind.POUR_SHALLOW: (np.deg2rad(45.0), np.deg2rad(95.0)),
        FaultKind.POUR_BESIDE: (0.06, 0.14),
    },
}


def draw_fault(task: Task | str, seed: int, kind: FaultKind | str | None = None) -> Fault:
    """The fault of the try with seed `seed`: a kind of the task's, uniformly, and its amount.

    `kind` forces the kind (benches and tests); the amount and angle are drawn as they would be.

    Raises:
        ValueError: `kind` is not one of the task's.
    """
    rng = np.random.default_rng([seed, FAULT_STREAM])
    ranges = FAULT_RANGES[Task(task)]
    kinds = list(ranges)
    drawn = kinds[int(rng.integers(len(kinds)))]
    kind = drawn if kind is None else FaultKind(kind)
    if kind not in ranges:
        raise ValueError(
            f"task {Task(task).value!r} has no fault {kind.value!r}; it has {[k.value for k in kinds]}"
        )
    lo, hi = ranges[kind]
    amount = float(rng.uniform(lo, hi))
    angle = float(rng.uniform(-np.pi, np.pi))
    return Fault(kind, amount, angle)


def is_failure_slot(first_seed: int, rate: float) -> bool:
    """Whether the slot whose first try has seed `first_seed` records a failure, at share `rate`."""
    if rate <= 0.0:
        return False
    return bool(np.random.default_rng([first_seed, SLOT_STREAM]).random() < rate)
