"""Valid tag sets: checking, enumerating and sampling them (schema values from `schema.py`).

A tag set is a plain dict such as `{"task": "twist", "action": "twist", "agent": "right robot",
"object": "jar lid"}`. On top of `schema.validate_tags` the only extra rule is that an Exchange has two
different robots: agent1 (the giver) hands the object to agent2 (the receiver), the other robot.
"""

from __future__ import annotations

import functools
import itertools
import random
from collections.abc import Iterator, Mapping
from enum import Enum

from .schema import FAILURE_MODES, FAILURE_TAGS, TASK_TAGS, Agent, Tag, Task, tag_values, validate_tags


def other_agent(agent: str) -> str:
    """Returns the other robot.

    Args:
        agent: An `Agent` value.

    Returns:
        "right robot" for "left robot" and vice versa.

    Raises:
        ValueError: If `agent` is not an `Agent` value.
    """
    agent = Agent(agent)
    return (Agent.RIGHT if agent is Agent.LEFT else Agent.LEFT).value


@functools.cache
def _admissible(task: str, failed: bool = False) -> tuple[tuple[str, frozenset[str]], ...]:
    """(tag name, admissible values) per tag of a task, cached: `validate_tags` is slow in bulk."""
    task = Task(task)
    tags = (FAILURE_TAGS if failed else TASK_TAGS)[task]
    return tuple((tag.value, frozenset(tag_values(task, tag))) for tag in tags)


@functools.cache
def _modes(task: str) -> frozenset[tuple[str, str]]:
    return frozenset((p.value, r.value) for p, r in FAILURE_MODES[Task(task)])


_TASK_NAMES = frozenset(t.value for t in Task)


def _plain(value: object) -> object:
    return value.value if isinstance(value, Enum) else value


def _fast_validate(tags: Mapping) -> dict[str, str] | None:
    """The validated tags if they are valid, else None (then `validate_tags` explains what is wrong)."""
    task = _plain(tags.get("task"))
    if not isinstance(task, str) or task not in _TASK_NAMES:
        return None
    failed = Tag.OUTCOME.value in tags
    admissible = _admissible(task, failed)
    if len(tags) != len(admissible) + 1:
        return None
    out = {"task": task}
    for name, values in admissible:
        value = _plain(tags.get(name))
        if not isinstance(value, str) or value not in values:
            return None
        out[name] = value
    if failed and (out[Tag.FAILURE.value], out[Tag.RESULT.value]) not in _modes(task):
        return None
    return out


def check_tags(tags: Mapping[str, str]) -> dict[str, str]:
    """Validates a tag set for sentence generation.

    Args:
        tags: `{"task": ..., <tag>: <value>, ...}` with exactly the tags of the task.

    Returns:
        A new dict with the tags as plain strings.

    Raises:
        ValueError: Naming the bad key or value (from `validate_tags`), or if an Exchange has the same
            robot as giver and receiver.
    """
    if not isinstance(tags, Mapping):
        raise ValueError(f"tags must be a dict, got {type(tags).__name__}")
    out = _fast_validate(tags)
    if out is None:
        out = validate_tags(dict(tags))  # raises with the schema's message
    if out["task"] == Task.EXCHANGE.value and out[Tag.AGENT1.value] == out[Tag.AGENT2.value]:
        raise ValueError(
            f"exchange needs two different robots; got agent1 = agent2 = {out[Tag.AGENT1.value]!r}"
        )
    return out


def all_tag_sets(task: str) -> Iterator[dict[str, str]]:
    """Yields every valid tag set of a task, in a fixed order.

    Args:
        task: A `Task` value.

    Yields:
        Tag dicts; for Exchange only those with agent2 = the other robot (60 sets), for Pour 25,920.
    """
    task = Task(task)
    tags = TASK_TAGS[task]
    for values in itertools.product(*(tag_values(task, tag) for tag in tags)):
        out = {"task": task.value, **{tag.value: v for tag, v in zip(tags, values, strict=True)}}
        if task is Task.EXCHANGE and out[Tag.AGENT1.value] == out[Tag.AGENT2.value]:
            continue
        yield out


def failure_tag_sets(task: str) -> Iterator[dict[str, str]]:
    """Yields every valid tag set of a task's failed episodes, in a fixed order.

    The success tags that a failure keeps (`schema.FAILURE_TAGS`) times the task's (phase, result) pairs.
    """
    task = Task(task)
    kept = [t for t in FAILURE_TAGS[task] if t not in (Tag.OUTCOME, Tag.FAILURE, Tag.RESULT)]
    for values in itertools.product(*(tag_values(task, tag) for tag in kept)):
        out = {"task": task.value, **{tag.value: v for tag, v in zip(kept, values, strict=True)}}
        if task is Task.EXCHANGE and out[Tag.AGENT1.value] == out[Tag.AGENT2.value]:
            continue
        for phase, result in FAILURE_MODES[task]:
            yield {
                **out,
                Tag.OUTCOME.value: "failed",
                Tag.FAILURE.value: phase.value,
                Tag.RESULT.value: result.value,
            }


def sample_tags(task: str, rng: random.Random) -> dict[str, str]:
    """Draws a tag set uniformly from the valid tag sets of a task.

    Each tag is drawn independently and uniformly, except that the Exchange receiver is the robot that
    is not the giver; the valid sets are exactly this product, so the draw is uniform over them.

    Args:
        task: A `Task` value.
        rng: The random generator (the caller's, so the draw is reproducible).

    Returns:
        A tag dict that passes `check_tags`.

    Raises:
        ValueError: If `task` is not a `Task` value.
    """
    try:
        task = Task(task)
    except ValueError:
        raise ValueError(f"unknown task {task!r}; valid: {[t.value for t in Task]}") from None
    out = {"task": task.value}
    for tag in TASK_TAGS[task]:
        if task is Task.EXCHANGE and tag is Tag.AGENT2:
            out[tag.value] = other_agent(out[Tag.AGENT1.value])
        else:
            out[tag.value] = rng.choice(tag_values(task, tag))
    return out
