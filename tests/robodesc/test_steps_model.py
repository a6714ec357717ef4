"""The step segmenter (decoding, save/load, training and scoring on recorded data) and describe --steps."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from robodesc.models.steps import StepsConfig, StepSegmenter, templates
from robodesc.models.steps.modeling_steps import align, frame_labels, n_classes, template_of


def test_templates_cover_every_task_and_robot_once():
    ts = templates()
    assert len(ts) == 10 and len({(t.task, t.main) for t in ts}) == 10
    assert [t.offset for t in ts] == list(np.cumsum([0] + [len(t.steps) for t in ts[:-1]]))
    assert n_classes() == sum(len(t.steps) for t in ts)


def test_viterbi_recovers_the_steps_and_their_starts():
    t = template_of("pick", "right robot")
    starts, length = [0, 7, 12, 16, 25], 30
    labels = frame_labels(t, starts, length)
    assert list(labels[[0, 6, 7, 29]]) == [t.offset, t.offset, t.offset + 1, t.offset + 4]
    rng = np.random.default_rng(0)
    lp = np.log(
        np.full((length, n_classes()), 0.2 / n_classes()) + rng.uniform(0, 0.01, (length, n_classes()))
    )
    lp[np.arange(length), labels] = np.log(0.8)
    lp[9, labels[9]] = np.log(0.001)  # one noisy frame mid-step changes nothing
    seg = align(lp, t)
    assert seg.starts == starts and seg.template is t
    other = align(lp, template_of("pick", "left robot"))
    assert other.score < seg.score
    assert align(lp[:3], t) is None  # fewer frames than steps


def test_save_and_load_round_trip(tmp_path):
    torch.manual_seed(0)
    model = StepSegmenter(StepsConfig(hidden=8, layers=1))
    model.fit_normalization([torch.randn(20, 14), torch.randn(30, 14)])
    model.save_pretrained(tmp_path)
    back = StepSegmenter.from_pretrained(tmp_path)
    assert back.config == model.config and back.config.n_classes == n_classes()
    for (k, a), (_, b) in zip(model.state_dict().items(), back.state_dict().items(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=k)
    with pytest.raises(ValueError, match="Train it again"):
        StepSegmenter(StepsConfig(n_classes=3))
    with pytest.raises(ValueError, match="dropout"):
        StepsConfig(dropout=1.5)


def _json(out: str) -> dict:
    return json.loads(out[out.index("{") :])  # huggingface_hub prints a line when it loads weights


@pytest.mark.sim
@pytest.mark.slow
def test_train_and_evaluate_on_recorded_episodes(recorded, tmp_path, capsys):
    from robodesc.steps import main

    out = tmp_path / "steps"
    args = ["--train.root", str(recorded.train), "--val.root", str(recorded.train), "--output_dir", str(out)]
    assert main(["train", *args, "--epochs=25", "--model.hidden=32", "--lr=0.01"]) == 0
    trained = _json(capsys.readouterr().out)
    assert trained["episodes"] == 4 and trained["exact_sequence_accuracy"] >= 0.5  # 4 episodes, learnt
    assert (out / "model.safetensors").is_file() and json.loads((out / "results.json").read_text())[
        "split"
    ] == "val"
    assert main(["evaluate", "--checkpoint", str(out), "--dataset.root", str(recorded.test)]) == 0
    scores = _json(capsys.readouterr().out)
    assert scores["episodes"] == 2 and 0.0 <= scores["exact_sequence_accuracy"] <= 1.0
    assert set(scores["per_task_exact"]) == {"pick", "exchange"}
    assert main(["evaluate", "--checkpoint", str(tmp_path), "--dataset.root", str(recorded.test)]) == 2
    assert "not a folder written by" in capsys.readouterr().err
    assert main(["fit"]) == 2


@pytest.mark.sim
def test_describe_steps_prints_the_recorded_subtasks_with_times(recorded, capsys):
    from robodesc.data import DatasetConfig, EpisodeIndex
    from robodesc.describe import main

    assert main(["--steps=true", f"--dataset.root={recorded.test}", "--episode=1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    index = EpisodeIndex.load(DatasetConfig(root=str(recorded.test)))
    rows = index.subtasks(1)
    assert lines[0] == index.tasks[1] and len(rows) >= 5
    assert lines[2:] == [f"{t:7.2f} s  {text}" for t, text in rows]
    assert rows[0][0] == 0.0 and [t for t, _ in rows] == sorted({t for t, _ in rows})
    assert main(["--steps=true", f"--dataset.root={recorded.test}", "--episode=9"]) == 2
