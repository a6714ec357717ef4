"""Inverse template engine: the tags a sentence states (thesis 4.2, "reducing all predicted words to tags").

The parser is built from the same word tables as the generator (`lexicon.py`): it spots phrases by
longest match, then assigns them to tags with a few role cues that the structures of `templates.py` use:

- "<side> <robot noun>" is an agent. For Exchange, "to the X" marks the receiver, "from/by the X" the giver,
  a subject is the giver of a giving verb and the receiver of "received"; a robot that is not named is the
  other one.
- A run of size/color/shape words before "bowl" (or containing a size or shape word) is the Pour bowl:
  object2 from size + shape, color2 from its color. Colors outside it are color/color1.
- A location word followed by "of"/"side"/"corner" is the direction; an unmarked one is a fallback.

`parse` never raises on a sentence: whatever it cannot recover is `MISSING`, and a value that is not
admissible for the task (e.g. a corner as an Open direction) is treated as not recovered.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import logging
import re
from typing import NamedTuple

from .lexicon import (
    ACTION_BASES,
    ACTION_VERBS,
    AGENT_NOUNS,
    AGENT_SIDES,
    ATTEMPT_VERBS,
    BOWL_BY_PARTS,
    BOWL_NOUN,
    BOWL_SHAPES,
    BOWL_SIZES,
    COLOR_TERMS,
    DETERMINERS,
    FAILURE_TERMS,
    GIVER_CUES,
    LOCATION_TERMS,
    OBJECT_TERMS,
    QUANTITY_TERMS,
    RECEIVE_VERBS,
    RECEIVER_CUES,
    location_cues,
)
from .schema import MISSING, Lid, Outcome, Tag, Task, tag_values, task_tags
from .tagsets import other_agent

logger = logging.getLogger(__name__)

_WORD = re.compile(r"[a-z]+")
_ARTICLES = frozenset((*DETERMINERS, "an"))
_LOCATION_CUES = location_cues()
_BOWL_PARTS = frozenset(("size", "color", "shape"))


def _build_lexicon() -> dict[tuple[str, ...], tuple[str, str]]:
    """Phrase (token tuple) -> (kind, value), from the lexicon tables."""
    entries: list[tuple[str, str, str]] = []  # (phrase, kind, value)
    for agent, side in AGENT_SIDES.items():
        entries += [(f"{side} {noun}", "agent", agent) for noun in AGENT_NOUNS]
    for task, pairs in ACTION_VERBS.items():
        entries += [(form, "action", task) for pair in pairs for form in pair]
    entries += [(verb, "receive", Task.EXCHANGE.value) for verb in RECEIVE_VERBS]
    entries += [(base, "action", task) for task, bases in ACTION_BASES.items() for base in bases]
    entries += [(verb, "attempt", Outcome.FAILED.value) for verb in ATTEMPT_VERBS]
    entries += [(term, "failure", "|".join(mode)) for mode, terms in FAILURE_TERMS.items() for term in terms]
    entries += [(term, "color", value) for value, terms in COLOR_TERMS.items() for term in terms]
    entries += [(term, "object", value) for value, terms in OBJECT_TERMS.items() for term in terms]
    entries += [(term, "size", value) for value, terms in BOWL_SIZES.items() for term in terms]
    entries += [(term, "shape", value) for value, terms in BOWL_SHAPES.items() for term in terms]
    entries += [(BOWL_NOUN, "bowl", BOWL_NOUN)]
    entries += [(term, "location", value) for value, terms in LOCATION_TERMS.items() for term in terms]
    entries += [(term, "quantity", value) for value, terms in QUANTITY_TERMS.items() for term in terms]
    lexicon: dict[tuple[str, ...], tuple[str, str]] = {}
    for phrase, kind, value in entries:
        key = tuple(phrase.split())
        if lexicon.setdefault(key, (kind, value)) != (kind, value):
            raise ValueError(f"phrase {phrase!r} is ambiguous: {lexicon[key]} and {(kind, value)}")
    # The head of a multi-word verb alone still names the action ("picked the mug up").
    for pair in itertools.chain.from_iterable(ACTION_VERBS.values()):
        for form in pair:
            if " " in form:
                lexicon.setdefault((form.split()[0],), lexicon[tuple(form.split())])
    return lexicon


def _index_by_first(
    lexicon: dict[tuple[str, ...], tuple[str, str]],
) -> dict[str, list[tuple[int, tuple[str, ...], str, str]]]:
    """First token -> (length, phrase, kind, value) of the phrases starting with it, longest first."""
    index: dict[str, list[tuple[int, tuple[str, ...], str, str]]] = {}
    for phrase, (kind, value) in sorted(lexicon.items(), key=lambda item: -len(item[0])):
        index.setdefault(phrase[0], []).append((len(phrase), phrase, kind, value))
    return index


_LEXICON = _build_lexicon()
_BY_FIRST = _index_by_first(_LEXICON)


_TASKS: dict[str, Task] = {t.value: t for t in Task}


@functools.cache
def _plan(task: Task, failed: bool = False) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """(tag name, admissible values) for each tag of a task's successes (or failures) but the action."""
    return tuple(
        (tag.value, tag_values(task, tag)) for tag in task_tags(task, failed) if tag is not Tag.ACTION
    )


class Mention(NamedTuple):
    """A spotted phrase: tokens `[start, end)` of the sentence naming `value` of `kind`."""

    kind: str
    value: str
    start: int
    end: int


def tokenize(sentence: object) -> list[str]:
    """Lower-cases, keeps only letter runs and collapses immediately repeated words.

    No template produces the same word twice in a row, so collapsing only removes model stutter.
    Anything that is not a string gives no tokens.
    """
    if not isinstance(sentence, str):
        return []
    return [word for word, _ in itertools.groupby(_WORD.findall(sentence.lower()))]


def spot(tokens: list[str]) -> list[Mention]:
    """Finds lexicon phrases left to right, taking the longest phrase at each position."""
    mentions: list[Mention] = []
    n_tokens = len(tokens)
    i = 0
    while i < n_tokens:
        start = i
        for length, phrase, kind, value in _BY_FIRST.get(tokens[i], ()):
            end = i + length
            if length == 1 or tuple(tokens[i:end]) == phrase:
                mentions.append(Mention(kind, value, i, end))
                i = end
                break
        if i == start:
            i += 1
    return mentions


@dataclasses.dataclass
class _Reading:
    """Candidates per role, in sentence order."""

    action: str | None = None
    receive: bool = False
    agents: list[tuple[Mention, str | None]] = dataclasses.field(default_factory=list)  # (mention, cue)
    colors: list[str] = dataclasses.field(default_factory=list)
    objects: list[str] = dataclasses.field(default_factory=list)
    bowl_colors: list[str] = dataclasses.field(default_factory=list)
    bowls: list[str] = dataclasses.field(default_factory=list)
    locations: list[str] = dataclasses.field(default_factory=list)
    quantities: list[str] = dataclasses.field(default_factory=list)
    attempted: bool = False
    failures: list[str] = dataclasses.field(default_factory=list)  # "phase|result" of failure clauses


def _cue(tokens: list[str], start: int) -> str | None:
    """The word before a mention, skipping one article ("to the right robot" -> "to")."""
    i = start - 1
    if i >= 0 and tokens[i] in _ARTICLES:
        i -= 1
    return tokens[i] if i >= 0 else None


def _read(tokens: list[str], mentions: list[Mention]) -> _Reading:
    reading = _Reading()
    cued_locations: list[str] = []
    other_locations: list[str] = []
    i = 0
    while i < len(mentions):
        m = mentions[i]
        if m.kind in _BOWL_PARTS:
            # A maximal run of adjacent size/color/shape words: the bowl if "bowl" follows it or it has a
            # size or shape word, else (a lone color) the object's color.
            j = i + 1
            while (
                j < len(mentions)
                and mentions[j].kind in _BOWL_PARTS
                and mentions[j].start == mentions[j - 1].end
            ):
                j += 1
            run = mentions[i:j]
            before_bowl = (
                j < len(mentions) and mentions[j].kind == "bowl" and mentions[j].start == run[-1].end
            )
            if before_bowl or any(r.kind != "color" for r in run):
                reading.bowl_colors += [r.value for r in run if r.kind == "color"]
                size = next((r.value for r in run if r.kind == "size"), None)
                shape = next((r.value for r in run if r.kind == "shape"), None)
                if size and shape:
                    reading.bowls.append(BOWL_BY_PARTS[(size, shape)])
            else:
                reading.colors += [r.value for r in run]
            i = j
            continue
        if m.kind in ("action", "receive") and reading.action is None:
            reading.action = m.value
            reading.receive = m.kind == "receive"
        elif m.kind == "agent":
            reading.agents.append((m, _cue(tokens, m.start)))
        elif m.kind == "object":
            reading.objects.append(m.value)
        elif m.kind == "location":
            cued = m.end < len(tokens) and tokens[m.end] in _LOCATION_CUES
            (cued_locations if cued else other_locations).append(m.value)
        elif m.kind == "quantity":
            reading.quantities.append(m.value)
        elif m.kind == "attempt":
            reading.attempted = True
        elif m.kind == "failure":
            reading.failures.append(m.value)
        i += 1
    reading.locations = cued_locations + other_locations
    return reading


def _exchange_roles(reading: _Reading) -> tuple[str, str]:
    """(giver, receiver) from the agent mentions and their cues; an unnamed role is the other robot."""
    giver = receiver = None
    for mention, cue in reading.agents:
        if cue in RECEIVER_CUES:
            is_receiver = True
        elif cue in GIVER_CUES:
            is_receiver = False
        else:  # a subject
            is_receiver = reading.receive
        if is_receiver and receiver is None:
            receiver = mention.value
        elif not is_receiver and giver is None:
            giver = mention.value
    if giver is None and receiver is not None:
        giver = other_agent(receiver)
    if receiver is None and giver is not None:
        receiver = other_agent(giver)
    return giver or MISSING, receiver or MISSING


def _guess_task(reading: _Reading) -> str | None:
    """The task when no action word is present, from the objects a task alone uses."""
    if Lid.JAR_LID.value in reading.objects:
        return Task.TWIST.value
    if Lid.SAUCEPAN_LID.value in reading.objects:
        return Task.OPEN.value
    if reading.bowls or reading.bowl_colors or reading.quantities:
        return Task.POUR.value
    return None


def _first_valid(candidates: list[str], valid: tuple[str, ...]) -> str:
    for candidate in candidates:
        if candidate in valid:
            return candidate
    return MISSING


def parse(sentence: str, task: str | None = None) -> dict[str, str]:
    """Recovers the tags a sentence states.

    Args:
        sentence: Any text; non-strings are read as the empty sentence.
        task: The task whose tags to report (e.g. the ground-truth task in evaluation). If None it is
            inferred from the action word, or failing that from a lid or a bowl.

    Returns:
        `{"task": <task>, <tag>: <value or MISSING>, ...}` with exactly the tags of the task: those of a
        failure (`schema.FAILURE_TAGS`, outcome "failed") where the sentence has an attempt verb or a
        failure clause ("tried to ... but dropped it"), else those of a success. "action" is
        the task named by the sentence's verb (possibly another task, or MISSING), not the `task` argument.
        If no task is given and none can be inferred, `{"task": MISSING, "action": MISSING}`.

    Raises:
        ValueError: Only if `task` is not None and not a `Task` value.
    """
    if task is not None:
        task_enum = _TASKS.get(task) if isinstance(task, str) else None
        if task_enum is None:
            raise ValueError(f"unknown task {task!r}; valid: {list(_TASKS)}")
    tokens = tokenize(sentence)
    reading = _read(tokens, spot(tokens))
    if task is None:
        guessed = reading.action or _guess_task(reading)
        if guessed is None:
            logger.debug("no task recognized in %r", sentence)
            return {"task": MISSING, Tag.ACTION.value: MISSING}
        task_enum = _TASKS[guessed]
    giver, receiver = _exchange_roles(reading) if task_enum is Task.EXCHANGE else (MISSING, MISSING)
    failed = reading.attempted or bool(reading.failures)
    phases = [f.split("|")[0] for f in reading.failures]
    results = [f.split("|")[1] for f in reading.failures]
    candidates: dict[str, list[str]] = {
        "agent": [m.value for m, _ in reading.agents],
        "agent1": [giver],
        "agent2": [receiver],
        "color": reading.colors,
        "color1": reading.colors,
        "object": reading.objects,
        "object1": reading.objects,
        "color2": reading.bowl_colors,
        "object2": reading.bowls,
        "direction": reading.locations,
        "quantity": reading.quantities,
        "outcome": [Outcome.FAILED.value],
        "failure": phases[:1],
        "result": results[:1],
    }
    out = {"task": task_enum.value, Tag.ACTION.value: reading.action or MISSING}
    for name, valid in _plan(task_enum, failed):
        out[name] = _first_valid(candidates[name], valid)
    return out
