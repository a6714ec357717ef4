"""Evaluation: results.json / results.md / figures, tag-metric adapter, clear errors on bad checkpoints."""

from __future__ import annotations

import json
import shutil

import pytest

from robodesc.constants import CONFIG_FILE, TOKENIZER_FILE
from robodesc.data import DatasetConfig, EpisodeIndex
from robodesc.evaluate import CheckpointError, EvalConfig, evaluate, load_checkpoint, main
from robodesc.metrics import METRIC_KEYS, TAG_METRIC_KEYS, compute_tag_metrics

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TABLE_HEADER = "| Model | Action | Agent | Direction | Object | Color | Quantity | Object & Color | All |"


def test_results_json_has_tag_and_caption_metrics(evaluated):
    results, out = evaluated
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["all"] == results["all"]
    for key in TAG_METRIC_KEYS:
        assert key in on_disk
    assert on_disk["quantity"] is None  # no Pour episode: the metric does not apply
    for key in ("action", "agent", "direction", "object", "color", "object_color", "all"):
        assert 0.0 <= on_disk[key] <= 100.0
    for key in METRIC_KEYS:
        assert isinstance(on_disk[key], float) and on_disk[key] >= 0.0
    assert on_disk["n_episodes"] == 2 and on_disk["beam_size"] == 5
    # The trained default has role heads; their own answers' accuracy per tag key is reported.
    model, _ = load_checkpoint(results["checkpoint"])
    assert model.config.grounded and on_disk["decoding"] == {"open_slots": True}
    assert on_disk["tag_head"] is not None and set(on_disk["tag_head"]) <= {"action", "agent", "agent1",
                                                                            "agent2", "color", "object",
                                                                            "direction"}  # fmt: skip
    assert "action" in on_disk["tag_head"]
    assert all(0.0 <= v <= 100.0 for v in on_disk["tag_head"].values())


def test_predictions_agree_with_the_all_metric(evaluated):
    results, out = evaluated
    rows = [json.loads(line) for line in (out / "predictions.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(len(r["references"]) == 5 for r in rows)
    share = 100.0 * sum(all(r["correct"].values()) for r in rows) / len(rows)
    assert share == pytest.approx(results["all"])
    # per task: each task's "all" is the share of its own episodes right in every tag
    for task, metrics in results["per_task"].items():
        mine = [r for r in rows if r["tags"]["task"] == task]
        assert metrics["all"] == pytest.approx(
            100.0 * sum(all(r["correct"].values()) for r in mine) / len(mine)
        )
    assert sorted(results["per_task"]) == sorted({r["tags"]["task"] for r in rows})


def test_per_task_metrics_separate_the_tasks(example_tags):
    from robodesc.metrics import per_task_metrics

    tags = [example_tags["pick"], example_tags["twist"]]
    preds = [
        "the left robot took the blue mug from the front of the table",
        "the right robot twisted the jar lid",
    ]
    out = per_task_metrics(preds, tags)
    assert out["twist"]["all"] == 100.0 and out["pick"]["all"] == 0.0
    assert out["pick"]["color"] == 0.0 and out["pick"]["direction"] == 100.0 and out["twist"]["color"] is None


def test_markdown_table_and_figures(evaluated):
    results, out = evaluated
    md = (out / "results.md").read_text()
    assert TABLE_HEADER in md and "| BLEU-1 | BLEU-2 | BLEU-3 | BLEU-4 | METEOR | ROUGE-L | CIDEr-D |" in md
    assert f"{results['all']:.2f} |" in md
    figures = results["figures"]
    assert {"caption_metrics", "word_variance"} <= set(figures)
    assert sum(k.startswith("attention_") for k in figures) == 2  # one per example episode (both tasks)
    for path in figures.values():
        with open(path, "rb") as f:
            assert f.read(8) == PNG_MAGIC
    for ex in results["stochastic_forward"]:
        assert len(ex["words"]) == len(ex["var_prob"]) == len(ex["mean_prob"])
        assert all(0.0 <= p <= 1.0 for p in ex["mean_prob"]) and all(v >= 0.0 for v in ex["var_prob"])


def test_tag_metrics_of_the_true_sentences_are_perfect(recorded):
    index = EpisodeIndex.load(DatasetConfig(root=str(recorded.train)))
    for k in range(5):  # canonical sentence and each paraphrase state every tag
        scores = compute_tag_metrics([index.captions(i)[k] for i in range(len(index))], index.tags)
        assert scores["all"] == 100.0, (k, scores)
    wrong = compute_tag_metrics(["the robot did something"] * len(index), index.tags)
    assert wrong["all"] == 0.0


def test_foreign_checkpoints_are_refused_by_name(tmp_path, trained_checkpoint):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match=f"{tmp_path / 'empty'} is not a robodesc checkpoint"):
        load_checkpoint(tmp_path / "empty")
    foreign = tmp_path / "foreign"
    shutil.copytree(trained_checkpoint, foreign)
    (foreign / CONFIG_FILE).write_text(json.dumps({"architectures": ["BertModel"], "hidden_size": 768}))
    with pytest.raises(CheckpointError, match=f"{foreign} is not a robodesc checkpoint"):
        load_checkpoint(foreign)


def test_vocabulary_mismatch_is_refused(tmp_path, trained_checkpoint):
    broken = tmp_path / "broken"
    shutil.copytree(trained_checkpoint, broken)
    vocab = json.loads((broken / TOKENIZER_FILE).read_text())
    vocab["itos"] = vocab["itos"][:-2]
    (broken / TOKENIZER_FILE).write_text(json.dumps(vocab))
    with pytest.raises(CheckpointError, match=f"Vocabulary mismatch in checkpoint {broken}"):
        load_checkpoint(broken)


def test_training_output_dir_resolves_to_its_last_checkpoint(trained_checkpoint):
    model, train_config = load_checkpoint(trained_checkpoint.parent.parent)
    assert train_config["steps"] == 10 and model.config.hidden == 32


def test_cli_flags_and_bad_dataset(trained_checkpoint, recorded, tmp_path, caplog):
    out = tmp_path / "cli"
    rc = main(
        [
            f"--checkpoint={trained_checkpoint}",
            f"--dataset.root={recorded.test}",
            f"--output_dir={out}",
            "--caption_metrics=false",
            "--figures=false",
            "--strategy=greedy",
            "--progress=false",
        ]
    )
    plain = json.loads((out / "results.json").read_text())
    assert rc == 0 and plain["strategy"] == "greedy"
    assert plain["decoding"] == {"open_slots": True} and plain["off"] == []
    rc = main([f"--checkpoint={trained_checkpoint}", f"--dataset.root={recorded.test}", "--off=[heads]"])
    assert rc == 2 and "no decoding option ['heads']" in caplog.text
    rc = main(
        [f"--checkpoint={trained_checkpoint}", f"--dataset.root={tmp_path / 'nowhere'}", "--progress=false"]
    )
    assert rc == 2 and "nowhere" in caplog.text


@pytest.mark.slow  # a training loop
def test_control_only_model_has_no_attention_figure(tiny_config, tiny_model, recorded, tmp_path):
    from robodesc.train import train

    ckpt = train(tiny_config(tmp_path / "run", model=tiny_model(modality="control"), steps=2, eval_every=0))
    cfg = EvalConfig(
        checkpoint=str(ckpt.checkpoint),
        dataset=DatasetConfig(root=str(recorded.test)),
        output_dir=str(tmp_path / "eval"),
        caption_metrics=False,
        n_passes=5,
        progress=False,
    )
    results = evaluate(cfg)
    assert not any(k.startswith("attention_") for k in results["figures"])
    assert "word_variance" in results["figures"] and "bleu1" not in results
    assert "| captioner (control, H=32) |" in (tmp_path / "eval" / "results.md").read_text()


def test_error_heatmap_draws_errors_and_blanks(tmp_path, monkeypatch):
    from robodesc import figures

    drawn = {}
    real = figures.plt.Axes.imshow

    def spy(ax, data, **kw):
        drawn["data"] = data
        return real(ax, data, **kw)

    monkeypatch.setattr(figures.plt.Axes, "imshow", spy)
    rows = {"Lighting (10)": {"All": 80.0, "Object": None}, "Motion (10)": {"All": 100.0, "Object": 95.0}}
    path = figures.error_heatmap(rows, tmp_path / "e.png", "t")
    assert path.stat().st_size > 1000
    data = drawn["data"]
    assert data[0, 0] == 20.0 and data.mask[0, 1] and data[1, 1] == 5.0  # error = 100 - accuracy
