from __future__ import annotations

import random
from collections import Counter

import pytest
from tag_examples import EXCHANGE, OPEN, PICK, POUR, POUR_THESIS, TWIST

import dataset_builder.language.templates as templates
from dataset_builder.language import (
    TASK_TAGS,
    Captions,
    Task,
    all_tag_sets,
    check_tags,
    generate,
    sample_tags,
    vocabulary,
)
from dataset_builder.language.templates import N_PARAPHRASES, structures, variants

TASKS = [t.value for t in Task]


def _all_sentences(tags: dict) -> set[str]:
    return {s for i in range(len(structures(tags["task"]))) for s in variants(tags, i)}


@pytest.mark.parametrize(
    ("tags", "sentence"),
    [
        (PICK, "The left robot took the red mug from the front of the table."),
        (EXCHANGE, "The blue mug was handed to the right robot."),
        (TWIST, "A jar lid was turned by the right robot."),
        (OPEN, "The left robot opened the saucepan lid and placed it at the right of the saucepan."),
        (
            POUR_THESIS,
            "The blue bottle was partially poured by the right robot into the small gray circular bowl "
            "at the top right of the table.",
        ),
        (
            POUR,
            "The left robot partially poured the red mug into the small orange circular bowl "
            "at the left of the table.",
        ),
    ],
)
def test_thesis_examples_are_producible(tags: dict, sentence: str) -> None:
    assert sentence in _all_sentences(tags)


@pytest.mark.parametrize(
    ("tags", "canonical"),
    [
        (PICK, "The left robot took the red mug from the front of the table."),
        (EXCHANGE, "The left robot handed the blue mug to the right robot."),
        (TWIST, "The right robot twisted the jar lid."),
        (OPEN, "The left robot opened the saucepan lid and placed it at the right of the saucepan."),
        (
            POUR,
            "The left robot partially poured the red mug into the small orange circular bowl "
            "at the left of the table.",
        ),
    ],
)
def test_canonical_is_fixed_and_seed_independent(tags: dict, canonical: str) -> None:
    assert {generate(tags, seed).canonical for seed in range(20)} == {canonical}


@pytest.mark.parametrize("task", TASKS)
def test_paraphrases_deterministic_and_distinct(task: str) -> None:
    rng = random.Random(7)
    for _ in range(30):
        tags = sample_tags(task, rng)
        seed = rng.randrange(10**6)
        first, second = generate(tags, seed), generate(dict(tags), seed)
        assert isinstance(first, Captions)
        assert first == second
        assert len(first.paraphrases) == N_PARAPHRASES
        assert len(set(first.sentences)) == N_PARAPHRASES + 1
        assert first.sentences[0] == first.canonical


@pytest.mark.parametrize("task", TASKS)
def test_seed_changes_paraphrases(task: str) -> None:
    tags = next(all_tag_sets(task))
    assert len({tuple(generate(tags, seed).paraphrases) for seed in range(10)}) > 5


@pytest.mark.parametrize("tags", [EXCHANGE, PICK, TWIST])
def test_paraphrases_use_different_structures(tags: dict) -> None:
    """The paraphrases take the structures in a seeded order, so 4 paraphrases use min(4, #structures)."""
    by_structure = [set(variants(tags, i)) for i in range(len(structures(tags["task"])))]
    for seed in range(10):
        used = {
            next(i for i, sents in enumerate(by_structure) if s in sents)
            for s in generate(tags, seed).paraphrases
        }
        assert len(used) == min(N_PARAPHRASES, len(by_structure))


def test_fallback_when_sampling_gives_up(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(templates, "_MAX_ATTEMPTS", 0)
    caps = generate(TWIST, 5)
    assert len(set(caps.sentences)) == N_PARAPHRASES + 1
    assert caps == generate(TWIST, 5)


def test_enum_members_are_accepted() -> None:
    tags = {**TWIST, "task": Task.TWIST}
    assert generate(tags, 0) == generate(TWIST, 0)


@pytest.mark.parametrize(
    ("tags", "needle"),
    [
        ({**PICK, "color": "purple"}, "purple"),
        ({**PICK, "direction": "under"}, "under"),
        ({**OPEN, "direction": "top left"}, "top left"),
        ({**TWIST, "object": "mug"}, "mug"),
        ({**PICK, "task": "juggle"}, "juggle"),
        ({k: v for k, v in PICK.items() if k != "agent"}, "agent"),
        ({**PICK, "quantity": "fully"}, "quantity"),
        ({**EXCHANGE, "agent2": "left robot"}, "different robots"),
    ],
)
def test_invalid_tags_raise_naming_the_problem(tags: dict, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        generate(tags, 0)


def test_tags_must_be_a_dict() -> None:
    with pytest.raises(ValueError, match="dict"):
        check_tags(["pick"])  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("task", "count"), [("pick", 540), ("exchange", 60), ("twist", 2), ("open", 4), ("pour", 25920)]
)
def test_all_tag_sets_counts(task: str, count: int) -> None:
    sets = list(all_tag_sets(task))
    assert len(sets) == count
    assert len({tuple(sorted(s.items())) for s in sets}) == count
    for tags in sets[:: max(1, count // 50)]:
        assert check_tags(tags) == tags


@pytest.mark.parametrize("task", TASKS)
def test_sample_tags_is_valid_reproducible_and_covers_values(task: str) -> None:
    draws = [sample_tags(task, random.Random(seed)) for seed in range(400)]
    assert draws == [sample_tags(task, random.Random(seed)) for seed in range(400)]
    for tags in draws:
        assert check_tags(tags) == tags
        assert list(tags) == ["task", *(t.value for t in TASK_TAGS[Task(task)])]
    for tag in TASK_TAGS[Task(task)]:
        seen = Counter(tags[tag.value] for tags in draws)
        expected = {tags[tag.value] for tags in all_tag_sets(task)}
        assert set(seen) == expected, tag
        # roughly uniform: no value drawn less than a third of its fair share
        assert min(seen.values()) > len(draws) / len(expected) / 3, (tag, seen)


def test_sample_tags_unknown_task() -> None:
    with pytest.raises(ValueError, match="pick"):
        sample_tags("juggle", random.Random(0))


def test_structures_per_task() -> None:
    assert {t: len(structures(t)) for t in TASKS} == {
        "pick": 5,
        "exchange": 6,
        "twist": 3,
        "open": 3,
        "pour": 5,
    }


def test_vocabulary_is_small_and_lower_case() -> None:
    words = vocabulary()
    assert 60 <= len(words) <= 90
    assert all(w.isalpha() and w.islower() for w in words)
    assert {"took", "handed", "twisted", "opened", "poured", "saucepan", "turquoise", "an"} <= words
    words.add("zebra")  # a copy: the module's vocabulary is not mutated
    assert "zebra" not in vocabulary()
