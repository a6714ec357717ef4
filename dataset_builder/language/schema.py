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
    if tag not in TASK_TAGS[task]:
        raise ValueError(
            f"tag {tag.value!r} does not apply to task {task.value!r}; it has {_names(TASK_TAGS[task])}"
        )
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
        tags: Mapping with key "task" plus exactly the tags of that task.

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
    expected = {t.value for t in TASK_TAGS[task]}
    extra = set(tags) - expected - {"task"}
    if extra:
        raise ValueError(
            f"tags {sorted(extra)} do not apply to task {task.value!r}; it has {sorted(expected)}"
        )
    for tag in TASK_TAGS[task]:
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
    return out


def _names(members) -> list[str]:
    return [m.value for m in members]
