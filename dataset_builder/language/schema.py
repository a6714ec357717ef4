"""The tag schema of the thesis' Table 4.1: which tags describe which task, and their values.

This module is the single place where the closed sets of the world are named (tasks, robots, objects,
bowls, colors, table locations, quantities). The simulator (`dataset_builder.world`), the experts, the
template engine and the captioner metrics all import these names, so a sentence can only ever talk about
something the world can actually build.

Conventions of the world:
- The **left robot** is the one on the robots' own left (+y in the world frame).
- Table locations are named from the robots' point of view: "front" is the part of the table away from
  the robots (+x), "back" the part near them (-x); "left" is +y, "right" is -y. Corners combine them as
  "top" (front) / "bottom" (back) with "left"/"right", e.g. "top right" = front-right.

Failed episodes (`--failure_rate`, docs/failures.md) have tags of their own, `FAILURE_TAGS`: the task's
without what only a success measures, plus `outcome` ("failed"), `failure` (the phase it went wrong in)
and `result` (what became of the object), one of the task's `FAILURE_MODES`. A tag set without
`outcome` is a success: every recording without failures has exactly the tags it always had.
"""

from __future__ import annotations

from enum import Enum

MISSING = "missing"
"""Value the inverse engine reports for a tag it could not recover from a sentence."""


class Task(str, Enum):
    """The five bimanual tasks of the thesis (chapter 4)."""

    PICK = "pick"
    EXCHANGE = "exchange"
    TWIST = "twist"
    OPEN = "open"
    POUR = "pour"


class Tag(str, Enum):
    """Tag names of Table 4.1 (agent1/agent2 for Exchange, color1/object1/color2/object2 for Pour)."""

    ACTION = "action"
    AGENT = "agent"
    AGENT1 = "agent1"
    AGENT2 = "agent2"
    COLOR = "color"
    OBJECT = "object"
    COLOR1 = "color1"
    OBJECT1 = "object1"
    COLOR2 = "color2"
    OBJECT2 = "object2"
    DIRECTION = "direction"
    QUANTITY = "quantity"
    OUTCOME = "outcome"  # only on failures: a tag set without it is a success (FAILURE_TAGS)
    FAILURE = "failure"
    RESULT = "result"


class Agent(str, Enum):
    """The two UR5e arms; "left" is the robot on the robots' own left (+y)."""

    LEFT = "left robot"
    RIGHT = "right robot"


class Color(str, Enum):
    """The six object colors of the thesis."""

    RED = "red"
    TURQUOISE = "turquoise"
    BLUE = "blue"
    GREEN = "green"
    GRAY = "gray"
    ORANGE = "orange"


class GraspObject(str, Enum):
    """The five graspable containers (Pick, Exchange, and the poured object of Pour)."""

    MUG = "mug"
    SODA_CAN = "soda can"
    JAR = "jar"
    GLASS = "glass"
    BOTTLE = "bottle"


class Bowl(str, Enum):
    """The four bowls poured into (big/small x circular/square)."""

    BIG_CIRCULAR = "big circular bowl"
    SMALL_CIRCULAR = "small circular bowl"
    BIG_SQUARE = "big square bowl"
    SMALL_SQUARE = "small square bowl"


class Lid(str, Enum):
    """The single object of Twist and of Open."""

    JAR_LID = "jar lid"
    SAUCEPAN_LID = "saucepan lid"


class Location(str, Enum):
    """Named table locations, from the robots' point of view (module docstring)."""

    CENTER = "center"
    FRONT = "front"
    BACK = "back"
    LEFT = "left"
    RIGHT = "right"
    TOP_LEFT = "top left"
    TOP_RIGHT = "top right"
    BOTTOM_LEFT = "bottom left"
    BOTTOM_RIGHT = "bottom right"


class Quantity(str, Enum):
    """How much of the container's content landed in the bowl (measured, see the Pour task)."""

    PARTIALLY = "partially"
    FULLY = "fully"


class Outcome(str, Enum):
    """How an episode ended. Successes carry no outcome tag (their tags are Table 4.1's alone)."""

    SUCCESS = "success"
    FAILED = "failed"


class FailurePhase(str, Enum):
    """Where a failed episode went wrong, read from the simulator (`dataset_builder.failure_reading`)."""

    GRASP = "grasp"  # the object was never lifted (for Twist: the lid never held)
    CARRY = "carry"  # it fell while carried
    HANDOVER = "handover"  # Exchange: it fell between the two robots
    RELEASE = "release"  # Open: let go where it could not stay
    TWIST = "twist"  # Twist: the lid held but turned too little
    POUR = "pour"  # Pour: the tilt went wrong (too little, beside the bowl, or the container fell)


class Result(str, Enum):
    """What happened to the object of a failed episode, measured at its end."""

    IN_PLACE = "in place"
    PUSHED = "pushed aside"
    KNOCKED_OVER = "knocked over"
    DROPPED = "dropped"
    LOOSE = "loose in the gripper"  # Exchange: resting in the receiver's open hand, never grasped
    ON_PAN = "on the saucepan"
    SPILLED = "spilled"
    NOT_POURED = "not poured"


# Tags per task, in Table 4.1's order. Declared once; everything else derives from it.
TASK_TAGS: dict[Task, tuple[Tag, ...]] = {
    Task.PICK: (Tag.ACTION, Tag.AGENT, Tag.COLOR, Tag.OBJECT, Tag.DIRECTION),
    Task.EXCHANGE: (Tag.ACTION, Tag.AGENT1, Tag.AGENT2, Tag.COLOR, Tag.OBJECT),
    Task.TWIST: (Tag.ACTION, Tag.AGENT, Tag.OBJECT),
    Task.OPEN: (Tag.ACTION, Tag.AGENT, Tag.OBJECT, Tag.DIRECTION),
    Task.POUR: (
        Tag.ACTION,
        Tag.AGENT,
        Tag.COLOR1,
        Tag.OBJECT1,
        Tag.COLOR2,
        Tag.OBJECT2,
        Tag.DIRECTION,
        Tag.QUANTITY,
    ),
}


def _modes(phase: FailurePhase, *results: Result) -> tuple[tuple[FailurePhase, Result], ...]:
    """The failure modes `(phase, result)` of one phase, one per result: a run of `FAILURE_MODES`."""
    return tuple((phase, result) for result in results)


P, X = FailurePhase, Result
# A grasp that never lifts the object (left in place, pushed aside, knocked over) or a carry that drops it.
_GRASP_OR_CARRY = _modes(P.GRASP, X.IN_PLACE, X.PUSHED, X.KNOCKED_OVER) + _modes(P.CARRY, X.DROPPED)
# The (phase, result) pairs a failure of each task can have: what the simulator can show of it.
FAILURE_MODES: dict[Task, tuple[tuple[FailurePhase, Result], ...]] = {
    Task.PICK: _GRASP_OR_CARRY,
    Task.EXCHANGE: _GRASP_OR_CARRY + _modes(P.HANDOVER, X.DROPPED, X.LOOSE),
    Task.TWIST: _modes(P.GRASP, X.IN_PLACE) + _modes(P.TWIST, X.IN_PLACE),
    Task.OPEN: _modes(P.GRASP, X.IN_PLACE)
    + _modes(P.CARRY, X.DROPPED, X.ON_PAN)
    + _modes(P.RELEASE, X.ON_PAN),
    Task.POUR: _GRASP_OR_CARRY + _modes(P.POUR, X.DROPPED, X.SPILLED, X.NOT_POURED),
}
_OUTCOME_TAGS = (Tag.OUTCOME, Tag.FAILURE, Tag.RESULT)
# Tags of a failed episode: Table 4.1's without what only a success measures (Open's direction is where
# the lid was put down, Pour's quantity how much landed in the bowl), then outcome, phase and result.
FAILURE_TAGS: dict[Task, tuple[Tag, ...]] = {
    task: tuple(t for t in tags if t not in (Tag.QUANTITY,) and (task, t) != (Task.OPEN, Tag.DIRECTION))
    + _OUTCOME_TAGS
    for task, tags in TASK_TAGS.items()
}


def is_failure(tags) -> bool:
    """Whether a tag set describes a failed episode."""
    outcome = tags.get(Tag.OUTCOME.value)
    return (outcome.value if isinstance(outcome, Enum) else outcome) == Outcome.FAILED.value


def task_tags(task: Task | str, failed: bool = False) -> tuple[Tag, ...]:
    """The tags of a task's successful (`TASK_TAGS`) or failed (`FAILURE_TAGS`) episodes."""
    return (FAILURE_TAGS if failed else TASK_TAGS)[Task(task)]


# The values each (task, tag) may take. The action tag's value is the task's own name.
OPEN_DIRECTIONS: tuple[Location, ...] = (Location.LEFT, Location.RIGHT)


def tag_values(task: Task, tag: Tag) -> tuple[str, ...]:
    """Returns the admissible values of `tag` for `task`.

    Args:
        task: The task.
        tag: One of `TASK_TAGS[task]`.

    Returns:
        The values as plain strings, in a fixed order.

    Raises:
        ValueError: If `tag` does not apply to `task`.
    """
    task = Task(task)
    tag = Tag(tag)
    if tag not in TASK_TAGS[task] + FAILURE_TAGS[task]:
        raise ValueError(
            f"tag {tag.value!r} does not apply to task {task.value!r}; it has {_names(TASK_TAGS[task])}"
        )
    if tag is Tag.OUTCOME:
        return (Outcome.FAILED.value,)
    if tag is Tag.FAILURE:
        return tuple(dict.fromkeys(p.value for p, _ in FAILURE_MODES[task]))
    if tag is Tag.RESULT:
        return tuple(dict.fromkeys(r.value for _, r in FAILURE_MODES[task]))
    if tag is Tag.ACTION:
        return (task.value,)
    if tag in (Tag.AGENT, Tag.AGENT1, Tag.AGENT2):
        return tuple(a.value for a in Agent)
    if tag in (Tag.COLOR, Tag.COLOR1, Tag.COLOR2):
        return tuple(c.value for c in Color)
    if tag is Tag.QUANTITY:
        return tuple(q.value for q in Quantity)
    if tag is Tag.OBJECT2:
        return tuple(b.value for b in Bowl)
    if tag in (Tag.OBJECT, Tag.OBJECT1):
        if task is Task.TWIST:
            return (Lid.JAR_LID.value,)
        if task is Task.OPEN:
            return (Lid.SAUCEPAN_LID.value,)
        return tuple(o.value for o in GraspObject)
    # Tag.DIRECTION
    if task is Task.OPEN:
        return tuple(d.value for d in OPEN_DIRECTIONS)
    return tuple(loc.value for loc in Location)


def validate_tags(tags: dict[str, str]) -> dict[str, str]:
    """Checks a tag dict (`{"task": ..., <tag>: <value>, ...}`) against the schema.

    Args:
        tags: Mapping with key "task" plus exactly the tags of that task: `TASK_TAGS` for a success,
            `FAILURE_TAGS` for a failure (outcome "failed"), whose phase and result are one of the
            task's `FAILURE_MODES`.

    Returns:
        The same mapping, with enum members converted to plain strings.

    Raises:
        ValueError: Naming the bad key or value and listing the valid ones.
    """
    if "task" not in tags:
        raise ValueError(f"tags need a 'task' key; got keys {sorted(tags)}")
    try:
        task = Task(tags["task"])
    except ValueError:
        raise ValueError(f"unknown task {tags['task']!r}; valid: {_names(Task)}") from None
    out = {"task": task.value}
    names = task_tags(task, failed=Tag.OUTCOME.value in tags)
    expected = {t.value for t in names}
    extra = set(tags) - expected - {"task"}
    if extra:
        raise ValueError(
            f"tags {sorted(extra)} do not apply to task {task.value!r}; it has {sorted(expected)}"
        )
    for tag in names:
        if tag.value not in tags:
            raise ValueError(f"task {task.value!r} needs tag {tag.value!r}")
        value = tags[tag.value]
        value = value.value if isinstance(value, Enum) else value
        valid = tag_values(task, tag)
        if value not in valid:
            raise ValueError(
                f"bad value {value!r} for tag {tag.value!r} of task {task.value!r}; valid: {list(valid)}"
            )
        out[tag.value] = value
    if Tag.OUTCOME in names:
        mode = (FailurePhase(out[Tag.FAILURE.value]), Result(out[Tag.RESULT.value]))
        if mode not in FAILURE_MODES[task]:
            valid = [(p.value, r.value) for p, r in FAILURE_MODES[task]]
            raise ValueError(f"failure {mode[0].value!r} with result {mode[1].value!r} is not one of "
                             f"task {task.value!r}'s {valid}")  # fmt: skip
    return out


def _names(members) -> list[str]:
    return [m.value for m in members]
