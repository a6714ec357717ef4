"""parse(generate(tags)) == tags for every tag set of every task, every structure and every synonym.

Exchange, Twist and Open are enumerated exhaustively (every tag set x structure x slot-option product).
Pick and Pour have too many products for that (Pour alone has 25,920 tag sets), so every tag set x every
structure is rendered once with the slot options cycled in mixed radix, plus the full product for a few
tag sets; `test_every_option_is_used` checks that the cycling reaches every synonym.
"""

from __future__ import annotations

import itertools
import random
import re

import pytest

from dataset_builder.language import Task, all_tag_sets, parse, sample_tags, vocabulary
from dataset_builder.language.templates import render, slot_options, slots, structures, variants

EXHAUSTIVE = {Task.EXCHANGE.value, Task.TWIST.value, Task.OPEN.value}
TASKS = [t.value for t in Task]


def _cycled_choices(tags: dict, structure: str, k: int) -> dict[str, int]:
    """The k-th choice in mixed radix over the slot options (slot 0 turns fastest)."""
    choices = {}
    for name in slots(structure):
        n = len(slot_options(tags, name))
        choices[name] = k % n
        k //= n
    return choices


def _corpus(task: str) -> tuple[list[tuple[dict, str]], dict[tuple[int, str], set[int]], dict[str, int]]:
    """(tags, sentence) pairs of a task, the option indices used per (structure, slot), and per slot the
    largest number of options any tag set has."""
    pairs: list[tuple[dict, str]] = []
    used: dict[tuple[int, str], set[int]] = {}
    longest: dict[str, int] = {}
    templates = structures(task)
    for s, template in enumerate(templates):
        for k, tags in enumerate(all_tag_sets(task)):
            for name in slots(template):
                longest[name] = max(longest.get(name, 0), len(slot_options(tags, name)))
            if task in EXHAUSTIVE:
                pairs += [(tags, sentence) for sentence in variants(tags, s)]
                for name in slots(template):
                    used.setdefault((s, name), set()).update(range(len(slot_options(tags, name))))
            else:
                choices = _cycled_choices(tags, template, k)
                pairs.append((tags, render(tags, s, choices)))
                for name, index in choices.items():
                    used.setdefault((s, name), set()).add(index)
        if task not in EXHAUSTIVE:
            rng = random.Random(s)
            for _ in range(3):
                tags = sample_tags(task, rng)
                pairs += [(tags, sentence) for sentence in variants(tags, s)]
    return pairs, used, longest


@pytest.fixture(scope="module")
def corpus() -> dict[str, tuple]:
    return {task: _corpus(task) for task in TASKS}


@pytest.mark.parametrize("task", TASKS)
def test_roundtrip(task: str, corpus: dict) -> None:
    pairs, _, _ = corpus[task]
    failures = []
    for tags, sentence in pairs:
        for given in (task, None):
            got = parse(sentence, given)
            if got != tags:
                failures.append((sentence, given, got))
    assert not failures, f"{len(failures)} of {2 * len(pairs)} parses wrong, e.g. {failures[:3]}"
    assert len(pairs) >= len(list(all_tag_sets(task))) * len(structures(task))


@pytest.mark.parametrize("task", TASKS)
def test_every_option_is_used(task: str, corpus: dict) -> None:
    """Each slot option index of each structure occurs in the corpus, up to the longest option list."""
    _, used, longest = corpus[task]
    for s, template in enumerate(structures(task)):
        for name in slots(template):
            assert used[(s, name)] == set(range(longest[name])), (task, s, name)


def test_sentence_count(corpus: dict) -> None:
    total = sum(len(pairs) for pairs, _, _ in corpus.values())
    # Keep the property test meaningful (and fast): all combinations, a few hundred thousand at most.
    assert 100_000 < total < 400_000, total


def test_vocabulary_is_exactly_the_generated_words(corpus: dict) -> None:
    words = set()
    for pairs, _, _ in corpus.values():
        for _, sentence in pairs:
            words.update(re.findall(r"[a-z]+", sentence.lower()))
    assert words == vocabulary()


def test_generated_sentences_are_well_formed(corpus: dict) -> None:
    for pairs, _, _ in corpus.values():
        for _, sentence in itertools.islice(pairs, 0, None, 97):
            assert sentence[0].isupper() and sentence.endswith("."), sentence
            assert "  " not in sentence and " a o" not in sentence and " a a" not in sentence, sentence
