"""Failures named: the metrics of failed and successful episodes apart, and ``study failures``' table."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tag_examples import EXCHANGE, PICK

from dataset_builder.language import generate
from robodesc import study_failures
from robodesc.metrics import per_outcome_metrics
from robodesc.study import main
from robodesc.study_report import results_section

DROPPED = {**PICK, "outcome": "failed", "failure": "carry", "result": "dropped"}
MISSED = dict(PICK) | {"outcome": "failed", "failure": "grasp", "result": "in place"}
LOOSE = {**EXCHANGE, "outcome": "failed", "failure": "handover", "result": "loose in the gripper"}


def _say(tags: dict) -> str:
    return generate(tags, seed=0).canonical


def test_failed_and_successful_episodes_are_scored_apart():
    truth = [PICK, EXCHANGE, DROPPED, MISSED, LOOSE]
    # right, right; a drop called a grasp miss; a grasp miss right; a failed handover called a success
    said = [_say(PICK), _say(EXCHANGE), _say(MISSED), _say(MISSED), _say(EXCHANGE)]
    scores = per_outcome_metrics(said, [json.dumps(t) for t in truth])
    assert scores["success"]["n"] == 2 and scores["failed"]["n"] == 3
    assert scores["success"]["all"] == 100.0 and scores["success"]["outcome"] == 100.0
    assert scores["failed"]["outcome"] == pytest.approx(200 / 3)
    assert scores["failed"]["all"] == pytest.approx(100 / 3)
    assert scores["failed"]["per_phase"] == {"carry": 0.0, "grasp": 100.0, "handover": 0.0}
    assert scores["failed"]["phase_counts"] == {"carry": 1, "grasp": 1, "handover": 1}
    # a success said to have failed is an outcome error of the successful episodes
    wrong = per_outcome_metrics([_say(DROPPED), _say(MISSED)], [PICK, MISSED])
    assert wrong["success"]["outcome"] == 0.0 and wrong["success"]["all"] == 0.0
    assert per_outcome_metrics([_say(PICK)], [PICK]) == {}  # no failure: nothing to split


def _comparison(path: Path, checkpoints: list[str], train: str) -> str:
    seeds = {str(k): {"checkpoint": c} for k, c in enumerate(checkpoints)}
    table = {
        "best": "ours_both",
        "train": train,
        "n_train_episodes": 7,
        "rows": {"ours_both": {"seeds": seeds}},
    }
    path.write_text(json.dumps(table))
    return str(path)


def test_the_failure_table_has_each_model_on_failed_and_successful_episodes(monkeypatch, tmp_path):
    truth = [PICK, EXCHANGE, DROPPED, MISSED]
    answers = {  # what each checkpoint says of the four episodes
        "fail0": [_say(t) for t in truth],
        "fail1": [_say(PICK), _say(EXCHANGE), _say(MISSED), _say(MISSED)],
        "plain0": [_say(PICK), _say(EXCHANGE), _say(PICK), _say(PICK)],
    }

    def fake_evaluate(cfg):
        said = answers[cfg.checkpoint]
        overall = per_outcome_metrics(said, truth)
        return {
            "all": 100.0 * sum(s == _say(t) for s, t in zip(said, truth, strict=True)) / 4,
            "per_outcome": overall,
        }

    monkeypatch.setattr("robodesc.evaluate.evaluate", fake_evaluate)
    with_failures = _comparison(tmp_path / "f.json", ["fail0", "fail1"], "train_failures")
    plain = _comparison(tmp_path / "p.json", ["plain0"], "train")
    out = tmp_path / "study"
    args = ["failures", f"--checkpoint={with_failures}", f"--baseline={plain}", f"--set.root={tmp_path}",
            f"--output_dir={out}", "--progress=false"]  # fmt: skip
    assert main(args) == 0
    table = json.loads((out / "failures.json").read_text())
    assert table["n_episodes"] == {"failed": 2, "success": 2}
    ours, base = table["rows"]["with_failures"], table["rows"]["success_only"]
    assert ours["failed"]["all"] == [75.0, 25.0] and ours["per_phase"]["carry"] == [50.0, 50.0]
    assert ours["success"]["all"] == [100.0, 0.0] and ours["train"] == "train_failures (7)"
    assert base["failed"]["outcome"] == [0.0, 0.0] and base["success"]["all"] == [100.0, 0.0]
    md = (out / "failures.md").read_text()
    assert (
        "2 failed and 2 successful episodes" in md and "| Ours, trained on successes | train (7) | 1 |" in md
    )
    assert "carry (1)" in md and "--baseline=" in md
    assert "Failures named" in results_section(out)


def test_a_set_without_failures_is_refused(monkeypatch, tmp_path, caplog):
    monkeypatch.setattr("robodesc.evaluate.evaluate", lambda cfg: {"all": 100.0, "per_outcome": {}})
    args = ["failures", "--checkpoint=ckpt", f"--set.root={tmp_path}", f"--output_dir={tmp_path / 'o'}"]
    assert main(args) == 2
    assert "holds no failed episode" in caplog.text and not (tmp_path / "o" / "failures.json").exists()
    with pytest.raises(ValueError, match="eval_episodes"):
        study_failures.FailureStudyConfig(checkpoint="c", set=None, eval_episodes=0)
