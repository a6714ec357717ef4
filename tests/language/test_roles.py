"""Roles and open sentences: every tag has one role; delexicalize + realize round-trips through parse."""

import itertools
import random

import pytest

from dataset_builder.language import TASK_TAGS, Task, all_tag_sets, generate, parse
from dataset_builder.language.roles import (
    ROLE_TAGS,
    Role,
    admissible,
    delexicalize,
    open_slot_tokens,
    realize,
    role_values,
    roles_of,
    tags_of,
)
from dataset_builder.language.schema import GraspObject, Lid


def test_every_tag_of_every_task_has_exactly_one_role():
    for task in Task:
        assert sorted(ROLE_TAGS[task].values()) == sorted(TASK_TAGS[task])


def test_held_object_is_one_role_over_every_task_with_the_schemas_values():
    assert set(role_values(Role.HELD_OBJECT)) == {o.value for o in GraspObject} | {lid.value for lid in Lid}
    # Exchange admits the glass and Pour the jar: what the schema admits, not what was recorded together
    assert "glass" in admissible("exchange", Role.HELD_OBJECT) and "jar" in admissible("pour", "held_object")
    assert admissible("twist", Role.HELD_OBJECT) == ("jar lid",)
    assert admissible("pick", Role.QUANTITY) == () and admissible("open", "direction") == ("left", "right")


def _sample(task, n, seed):
    sets = list(all_tag_sets(task))
    return random.Random(seed).sample(sets, min(n, len(sets)))


@pytest.mark.parametrize("task", [t.value for t in Task])
def test_open_sentences_round_trip_for_every_structure(task):
    for i, tags in enumerate(_sample(task, 15, 0)):
        for sentence in generate(tags, seed=i).sentences:
            opened = delexicalize(sentence, tags)
            words = set(opened.replace(".", " ").replace(",", " ").split())
            assert words & open_slot_tokens(), opened
            # no value word is left in the open sentence: realizing it with other tags names those
            other = _sample(task, 1, i + 1)[0]
            assert parse(realize(opened, other)) == other
            assert parse(realize(opened, tags)) == tags


def test_roles_and_tags_convert_both_ways():
    for task in Task:
        for tags in itertools.islice(all_tag_sets(task), 20):
            assert tags_of(task, roles_of(tags)) == tags


def test_realize_gives_a_grammatical_article_and_drops_unknown_slots():
    tags = {
        "task": "pick",
        "action": "pick",
        "agent": "left robot",
        "color": "orange",
        "object": "mug",
        "direction": "front",
    }
    assert realize("the <agent> robot took a <color> <object> from <loc>.", tags) == (
        "The left robot took an orange mug from the front of the table."
    )
    assert realize("the <agent> robot took the <object2> mug.", tags) == "The left robot took the mug."


def test_delexicalize_refuses_a_sentence_of_other_tags():
    tags = next(all_tag_sets("pick"))
    with pytest.raises(ValueError, match="no structure"):
        delexicalize("The left robot twisted the jar lid.", tags)
