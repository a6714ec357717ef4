"""The word tables shared by the template engine (`templates.py`) and its inverse (`inverse.py`).

Every word a generated sentence can contain comes from a table below or from the literal text of a
structure in `templates.py`; the inverse engine builds its phrase lexicon from the same tables, so a synonym
added here is at once produced by the generator and understood by the parser. The first entry of each
tuple is the canonical choice (`Captions.canonical`).

Tables are keyed by the schema's plain string values (`schema.py`), never by new names.
"""

from __future__ import annotations

from .schema import Agent, Bowl, Color, FailurePhase, GraspObject, Lid, Location, Quantity, Result, Task

DETERMINERS: tuple[str, ...] = ("the", "a")
"""Determiners of the object noun phrase; "a" becomes "an" before a vowel when rendered."""

AGENT_SIDES: dict[str, str] = {Agent.LEFT.value: "left", Agent.RIGHT.value: "right"}
"""Agent value -> the side word that starts every phrase naming that robot."""

AGENT_NOUNS: tuple[str, ...] = ("robot", "machine", "arm", "robotic arm")
"""Nouns after the side word: "left robot", "left machine", "left arm", "left robotic arm"."""

ACTION_VERBS: dict[str, tuple[tuple[str, str], ...]] = {
    Task.PICK.value: (
        ("took", "taken"),
        ("picked up", "picked up"),
        ("grabbed", "grabbed"),
        ("lifted", "lifted"),
    ),
    Task.EXCHANGE.value: (("handed", "handed"), ("passed", "passed"), ("gave", "given")),
    Task.TWIST.value: (("twisted", "twisted"), ("turned", "turned"), ("rotated", "rotated")),
    Task.OPEN.value: (("opened", "opened"), ("removed", "removed")),
    Task.POUR.value: (("poured", "poured"), ("emptied", "emptied")),
}
"""Task -> (active past, passive participle) pairs. No form is shared between two tasks, so the verb alone
tells the task. Exchange verbs are *giving* verbs: the subject (active) or by-agent (passive) is the giver."""

ACTION_BASES: dict[str, tuple[str, ...]] = {
    Task.PICK.value: ("pick up", "take", "grab", "lift"),
    Task.EXCHANGE.value: ("hand", "pass", "give"),
    Task.TWIST.value: ("twist", "rotate"),  # not "turn": a step sentence says "a quarter turn"
    Task.OPEN.value: ("open", "remove"),
    Task.POUR.value: ("pour",),  # not "empty": a step sentence says "its empty gripper"
}
"""Task -> the base forms of its verbs, after an attempt verb ("tried to pick up"); none is another task's."""

ATTEMPT_VERBS: tuple[str, ...] = ("tried", "attempted")
"""Verbs that open a failed episode's sentence ("The left robot tried to ..."): their presence is the
outcome "failed"."""

_P, _X = FailurePhase, Result
FAILURE_TERMS: dict[tuple[str, str], tuple[str, ...]] = {
    (_P.GRASP.value, _X.IN_PLACE.value): (
        "missed it and it stayed in place",
        "failed to grasp it and it stayed in place",
    ),
    (_P.GRASP.value, _X.PUSHED.value): (
        "pushed it aside instead of grasping it",
        "missed it and pushed it aside",
    ),
    (_P.GRASP.value, _X.KNOCKED_OVER.value): ("knocked it over", "tipped it over"),
    (_P.CARRY.value, _X.DROPPED.value): ("dropped it", "let it fall onto the table"),
    (_P.CARRY.value, _X.ON_PAN.value): (
        "dropped it back onto the saucepan",
        "let it fall back onto the saucepan",
    ),
    (_P.HANDOVER.value, _X.DROPPED.value): ("dropped it during the handover", "it fell during the handover"),
    (_P.HANDOVER.value, _X.LOOSE.value): (
        "it was never grasped and lay loose in the other gripper",
        "it ended up loose in the other gripper",
    ),
    (_P.RELEASE.value, _X.ON_PAN.value): ("let go of it on the saucepan", "released it onto the saucepan"),
    (_P.TWIST.value, _X.IN_PLACE.value): ("turned it too little", "stopped turning it too soon"),
    (_P.POUR.value, _X.DROPPED.value): ("dropped it while pouring", "let it fall while pouring"),
    (_P.POUR.value, _X.SPILLED.value): ("spilled it beside the bowl", "spilled it next to the bowl"),
    (_P.POUR.value, _X.NOT_POURED.value): ("tilted it too little", "did not tilt it far enough"),
}
"""(failure phase, result) -> the clause after "but" that says what went wrong and what became of the
object. Each names its pair alone: the inverse engine reads both tags from it."""

RECEIVE_VERBS: tuple[str, ...] = ("received",)
"""Exchange verbs whose subject is the *receiver* ("The right robot received the mug from the left robot")."""

GIVER_CUES: tuple[str, ...] = ("from", "by")
"""Words right before "the <robot>" that mark the giver of an Exchange ("from the left robot")."""

RECEIVER_CUES: tuple[str, ...] = ("to",)
"""Words right before "the <robot>" that mark the receiver of an Exchange ("to the right robot")."""

COLOR_TERMS: dict[str, tuple[str, ...]] = {c.value: (c.value,) for c in Color}
"""Color value -> words. One word each; kept as a table so a synonym (e.g. "grey") is a one-line change."""

OBJECT_TERMS: dict[str, tuple[str, ...]] = {
    **{o.value: (o.value,) for o in GraspObject},
    Lid.JAR_LID.value: ("jar lid", "lid of the jar"),
    Lid.SAUCEPAN_LID.value: ("saucepan lid", "lid of the saucepan"),
}
"""Object value (grasp objects and lids) -> noun phrases without determiner."""

BOWL_NOUN = "bowl"
BOWL_SIZES: dict[str, tuple[str, ...]] = {"big": ("big", "large"), "small": ("small",)}
BOWL_SHAPES: dict[str, tuple[str, ...]] = {"circular": ("circular", "round"), "square": ("square",)}


def bowl_parts(bowl: str) -> tuple[str, str]:
    """Splits a bowl value into its size and shape keys.

    Args:
        bowl: A `Bowl` value such as "small circular bowl".

    Returns:
        `(size, shape)`, e.g. `("small", "circular")`; the rendered phrase is size, color2, shape, "bowl".
    """
    size, shape, _noun = bowl.split()
    return size, shape


BOWL_BY_PARTS: dict[tuple[str, str], str] = {bowl_parts(b.value): b.value for b in Bowl}
"""(size, shape) -> bowl value, the inverse of `bowl_parts`."""

LOCATION_TERMS: dict[str, tuple[str, ...]] = {
    Location.CENTER.value: ("center", "middle"),
    Location.FRONT.value: ("front",),
    Location.BACK.value: ("back",),
    Location.LEFT.value: ("left",),
    Location.RIGHT.value: ("right",),
    # Corners: "top" is the front (away from the robots), "bottom" the back; see schema.py.
    Location.TOP_LEFT.value: ("top left", "front left"),
    Location.TOP_RIGHT.value: ("top right", "front right"),
    Location.BOTTOM_LEFT.value: ("bottom left", "back left"),
    Location.BOTTOM_RIGHT.value: ("bottom right", "back right"),
}
"""Location value -> the words naming it inside a location frame."""

_CENTER_FRAMES = ("the {} of the table",)
_SIDE_FRAMES = ("the {} of the table", "the {} side of the table")
_CORNER_FRAMES = ("the {} of the table", "the {} corner of the table")
TABLE_FRAMES: dict[str, tuple[str, ...]] = {
    loc.value: (
        _CENTER_FRAMES if loc is Location.CENTER else _CORNER_FRAMES if " " in loc.value else _SIDE_FRAMES
    )
    for loc in Location
}
"""Location value -> frames of the table-location noun phrase ("the {} side of the table")."""

SAUCEPAN_FRAMES: tuple[str, ...] = (
    "at the {} of the saucepan",
    "to the {} of the saucepan",
    "on the {} side of the saucepan",
)
"""Frames of the Open direction: where the lid was put relative to the saucepan."""

PLACE_VERBS: tuple[str, ...] = ("placed", "put", "set")
"""Verbs of the Open sentence's second clause ("... and placed it at the right of the saucepan")."""

QUANTITY_TERMS: dict[str, tuple[str, ...]] = {
    Quantity.PARTIALLY.value: ("partially", "partly"),
    Quantity.FULLY.value: ("fully", "completely", "entirely"),
}
"""Quantity value -> adverbs."""


def location_cues() -> frozenset[str]:
    """Returns the words that directly follow a location term in some frame ("of", "side", "corner").

    The inverse engine prefers a location word followed by one of these, so a stray "left" elsewhere in a
    noisy sentence does not become the direction.
    """
    frames = [f for fs in TABLE_FRAMES.values() for f in fs] + list(SAUCEPAN_FRAMES)
    return frozenset(f.split("{}")[1].split()[0] for f in frames)


# Words of some tag values' phrasings ("the lid of the jar") that name nothing by themselves.
FUNCTION_WORDS = frozenset((*DETERMINERS, "an", "of", "to", "at", "into", "from", "in", "on", "by", "with"))


def content_words(value: str) -> set[str]:
    """`value_words` without function words: the words whose presence in a sentence names the value."""
    return value_words(value) - FUNCTION_WORDS


def value_words(value: str) -> set[str]:
    """Every word that may name tag `value` in a sentence: its own words and the tables' synonyms.

    Composite values are read part by part ("big circular bowl" -> big, large, circular, round, bowl).
    """
    words = set(value.split())
    for table in (QUANTITY_TERMS, OBJECT_TERMS, BOWL_SIZES, BOWL_SHAPES, LOCATION_TERMS, COLOR_TERMS):
        for part in (value, *value.split()):
            for term in table.get(part, ()):
                words.update(term.split())
    return words
