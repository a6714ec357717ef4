"""Sentence structures of failed episodes (the template engine's `STRUCTURES` for tags with outcome "failed").

A failure sentence says what the robot tried, in the words of the task's success sentence, then what
went wrong and what became of the object, e.g. (Pick, canonical):

    The left robot tried to pick up the red mug from the front of the table but dropped it.

Slots beyond the success structures' (`templates.py`): {try} an attempt verb, {base} the base form of
the task's verb, {fail} the clause of the (failure phase, result) pair (`lexicon.FAILURE_TERMS`). Every
structure names each tag of the failure once (`schema.FAILURE_TAGS`; Exchange's giver and receiver both).
"""

from __future__ import annotations

from .schema import Task

FAILURE_STRUCTURES: dict[str, tuple[str, ...]] = {
    Task.PICK.value: (
        "the {agent} {try} to {base} {det} {color} {object} from {loc} but {fail}.",
        "from {loc}, the {agent} {try} to {base} {det} {color} {object} but {fail}.",
        "it was the {agent} that {try} to {base} {det} {color} {object} from {loc} but {fail}.",
    ),
    Task.EXCHANGE.value: (
        "the {agent1} {try} to {base} {det} {color} {object} to the {agent2} but {fail}.",
        "it was the {agent1} that {try} to {base} {det} {color} {object} to the {agent2} but {fail}.",
    ),
    Task.TWIST.value: (
        "the {agent} {try} to {base} {det} {object} but {fail}.",
        "it was the {agent} that {try} to {base} {det} {object} but {fail}.",
    ),
    Task.OPEN.value: (
        "the {agent} {try} to {base} {det} {object} but {fail}.",
        "it was the {agent} that {try} to {base} {det} {object} but {fail}.",
    ),
    Task.POUR.value: (
        "the {agent} {try} to {base} {det} {color1} {object1} into the {bowl} at {loc} but {fail}.",
        "into the {bowl} at {loc}, the {agent} {try} to {base} {det} {color1} {object1} but {fail}.",
    ),
}
