"""Failure sentences: parse(generate(tags)) == tags for every failure tag set, structure and synonym.

Twist and Open failures are enumerated exhaustively (every tag set x structure x slot-option product);
Pick and Exchange cycle the slot options in mixed radix over every tag set x structure (as
tests/language/test_roundtrip.py does for successes), Pour over every `POUR_STRIDE`-th tag set (90,720
of them), and `test_every_failure_option_is_used` checks that the cycling reaches every synonym.
Success sentences keep their words: no failure word is in them.
"""

from __future__ import annotations

import itertools
import re

import pytest

from dataset_builder.language import Task, all_tag_sets, parse, vocabulary
from dataset_builder.language.lexicon import FAILURE_TERMS
from dataset_builder.language.schema import FAILURE_MODES, FAILURE_TAGS, FailurePhase, Result, validate_tags
from dataset_builder.language.tagsets import check_tags, failure_tag_sets
from dataset_builder.language.templates import generate, render, slot_options, slots, structures, variants

EXHAUSTIVE = {Task.TWIST.value, Task.OPEN.value}
POUR_STRIDE = 5  # prime to the 7 failure modes of Pour: every mode, every tag value is reached
TASKS = [t.value for t in Task]


def _corpus(task: str) -> tuple[list[tuple[dict, str]], dict[tuple[int, str], set[int]], dict[str, int]]:
    """(tags, sentence) pairs, the option indices used per (structure, slot), the most options per slot."""
    pairs: list[tuple[dict, str]] = []
    used: dict[tuple[int, str], set[int]] = {}
    longest: dict[str, int] = {}
    stride = POUR_STRIDE if task == Task.POUR.value else 1
    for s, template in enumerate(structures(task, failed=True)):
        for k, tags in enumerate(itertools.islice(failure_tag_sets(task), s % stride, None, stride)):
            if task in EXHAUSTIVE:
                pairs += [(tags, sentence) for sentence in variants(tags, s)]
                continue
            choices, rest = {}, k
            for name in slots(template):
                n = len(slot_options(tags, name))
                longest[name] = max(longest.get(name, 0), n)
                choices[name], rest = rest % n, rest // n
                used.setdefault((s, name), set()).add(choices[name])
            pairs.append((tags, render(tags, s, choices)))
    return pairs, used, longest


@pytest.fixture(scope="module")
def corpus() -> dict[str, tuple]:
    return {task: _corpus(task) for task in TASKS}


@pytest.mark.parametrize("task", TASKS)
def test_failure_roundtrip(task: str, corpus: dict) -> None:
    pairs, _, _ = corpus[task]
    wrong = [(s, g, parse(s, g)) for tags, s in pairs for g in (task, None) if parse(s, g) != tags]
    assert not wrong, f"{len(wrong)} of {2 * len(pairs)} parses wrong, e.g. {wrong[:3]}"
    n_sets = sum(1 for _ in failure_tag_sets(task)) // (POUR_STRIDE if task == Task.POUR.value else 1)
    assert len(pairs) >= n_sets * len(structures(task, failed=True))


@pytest.mark.parametrize("task", sorted(set(TASKS) - EXHAUSTIVE))
def test_every_failure_option_is_used(task: str, corpus: dict) -> None:
    _, used, longest = corpus[task]
    for s, template in enumerate(structures(task, failed=True)):
        for name in slots(template):
            assert used[(s, name)] == set(range(longest[name])), (task, s, name)


def test_every_failure_mode_has_its_own_clause() -> None:
    modes = {(p.value, r.value) for m in FAILURE_MODES.values() for p, r in m}
    assert modes == set(FAILURE_TERMS)
    phrases = [t for terms in FAILURE_TERMS.values() for t in terms]
    assert len(phrases) == len(set(phrases))


def test_failure_modes_per_task() -> None:
    P, X = FailurePhase, Result
    fallen = ((P.GRASP, X.IN_PLACE), (P.GRASP, X.PUSHED), (P.GRASP, X.KNOCKED_OVER), (P.CARRY, X.DROPPED))
    assert FAILURE_MODES[Task.PICK] == fallen
    assert FAILURE_MODES[Task.EXCHANGE] == (*fallen, (P.HANDOVER, X.DROPPED), (P.HANDOVER, X.LOOSE))
    assert FAILURE_MODES[Task.TWIST] == ((P.GRASP, X.IN_PLACE), (P.TWIST, X.IN_PLACE))
    assert FAILURE_MODES[Task.OPEN] == (
        (P.GRASP, X.IN_PLACE), (P.CARRY, X.DROPPED), (P.CARRY, X.ON_PAN), (P.RELEASE, X.ON_PAN)
    )  # fmt: skip
    assert FAILURE_MODES[Task.POUR][4:] == ((P.POUR, X.DROPPED), (P.POUR, X.SPILLED), (P.POUR, X.NOT_POURED))
    assert list(FAILURE_MODES) == list(Task)


def test_the_issue_example_and_its_tags() -> None:
    tags = {
        "task": "pick", "action": "pick", "agent": "left robot", "color": "red", "object": "mug",
        "direction": "front", "outcome": "failed", "failure": "carry", "result": "dropped",
    }  # fmt: skip
    canonical = generate(tags, seed=0).canonical
    assert (
        canonical == "The left robot tried to pick up the red mug from the front of the table but dropped it."
    )
    assert parse(canonical) == tags


def test_success_sentences_have_no_failure_words() -> None:
    new = vocabulary(failures=True) - vocabulary()
    assert {"tried", "attempted", "but", "dropped", "spilled"} <= new
    for task in TASKS:
        tags = next(all_tag_sets(task))
        for sentence in generate(tags, seed=1).sentences:
            assert not set(re.findall(r"[a-z]+", sentence.lower())) & new, sentence
            assert "outcome" not in parse(sentence)


def test_failure_vocabulary_is_exactly_the_generated_words(corpus: dict) -> None:
    words = {w for pairs, _, _ in corpus.values() for _, s in pairs for w in re.findall(r"[a-z]+", s.lower())}
    assert words - vocabulary() == vocabulary(failures=True) - vocabulary()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"failure": "twist"}, "failure"),  # a phase Pick has not
        ({"result": "spilled"}, "result"),
        ({"failure": "grasp", "result": "dropped"}, "is not one of"),  # a pair Pick cannot show
        ({"quantity": "fully"}, "do not apply"),
    ],
)
def test_bad_failure_tags_are_named(change: dict, message: str) -> None:
    tags = {
        "task": "pick", "action": "pick", "agent": "left robot", "color": "red", "object": "mug",
        "direction": "front", "outcome": "failed", "failure": "carry", "result": "dropped",
    } | change  # fmt: skip
    for check in (validate_tags, check_tags):
        with pytest.raises(ValueError, match=message):
            check(tags)


def test_failure_tags_drop_what_only_a_success_measures() -> None:
    assert "quantity" not in {t.value for t in FAILURE_TAGS[Task.POUR]}
    assert "direction" not in {t.value for t in FAILURE_TAGS[Task.OPEN]}
    assert "direction" in {t.value for t in FAILURE_TAGS[Task.PICK]}
