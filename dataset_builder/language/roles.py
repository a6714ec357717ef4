"""Roles: what each tag of a task is about, the same for every task, and sentences with roles left open.

A tag names a *role* of the episode: who acted, what was held, its colour, where, into what, how much.
Pick's `object`, Exchange's `object` and Pour's `object1` are all the object that was held (`HELD_OBJECT`),
so one part of a model can name it for every task, over every value the schema admits for that task,
never over which (task, object) pairs happened to be recorded together.

`delexicalize` turns a sentence of the template engine into the same sentence with every value slot left
open (`<object>`, `<loc>`, ...; structure, verbs and determiners kept); `realize` fills those slots from a
tag set with each value's canonical words (the word maps are the template engine's, shared by every task).
`parse(realize(delexicalize(s, tags), tags)) == tags` for every sentence the engine writes (tested).

Failed episodes (`schema.FAILURE_TAGS`) add three roles, the same for every task: the outcome (success
or failed, a success's implicit), the failure phase and what became of the object (`OUTCOME_ROLES`).
Their sentences are the failure structures, whose `<fail>` slot the phase and result fill.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Mapping
from enum import StrEnum

from .lexicon import AGENT_SIDES
from .schema import (
    FAILURE_MODES,
    FAILURE_TAGS,
    FailurePhase,
    Outcome,
    Result,
    Tag,
    Task,
    is_failure,
    tag_values,
)
from .templates import slot_options, slots, structures_of


class Role(StrEnum):
    """What a tag is about, whatever the task."""

    ACTION = "action"
    AGENT = "agent"  # the robot that acts (Exchange: the giver)
    RECEIVER = "receiver"  # Exchange: the robot handed the object
    HELD_OBJECT = "held_object"
    HELD_COLOR = "held_color"
    TARGET_OBJECT = "target_object"  # Pour: the bowl
    TARGET_COLOR = "target_color"
    DIRECTION = "direction"
    QUANTITY = "quantity"
    OUTCOME = "outcome"  # success or failed, for every task
    FAILURE = "failure"  # the phase a failure went wrong in
    RESULT = "result"  # what became of the object


ROLES = tuple(Role)  # a fixed order: the columns of a model's role targets
OUTCOME_ROLES = (Role.OUTCOME, Role.FAILURE, Role.RESULT)
TAG_ROLES = tuple(r for r in ROLES if r not in OUTCOME_ROLES)  # Table 4.1's roles

# The tag of each role, per task (a role a task lacks is absent).
ROLE_TAGS: dict[Task, dict[Role, Tag]] = {
    Task.PICK: {
        Role.ACTION: Tag.ACTION,
        Role.AGENT: Tag.AGENT,
        Role.HELD_OBJECT: Tag.OBJECT,
        Role.HELD_COLOR: Tag.COLOR,
        Role.DIRECTION: Tag.DIRECTION,
    },
    Task.EXCHANGE: {
        Role.ACTION: Tag.ACTION,
        Role.AGENT: Tag.AGENT1,
        Role.RECEIVER: Tag.AGENT2,
        Role.HELD_OBJECT: Tag.OBJECT,
        Role.HELD_COLOR: Tag.COLOR,
    },
    Task.TWIST: {Role.ACTION: Tag.ACTION, Role.AGENT: Tag.AGENT, Role.HELD_OBJECT: Tag.OBJECT},
    Task.OPEN: {
        Role.ACTION: Tag.ACTION,
        Role.AGENT: Tag.AGENT,
        Role.HELD_OBJECT: Tag.OBJECT,
        Role.DIRECTION: Tag.DIRECTION,
    },
    Task.POUR: {
        Role.ACTION: Tag.ACTION,
        Role.AGENT: Tag.AGENT,
        Role.HELD_OBJECT: Tag.OBJECT1,
        Role.HELD_COLOR: Tag.COLOR1,
        Role.TARGET_OBJECT: Tag.OBJECT2,
        Role.TARGET_COLOR: Tag.COLOR2,
        Role.DIRECTION: Tag.DIRECTION,
        Role.QUANTITY: Tag.QUANTITY,
    },
}


_OUTCOME_VALUES = {
    Role.OUTCOME: tuple(o.value for o in Outcome),
    Role.FAILURE: tuple(p.value for p in FailurePhase),
    Role.RESULT: tuple(r.value for r in Result),
}


@functools.cache
def role_values(role: Role | str) -> tuple[str, ...]:
    """Every value a role takes in some task, in schema order (the classes of a model's role head)."""
    role = Role(role)
    if role in _OUTCOME_VALUES:
        return _OUTCOME_VALUES[role]
    values: dict[str, None] = {}
    for task, tags in ROLE_TAGS.items():
        if role in tags:
            values.update(dict.fromkeys(tag_values(task, tags[role])))
    return tuple(values)


@functools.cache
def admissible(task: Task | str, role: Role | str) -> tuple[str, ...]:
    """The values the schema admits for `role` in `task` (empty if the task lacks the role)."""
    task, role = Task(task), Role(role)
    if role is Role.OUTCOME:
        return _OUTCOME_VALUES[role]
    if role in (Role.FAILURE, Role.RESULT):
        return tag_values(task, Tag(role.value))
    tag = ROLE_TAGS[task].get(role)
    return () if tag is None else tag_values(task, tag)


def roles_of(tags: Mapping[str, str]) -> dict[Role, str]:
    """`{role: value}` of a tag set (with its outcome; a failure's phase and result)."""
    out = {role: tags[tag.value] for role, tag in ROLE_TAGS[Task(tags["task"])].items() if tag.value in tags}
    out[Role.OUTCOME] = Outcome.FAILED.value if is_failure(tags) else Outcome.SUCCESS.value
    if is_failure(tags):
        out[Role.FAILURE], out[Role.RESULT] = tags[Tag.FAILURE.value], tags[Tag.RESULT.value]
    return out


def tags_of(task: Task | str, roles: Mapping[Role | str, str]) -> dict[str, str]:
    """The tag set of `task` whose roles have the values `roles` (extra roles are ignored).

    With the outcome "failed" it is a failure's tag set; a phase and result that the task cannot show
    together take the phase's first result (the role heads pick them one by one).
    """
    task = Task(task)
    failed = roles.get(Role.OUTCOME, roles.get(Role.OUTCOME.value)) == Outcome.FAILED.value
    kept = set(FAILURE_TAGS[task]) if failed else None
    tags = {"task": task.value}
    for role, tag in ROLE_TAGS[task].items():
        if kept is None or tag in kept:
            tags[tag.value] = task.value if role is Role.ACTION else roles[role]
    if failed:
        phase, result = (roles.get(r, roles.get(r.value)) for r in (Role.FAILURE, Role.RESULT))
        modes = [(p.value, x.value) for p, x in FAILURE_MODES[task]]
        if (phase, result) not in modes:
            phase, result = next((m for m in modes if m[0] == phase), modes[0])
        tags |= {Tag.OUTCOME.value: Outcome.FAILED.value, Tag.FAILURE.value: phase, Tag.RESULT.value: result}
    return tags


# ------------------------------------------------------------------------------------ open sentences
_VALUE_SLOTS = frozenset(("agent", "agent1", "agent2", "color", "color1", "object", "object1"))
_VALUE_SLOTS |= {"bowl", "loc", "dir", "quantity", "fail"}
_AGENT_SLOTS = frozenset(("agent", "agent1", "agent2"))
_TOKEN = re.compile(r"<(\w+)>")


def _pattern(structure: str, tags: Mapping[str, str]) -> re.Pattern:
    """A regex matching every sentence of `structure` for `tags`, one named group per slot."""
    return _compiled(structure, tuple(sorted(tags.items())))


@functools.lru_cache(maxsize=4096)
def _compiled(structure: str, items: tuple[tuple[str, str], ...]) -> re.Pattern:
    tags = dict(items)
    out, pos = [], 0
    for m in re.finditer(r"\{(\w+)\}", structure):
        out.append(re.escape(structure[pos : m.start()]))
        options = sorted(slot_options(tags, m.group(1)), key=len, reverse=True)
        out.append(f"(?P<{m.group(1)}>" + "|".join(re.escape(o) for o in options) + ")")
        pos = m.end()
    out.append(re.escape(structure[pos:]))
    return re.compile("".join(out))


def delexicalize(sentence: str, tags: Mapping[str, str]) -> str:
    """The sentence with its value slots open, e.g. "the <agent> robot took the <color> <object> from <loc>".

    Args:
        sentence: A sentence the template engine wrote for `tags`.
        tags: Its tag set.

    Returns:
        Lower case, "an" written "a" (realize puts it back); agent slots keep their noun ("<agent> arm").

    Raises:
        ValueError: No structure of the task writes `sentence` for `tags`.
    """
    text = re.sub(r"\ban\b", "a", sentence.strip().lower())
    for structure in structures_of(tags):
        m = _pattern(structure, tags).fullmatch(text)
        if m is None:
            continue
        filled = {}
        for name in slots(structure):
            if name in _AGENT_SLOTS:
                filled[name] = f"<{name}> {m.group(name).split(' ', 1)[1]}"  # side open, noun kept
            else:
                filled[name] = f"<{name}>" if name in _VALUE_SLOTS else m.group(name)
        return structure.format(**filled)
    raise ValueError(f"no structure of {tags['task']!r} writes {sentence!r} for tags {dict(tags)}")


def realize(open_sentence: str, tags: Mapping[str, str]) -> str:
    """Fills the open slots of a (delexicalized) sentence with the canonical words of `tags`' values.

    A slot whose tag the task lacks, or an unknown slot, is left out (a model's sentence may hold one).
    """

    def fill(m: re.Match) -> str:
        name = m.group(1)
        if name in _AGENT_SLOTS:
            return AGENT_SIDES[tags[name]] if name in tags else ""
        try:
            return slot_options(tags, name)[0]
        except KeyError:
            return ""

    text = re.sub(r"\s+", " ", _TOKEN.sub(fill, open_sentence)).strip()
    text = re.sub(r"\ba (?=[aeiou])", "an ", text)
    return text[:1].upper() + text[1:] if text else text


def open_slot_tokens() -> frozenset[str]:
    """Every token `delexicalize` can write for an open slot."""
    return frozenset(f"<{name}>" for name in _VALUE_SLOTS)
