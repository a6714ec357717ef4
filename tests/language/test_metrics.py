from __future__ import annotations

import random

import pytest
from tag_examples import EXCHANGE, OPEN, PICK, POUR_THESIS, TWIST

from dataset_builder.language import TagAccuracy, Task, generate, sample_tags, tag_correctness, tag_metrics

GROUND_TRUTH = [PICK, EXCHANGE, TWIST, OPEN, POUR_THESIS]
PREDICTIONS = [
    # all 5 tags right
    "The left robot took the red mug from the front of the table.",
    # wrong receiver (agent2): 1 of 2 agent comparisons wrong; object and color still right
    "The left robot handed the blue mug to the left robot.",
    # wrong agent; twist has no color/direction/quantity, so they are not counted
    "A jar lid was turned by the left robot.",
    # wrong direction
    "The left robot opened the saucepan lid and placed it at the left of the saucepan.",
    # wrong color2 (green instead of gray)
    "The blue bottle was partially poured by the right robot into the small green circular bowl "
    "at the top right of the table.",
]

# Hand count (comparisons per metric, correct ones):
# action    5 items,                              5 right  -> 100
# agent     pick 1 + exch 2 + twist 1 + open 1 + pour 1 = 6; wrong: exch agent2, twist -> 4/6
# direction pick, open, pour = 3; wrong: open     -> 2/3
# object    pick 1 + exch 1 + twist 1 + open 1 + pour 2 = 6, all right -> 100
# color     pick 1 + exch 1 + pour 2 = 4 (none for twist/open); wrong: pour color2 -> 3/4
# quantity  pour only = 1, right -> 100
# obj/color pick, exch, pour = 3 sentences; wrong: pour -> 2/3
# all       5 sentences; only pick fully right -> 1/5
EXPECTED = {
    "action": 100.0,
    "agent": 100.0 * 4 / 6,
    "direction": 100.0 * 2 / 3,
    "object": 100.0,
    "color": 75.0,
    "quantity": 100.0,
    "object_color": 100.0 * 2 / 3,
    "all": 20.0,
}
EXPECTED_COUNTS = {
    "action": 5,
    "agent": 6,
    "direction": 3,
    "object": 6,
    "color": 4,
    "quantity": 1,
    "object_color": 3,
    "all": 5,
}


def test_tag_metrics_hand_computed() -> None:
    result = tag_metrics(PREDICTIONS, GROUND_TRUTH)
    for metric, value in EXPECTED.items():
        assert result[metric] == pytest.approx(value), metric
    assert result["n"] == 5
    assert result["counts"] == EXPECTED_COUNTS
    assert result["correct"] == {
        "action": 5,
        "agent": 4,
        "direction": 2,
        "object": 6,
        "color": 3,
        "quantity": 1,
        "object_color": 2,
        "all": 1,
    }


def test_tag_correctness_per_item() -> None:
    assert tag_correctness(PREDICTIONS[1], EXCHANGE) == {
        "action": True,
        "agent1": True,
        "agent2": False,
        "color": True,
        "object": True,
    }
    assert tag_correctness(PREDICTIONS[4], POUR_THESIS)["color2"] is False
    assert sum(tag_correctness(PREDICTIONS[4], POUR_THESIS).values()) == 7


def test_not_applicable_metrics_are_none() -> None:
    result = tag_metrics(["The right robot twisted the jar lid.", "nonsense"], [TWIST, TWIST])
    assert result["color"] is None and result["quantity"] is None and result["direction"] is None
    assert result["object_color"] is None
    assert result["counts"]["color"] == 0
    assert result["agent"] == 50.0 and result["all"] == 50.0 and result["action"] == 50.0


def test_empty_input() -> None:
    result = tag_metrics([], [])
    assert result["n"] == 0
    assert all(result[m] is None for m in EXPECTED)


def test_prediction_parsed_with_ground_truth_task() -> None:
    # A pick sentence judged as a twist: wrong action, but agent and object are read for the twist tags.
    result = tag_metrics(["The right robot took the jar lid."], [TWIST])
    assert result["action"] == 0.0 and result["agent"] == 100.0 and result["object"] == 100.0


def test_length_mismatch_and_bad_ground_truth() -> None:
    with pytest.raises(ValueError, match="2 predictions"):
        tag_metrics(["a", "b"], [PICK])
    with pytest.raises(ValueError, match="purple"):
        tag_metrics(["a"], [{**PICK, "color": "purple"}])


def test_generated_sentences_score_100() -> None:
    rng = random.Random(1)
    truth = [sample_tags(t.value, rng) for t in Task for _ in range(20)]
    sentences = [s for tags in truth for s in generate(tags, 0).sentences]
    result = tag_metrics(sentences, [tags for tags in truth for _ in range(5)])
    assert all(result[m] == 100.0 for m in EXPECTED)


def test_tag_accuracy_interface() -> None:
    scorer = TagAccuracy()
    assert str(scorer) == "TagAll"
    gts = {f"ep{i}": tags for i, tags in enumerate(GROUND_TRUTH)}
    res = {f"ep{i}": [sentence] for i, sentence in enumerate(PREDICTIONS)}
    score, per_item = scorer.compute_score(gts, res)
    assert per_item == [1.0, 0.0, 0.0, 0.0, 0.0]
    assert score == pytest.approx(0.2)
    assert score * 100 == pytest.approx(tag_metrics(PREDICTIONS, GROUND_TRUTH)["all"])
    assert scorer.compute_score({"a": PICK}, {"a": []}) == (0.0, [0.0])


def test_tag_accuracy_errors() -> None:
    with pytest.raises(ValueError, match="ids differ"):
        TagAccuracy().compute_score({"a": PICK}, {"b": ["x"]})
    with pytest.raises(ValueError, match="no items"):
        TagAccuracy().compute_score({}, {})
