"""Template engine: one English sentence per tag set, in several structures and with synonyms (thesis 4.1).

A structure is a format string whose `{slots}` are filled from the tag set through the word tables of
`lexicon.py`; every other word is literal. `Captions.canonical` is structure 0 with the first option of
every slot, so it depends only on the tags; the paraphrases draw structures and options from
`random.Random(seed)`. Example (Pour, canonical):

    The left robot partially poured the red mug into the small orange circular bowl at the left of the table.

Every structure names each tag of its task exactly once, except the Exchange structures that name only the
receiver: with two robots, the giver is the other one. `inverse.parse` recovers the tags of every sentence
produced here (tests/language/test_roundtrip.py checks every tag set, structure and synonym).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import random
import re
import string
from collections.abc import Iterator, Mapping

from . import lexicon
from .failure_structures import FAILURE_STRUCTURES
from .schema import Task, is_failure, tag_values, task_tags
from .tagsets import all_tag_sets, check_tags, failure_tag_sets

N_PARAPHRASES = 4
"""Paraphrases per tag set besides the canonical sentence (the thesis annotates 4 sentences per demo)."""

# Slots: {agent}/{agent1}/{agent2} robot phrases (agent1 gives, agent2 receives), {verb} active and
# {verb_pass} passive form of the task's action, {receive} an Exchange verb whose subject receives, {det}
# determiner, {color}/{object} (Pick, Exchange, Twist, Open) and {color1}/{object1} (Pour) the object,
# {bowl} "size color2 shape bowl", {loc} table location phrase, {dir} place relative to the saucepan,
# {place} placing verb, {quantity} adverb. Structures are lower case; rendering capitalizes.
STRUCTURES: dict[str, tuple[str, ...]] = {
    Task.PICK.value: (
        "the {agent} {verb} {det} {color} {object} from {loc}.",
        "{det} {color} {object} was {verb_pass} by the {agent} from {loc}.",
        "from {loc}, the {agent} {verb} {det} {color} {object}.",
        "{det} {color} {object} at {loc} was {verb_pass} by the {agent}.",
        "it was the {agent} that {verb} {det} {color} {object} from {loc}.",
    ),
    Task.EXCHANGE.value: (
        "the {agent1} {verb} {det} {color} {object} to the {agent2}.",
        "{det} {color} {object} was {verb_pass} to the {agent2} by the {agent1}.",
        "{det} {color} {object} was {verb_pass} to the {agent2}.",
        "the {agent2} {receive} {det} {color} {object} from the {agent1}.",
        "{det} {color} {object} was {verb_pass} by the {agent1} to the {agent2}.",
        "it was the {agent1} that {verb} {det} {color} {object} to the {agent2}.",
    ),
    Task.TWIST.value: (
        "the {agent} {verb} {det} {object}.",
        "{det} {object} was {verb_pass} by the {agent}.",
        "it was the {agent} that {verb} {det} {object}.",
    ),
    Task.OPEN.value: (
        "the {agent} {verb} {det} {object} and {place} it {dir}.",
        "{det} {object} was {verb_pass} by the {agent} and {place} {dir}.",
        "it was the {agent} that {verb} {det} {object} and {place} it {dir}.",
    ),
    Task.POUR.value: (
        "the {agent} {quantity} {verb} {det} {color1} {object1} into the {bowl} at {loc}.",
        "{det} {color1} {object1} was {quantity} {verb_pass} by the {agent} into the {bowl} at {loc}.",
        "the {agent} {verb} {det} {color1} {object1} {quantity} into the {bowl} at {loc}.",
        "into the {bowl} at {loc}, the {agent} {quantity} {verb} {det} {color1} {object1}.",
        "it was the {agent} that {quantity} {verb} {det} {color1} {object1} into the {bowl} at {loc}.",
    ),
}

_A_BEFORE_VOWEL = re.compile(r"\ba (?=[aeiou])")
_MAX_ATTEMPTS = 200


@dataclasses.dataclass(frozen=True)
class Captions:
    """The sentences describing one tag set.

    Attributes:
        canonical: Structure 0 with the first synonym of every slot; a function of the tags only.
        paraphrases: `N_PARAPHRASES` sentences, pairwise distinct and distinct from `canonical`,
            deterministic for (tags, seed).
    """

    canonical: str
    paraphrases: list[str]

    @property
    def sentences(self) -> list[str]:
        """The canonical sentence followed by the paraphrases."""
        return [self.canonical, *self.paraphrases]


def structures(task: str, failed: bool = False) -> tuple[str, ...]:
    """Returns the sentence structures (format strings) of a task; index 0 is the canonical one.

    Args:
        task: A `Task` value.
        failed: The structures of its failed episodes (`failure_structures.py`) instead.

    Raises:
        ValueError: If `task` is not a `Task` value.
    """
    return (FAILURE_STRUCTURES if failed else STRUCTURES)[Task(task).value]


def structures_of(tags: Mapping[str, str]) -> tuple[str, ...]:
    """The structures of a tag set: its task's, those of a failure where the tags say it failed."""
    return structures(tags["task"], failed=is_failure(tags))


@functools.cache
def slots(structure: str) -> tuple[str, ...]:
    """Returns the slot names of a structure, in order of appearance (each appears once)."""
    return tuple(name for _, name, _, _ in string.Formatter().parse(structure) if name)


# Slot -> the tag whose value it renders (the bowl reads two tags; the other slots depend on the task only).
_SLOT_TAG: dict[str, str] = {
    "agent": "agent",
    "agent1": "agent1",
    "agent2": "agent2",
    "color": "color",
    "color1": "color1",
    "object": "object",
    "object1": "object1",
    "loc": "direction",
    "dir": "direction",
    "quantity": "quantity",
}


def slot_options(tags: Mapping[str, str], slot: str) -> tuple[str, ...]:
    """Returns the phrases that may fill `slot` for a tag set, the canonical one first.

    Args:
        tags: A valid tag set (not re-checked here).
        slot: A slot name used by the task's structures.

    Returns:
        The options, as lower-case phrases.

    Raises:
        KeyError: If the slot is unknown or reads a tag the task does not have.
    """
    if slot == "bowl":
        key: str | tuple[str, str] | None = (tags["object2"], tags["color2"])
    elif slot == "fail":
        key = (tags["failure"], tags["result"])
    else:
        key = tags[_SLOT_TAG[slot]] if slot in _SLOT_TAG else None
    return _options(tags["task"], slot, key)


@functools.cache
def _options(task: str, slot: str, key: str | tuple[str, str] | None) -> tuple[str, ...]:
    match slot:
        case "agent" | "agent1" | "agent2":
            return tuple(f"{lexicon.AGENT_SIDES[key]} {noun}" for noun in lexicon.AGENT_NOUNS)
        case "verb":
            return tuple(active for active, _ in lexicon.ACTION_VERBS[task])
        case "verb_pass":
            return tuple(passive for _, passive in lexicon.ACTION_VERBS[task])
        case "receive":
            return lexicon.RECEIVE_VERBS
        case "try":
            return lexicon.ATTEMPT_VERBS
        case "base":
            return lexicon.ACTION_BASES[task]
        case "fail":
            return lexicon.FAILURE_TERMS[key]
        case "det":
            return lexicon.DETERMINERS
        case "color" | "color1":
            return lexicon.COLOR_TERMS[key]
        case "object" | "object1":
            return lexicon.OBJECT_TERMS[key]
        case "bowl":
            bowl, color = key
            size, shape = lexicon.bowl_parts(bowl)
            return tuple(
                f"{s} {c} {sh} {lexicon.BOWL_NOUN}"
                for s in lexicon.BOWL_SIZES[size]
                for c in lexicon.COLOR_TERMS[color]
                for sh in lexicon.BOWL_SHAPES[shape]
            )
        case "loc":
            return tuple(
                frame.format(term)
                for term in lexicon.LOCATION_TERMS[key]
                for frame in lexicon.TABLE_FRAMES[key]
            )
        case "dir":
            return tuple(
                frame.format(term)
                for frame in lexicon.SAUCEPAN_FRAMES
                for term in lexicon.LOCATION_TERMS[key]
            )
        case "place":
            return lexicon.PLACE_VERBS
        case "quantity":
            return lexicon.QUANTITY_TERMS[key]
    raise KeyError(f"unknown slot {slot!r}")


def _finish(text: str) -> str:
    text = _A_BEFORE_VOWEL.sub("an ", text)
    return text[0].upper() + text[1:]


def _render(tags: Mapping[str, str], structure: str, choices: Mapping[str, int]) -> str:
    filled = {slot: slot_options(tags, slot)[choices.get(slot, 0)] for slot in slots(structure)}
    return _finish(structure.format(**filled))


def render(tags: Mapping[str, str], structure: int = 0, choices: Mapping[str, int] | None = None) -> str:
    """Renders one sentence of a tag set.

    Args:
        tags: A valid tag set.
        structure: Index into `structures(tags["task"])`.
        choices: Slot name -> index into `slot_options(tags, slot)`; missing slots take option 0.

    Returns:
        The sentence, capitalized and ending with a period.

    Raises:
        ValueError: If the tags are invalid (see `check_tags`).
        IndexError: If `structure` or a choice is out of range.
    """
    tags = check_tags(tags)
    return _render(tags, structures_of(tags)[structure], choices or {})


def variants(tags: Mapping[str, str], structure: int) -> Iterator[str]:
    """Yields every sentence of one structure: the product of all slot options.

    Args:
        tags: A valid tag set.
        structure: Index into `structures(tags["task"])`.

    Yields:
        Sentences, the canonical choice first.

    Raises:
        ValueError: If the tags are invalid.
    """
    tags = check_tags(tags)
    template = structures_of(tags)[structure]
    names = slots(template)
    ranges = [range(len(slot_options(tags, name))) for name in names]
    for combo in itertools.product(*ranges):
        yield _render(tags, template, dict(zip(names, combo, strict=True)))


def generate(tags: Mapping[str, str], seed: int) -> Captions:
    """Generates the canonical sentence and `N_PARAPHRASES` paraphrases of a tag set.

    Args:
        tags: A tag set, e.g. `{"task": "twist", "action": "twist", "agent": "right robot",
            "object": "jar lid"}`.
        seed: Seed of the `random.Random` that picks the paraphrases' structures and synonyms.

    Returns:
        The captions; the paraphrases use the task's structures in a seed-dependent order.

    Raises:
        ValueError: Naming the bad tag or value if the tag set is invalid.
    """
    tags = check_tags(tags)
    templates = structures_of(tags)
    canonical = _render(tags, templates[0], {})
    rng = random.Random(seed)
    order = rng.sample(range(len(templates)), len(templates))
    seen = {canonical}
    paraphrases: list[str] = []
    for _ in range(_MAX_ATTEMPTS):
        if len(paraphrases) == N_PARAPHRASES:
            break
        template = templates[order[len(paraphrases) % len(order)]]
        choices = {slot: rng.randrange(len(slot_options(tags, slot))) for slot in slots(template)}
        sentence = _render(tags, template, choices)
        if sentence not in seen:
            seen.add(sentence)
            paraphrases.append(sentence)
    if len(paraphrases) < N_PARAPHRASES:
        # Practically unreachable (every task has > 100 sentences per tag set); keeps the contract exact.
        rest = sorted({s for i in range(len(templates)) for s in variants(tags, i)} - seen)
        rng.shuffle(rest)
        paraphrases.extend(rest[: N_PARAPHRASES - len(paraphrases)])
    if len(paraphrases) < N_PARAPHRASES:
        raise RuntimeError(f"tag set {tags} has fewer than {N_PARAPHRASES + 1} distinct sentences")
    return Captions(canonical=canonical, paraphrases=paraphrases)


def _one_tag_changes(task: str, failed: bool = False) -> Iterator[dict[str, str]]:
    """A base tag set and every set that differs from it in one tag: together they reach every option.

    Each slot phrase is built from independent per-tag word lists, so the union of the words over these
    sets equals the union over all tag sets (an Exchange with equal robots is fine here: options only).
    A failure's phase and result are read together (one clause): every pair of the task is reached.
    """
    base = next(failure_tag_sets(task) if failed else all_tag_sets(task))
    yield base
    if failed:
        yield from (
            t
            for t in failure_tag_sets(task)
            if all(t[k] == base[k] for k in base if k not in ("failure", "result"))
        )
    for tag in task_tags(task, failed):
        if tag.value in ("failure", "result"):
            continue
        for value in tag_values(task, tag):
            yield {**base, tag.value: value}


@functools.cache
def _vocabulary(failures: bool = False) -> frozenset[str]:
    words: set[str] = set()
    sets = [(STRUCTURES, False)] + ([(FAILURE_STRUCTURES, True)] if failures else [])
    for table, failed in sets:
        words |= _words(table, failed)
    return frozenset(words)


def _words(table: dict[str, tuple[str, ...]], failed: bool) -> set[str]:
    words: set[str] = set()
    for task, templates in table.items():
        names = {name for template in templates for name in slots(template)}
        for template in templates:
            words.update(re.findall(r"[a-z]+", re.sub(r"\{\w+\}", " ", template)))
        for tags in _one_tag_changes(task, failed):
            for name in names:
                for phrase in slot_options(tags, name):
                    words.update(phrase.split())
                    if name != "det" and phrase[0] in "aeiou" and "a" in lexicon.DETERMINERS:
                        words.add("an")  # "a" + vowel is rendered "an" (_finish)
    return words


def vocabulary(failures: bool = False) -> set[str]:
    """Returns every word (lower case) that some sentence of some structure can contain.

    Args:
        failures: Also the words of failed episodes' sentences (default: those of successes alone, the
            words of every recording without failures).
    """
    return set(_vocabulary(failures))
