from __future__ import annotations

import random

import pytest
from tag_examples import PICK, POUR

from dataset_builder.language import (
    MISSING,
    TASK_TAGS,
    Task,
    generate,
    parse,
    sample_tags,
    tag_values,
    vocabulary,
)
from dataset_builder.language.inverse import tokenize

TASKS = [t.value for t in Task]


def _assert_well_formed(out: dict, task: str | None) -> None:
    """Keys are exactly the task's tags; every value is admissible or MISSING."""
    if out["task"] == MISSING:
        assert task is None and out == {"task": MISSING, "action": MISSING}
        return
    t = Task(out["task"])
    assert task is None or t.value == task
    assert list(out) == ["task", *(tag.value for tag in TASK_TAGS[t])]
    assert out["action"] in (*TASKS, MISSING)
    for tag in TASK_TAGS[t][1:]:
        assert out[tag.value] in (*tag_values(t, tag), MISSING), (tag, out)


@pytest.mark.parametrize("task", [None, *TASKS])
def test_empty_and_garbage(task: str | None) -> None:
    for text in [
        "",
        "   ",
        "!!!",
        "qwerty zxcv 1234",
        "the the the",
        "of of of table",
        "\x00\n\t",
        "é ü ß 漢字",
    ]:
        out = parse(text, task)
        _assert_well_formed(out, task)
        assert all(v == MISSING for k, v in out.items() if k != "task"), (text, out)
    assert parse("") == {"task": MISSING, "action": MISSING}


@pytest.mark.parametrize("value", [None, 42, b"the left robot took the red mug", ["poured"]])
def test_non_string_input_is_the_empty_sentence(value: object) -> None:
    assert parse(value) == {"task": MISSING, "action": MISSING}  # type: ignore[arg-type]
    assert parse(value, "twist") == {"task": "twist", "action": MISSING, "agent": MISSING, "object": MISSING}  # type: ignore[arg-type]


def test_unknown_task_argument_raises() -> None:
    with pytest.raises(ValueError, match="pick"):
        parse("The left robot took the red mug.", "juggle")


@pytest.mark.parametrize("task", TASKS)
def test_every_prefix_parses(task: str) -> None:
    rng = random.Random(task)
    for _ in range(5):
        tags = sample_tags(task, rng)
        for sentence in generate(tags, rng.randrange(1000)).sentences:
            for cut in range(len(sentence) + 1):
                for given in (None, task):
                    _assert_well_formed(parse(sentence[:cut], given), given)
            assert parse(sentence, task) == tags


def test_truncated_pour_recovers_the_start() -> None:
    sentence = "The left robot partially poured the red mug into the sm"
    assert parse(sentence, "pour") == {
        **POUR,
        "color2": MISSING,
        "object2": MISSING,
        "direction": MISSING,
    }
    assert parse(sentence) == parse(sentence, "pour")
    # Colour and size of the bowl are recovered before the shape is spoken.
    assert (
        parse("The left robot partially poured the red mug into the small orange", "pour")["color2"]
        == "orange"
    )
    assert (
        parse("The left robot partially poured the red mug into the small orange", "pour")["object2"]
        == MISSING
    )


def test_truncated_pick_keeps_what_was_said() -> None:
    assert parse("The left robot took the red", "pick") == {**PICK, "object": MISSING, "direction": MISSING}
    assert parse("The left robot took the red mug from the front", "pick") == PICK
    assert parse("The left", "pick")["agent"] == MISSING


def test_repeated_words_case_and_punctuation() -> None:
    assert (
        parse(
            "The the left left robot robot took took the red red mug mug "
            "from from the front front of the table"
        )
        == PICK
    )
    assert parse("THE LEFT ROBOT TOOK THE RED MUG FROM THE FRONT OF THE TABLE!!!") == PICK
    assert parse("the left-robot took, the red mug; from the front of the table") == PICK
    assert (
        parse("The left robot took the red mug from the front of the table. The left robot took the") == PICK
    )


def test_unknown_words_are_ignored() -> None:
    noisy = "Um, so the left robot quickly took the shiny red mug from the very front of the wooden table."
    assert parse(noisy) == PICK


def test_stray_location_word_loses_to_a_cued_one() -> None:
    # "left" right before "robotic" is not an agent phrase; the cued "front ... of the table" still wins.
    assert (
        parse("The left robotic robot took the red mug from the front of the table")["direction"] == "front"
    )


@pytest.mark.parametrize(
    ("sentence", "giver", "receiver"),
    [
        ("The left robot handed the blue mug to the right robot.", "left robot", "right robot"),
        ("The blue mug was handed to the right robot.", "left robot", "right robot"),
        ("The blue mug was handed to the left machine.", "right robot", "left robot"),
        ("The blue mug was passed by the right arm.", "right robot", "left robot"),
        ("The right robot received the blue mug from the left robot.", "left robot", "right robot"),
        ("The left robot received the blue mug.", "right robot", "left robot"),
        ("The blue mug was given to the left robot by the right robot.", "right robot", "left robot"),
        ("It was the right robot that gave the blue mug to the left robot.", "right robot", "left robot"),
        ("The left robot handed the blue mug to the left robot.", "left robot", "left robot"),
        ("The blue mug was handed.", MISSING, MISSING),
    ],
)
def test_exchange_roles(sentence: str, giver: str, receiver: str) -> None:
    out = parse(sentence)
    assert out["task"] == "exchange"
    assert (out["agent1"], out["agent2"]) == (giver, receiver)
    assert (out["color"], out["object"]) == ("blue", "mug")


def test_action_comes_from_the_verb_not_the_task_argument() -> None:
    out = parse("The left robot took the jar lid.", "twist")
    assert out == {"task": "twist", "action": "pick", "agent": "left robot", "object": "jar lid"}
    assert parse("The right robot twisted the red mug.", "twist")["object"] == MISSING  # not a twist object
    assert parse("The left robot picked the red mug", "pick")["action"] == "pick"  # head of "picked up"


def test_inadmissible_values_are_missing() -> None:
    out = parse(
        "The left robot opened the saucepan lid and placed it at the top left of the saucepan.", "open"
    )
    assert out["direction"] == MISSING and out["agent"] == "left robot"
    out = parse(
        "The left robot partially poured the red mug into the small orange circular bowl at the left", "pick"
    )
    assert out["object"] == "mug" and out["color"] == "red" and out["direction"] == "left"


def test_task_inferred_without_action_word() -> None:
    assert parse("the left robot and the jar lid")["task"] == "twist"
    assert parse("the right robot and the lid of the saucepan")["task"] == "open"
    out = parse("the red mug ended up in the big blue square bowl")
    assert out["task"] == "pour" and out["action"] == MISSING and out["object2"] == "big square bowl"
    assert out["color1"] == "red" and out["color2"] == "blue"
    assert parse("the left robot and the red mug") == {"task": MISSING, "action": MISSING}


def test_random_word_soup_never_raises() -> None:
    rng = random.Random(0)
    words = sorted(vocabulary()) + ["banana", "robots", "lefty", "", "...", "42"]
    for _ in range(3000):
        text = " ".join(rng.choice(words) for _ in range(rng.randrange(0, 25)))
        given = rng.choice([None, *TASKS])
        _assert_well_formed(parse(text, given), given)


def test_tokenize() -> None:
    assert tokenize("The  LEFT-robot, took took!") == ["the", "left", "robot", "took"]
    assert tokenize(None) == []
