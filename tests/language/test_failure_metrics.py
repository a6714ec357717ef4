"""Tag metrics with failed episodes: Outcome and Failure appear, All needs them; else nothing changes."""

from __future__ import annotations

import pytest
from tag_examples import EXCHANGE, PICK

from dataset_builder.language import TagAccuracy, generate, tag_metrics

PICK_DROPPED = {**PICK, "outcome": "failed", "failure": "carry", "result": "dropped"}
EXCHANGE_HANDOVER = {**EXCHANGE, "outcome": "failed", "failure": "handover", "result": "dropped"}


def _say(tags: dict) -> str:
    return generate(tags, seed=0).canonical


def test_right_failure_sentences_score_100() -> None:
    truth = [PICK_DROPPED, EXCHANGE_HANDOVER, PICK]
    result = tag_metrics([_say(t) for t in truth], truth)
    assert result["outcome"] == 100.0 and result["failure"] == 100.0 and result["all"] == 100.0
    assert result["counts"]["outcome"] == 3  # every sentence, the success's outcome implicit
    assert result["counts"]["failure"] == 4  # phase and result of the two failures


def test_a_success_sentence_for_a_failure_is_wrong() -> None:
    result = tag_metrics([_say(PICK)], [PICK_DROPPED])
    assert result["outcome"] == 0.0 and result["failure"] == 0.0 and result["all"] == 0.0
    assert result["agent"] == 100.0  # the rest of the sentence is still right


def test_a_failure_sentence_for_a_success_is_wrong() -> None:
    result = tag_metrics([_say(PICK_DROPPED)], [PICK])
    assert result["outcome"] == 0.0 and result["all"] == 0.0
    assert result["failure"] is None  # no failure in the truth: no phase to compare
    assert TagAccuracy().compute_score({"a": PICK}, {"a": [_say(PICK_DROPPED)]})[0] == 0.0


def test_the_wrong_phase_counts_against_failure_and_all() -> None:
    said = _say({**EXCHANGE_HANDOVER, "failure": "carry"})
    result = tag_metrics([said], [EXCHANGE_HANDOVER])
    assert result["outcome"] == 100.0
    assert result["failure"] == pytest.approx(50.0)  # the phase wrong, the result (dropped) right
    assert result["all"] == 0.0


def test_without_failures_the_metrics_are_table_4_2s() -> None:
    result = tag_metrics([_say(PICK)], [PICK])
    assert "outcome" not in result and "failure" not in result
    assert set(result["counts"]) == {"action", "agent", "direction", "object", "color", "quantity",
                                     "object_color", "all"}  # fmt: skip
