"""The model card: model-index YAML from results.json, dataset link, figures, limitations, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml

from cards.model_card import main, render_model_card, write_model_card
from robodesc.constants import TRAIN_CONFIG_FILE
from robodesc.data.vocab import Vocabulary
from robodesc.models.captioner import CaptionerConfig, CaptionerModel
from robodesc.models.m2t import M2TConfig, M2TModel

VOCAB = Vocabulary.build(["the left robot took the red mug", "a jar lid was turned by the right robot"])
# Distinctive values: the card must carry exactly these, never retyped or rounded ones.
RESULTS = {
    "action": 98.765,
    "agent": 91.25,
    "direction": 77.5,
    "object": 66.125,
    "color": 55.0,
    "quantity": None,
    "object_color": 44.375,
    "all": 33.3125,
    "bleu1": 0.812345,
    "bleu4": 0.612345,
    "meteor": 0.412345,
    "rouge_l": 0.712345,
    "cider": 5.123456,
    "n_episodes": 17,
    "dataset": "robodesc_test",
    "strategy": "beam",
    "beam_size": 5,
    "model": "m2t (both, d=32)",
}


def _checkpoint(tmp_path: Path, model, dataset_repo: str = "local/robodesc") -> Path:
    root = tmp_path / "data" / "robodesc"
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "robodesc.json").write_text(json.dumps({"record_config": {"repo_id": dataset_repo}}))
    ckpt = tmp_path / "ckpt"
    model.save_pretrained(ckpt)
    train_config = {"dataset": {"root": str(root)}, "steps": 123, "batch_size": 8, "lr": 0.0005, "seed": 7}
    (ckpt / TRAIN_CONFIG_FILE).write_text(json.dumps({**train_config, "captions": "all", "epochs": 20}))
    return ckpt


@pytest.fixture
def m2t_checkpoint(tmp_path):
    torch.manual_seed(0)
    config = M2TConfig(
        modality="both", d_model=32, n_heads=4, d_ff=64, n_joint_steps=8, vocab_size=len(VOCAB)
    )
    return _checkpoint(tmp_path, M2TModel(config, VOCAB))


def _front_matter(text: str) -> dict:
    assert text.startswith("---\n")
    return yaml.safe_load(text.split("---\n", 2)[1])


def test_model_index_metrics_come_from_results_json(m2t_checkpoint, tmp_path):
    figure = tmp_path / "eval" / "figures" / "word_variance.png"
    results = {**RESULTS, "figures": {"word_variance": str(figure)}}
    text = str(render_model_card(m2t_checkpoint, results, repo_id="someone/robodesc-m2t"))
    meta = _front_matter(text)
    assert meta["license"] == "apache-2.0" and meta["library_name"] == "robodesc" and "m2t" in meta["tags"]
    (entry,) = meta["model-index"]
    assert entry["name"] == "robodesc-m2t"
    (result,) = entry["results"]
    assert result["task"]["type"] == "image-to-text"
    assert result["dataset"] == {"type": "local/robodesc", "name": "robodesc_test", "split": "test"}
    values = {m["type"]: m["value"] for m in result["metrics"]}
    expected = {
        f"tag_{k}": RESULTS[k]
        for k in ("action", "agent", "direction", "object", "color", "object_color", "all")
    }
    expected |= {k: RESULTS[k] for k in ("bleu1", "bleu4", "meteor", "rouge_l", "cider")}
    assert values == expected  # quantity (None: no Pour episode) is left out, not written as 0
    names = {m["type"]: m["name"] for m in result["metrics"]}
    assert names["tag_all"] == "All (%)" and names["cider"] == "CIDEr-D"
    # Body: architecture, data, metrics table, figures, limitations, license, citations.
    assert "Meshed-Memory Transformer baseline" in text and "| `n_memory` | `40` |" in text
    assert "| 98.77 | 91.25 | 77.50 | 66.12 | 55.00 | n/a | 44.38 | 33.31 |" in text
    assert "| 0.8123 | 0.6123 | 0.4123 | 0.7123 | 5.1235 |" in text
    assert "![word_variance](figures/word_variance.png)" in text
    assert "On robodesc_test (17 episodes, beam decoding, width\n5)" in text
    assert "**Simulation only.**" in text and "**Template language.**" in text
    assert "@mastersthesis{kalirathinam2021generating" in text and "@inproceedings{cornia2020meshed" in text
    assert 'from_pretrained("someone/robodesc-m2t")' in text
    assert "slots were filled" not in text  # the decoder alone wrote every word
    grounded = {**RESULTS, "decoding": {"open_slots": True}}
    text = str(render_model_card(m2t_checkpoint, grounded, repo_id="someone/robodesc-m2t"))
    assert "the value slots were filled by the role heads' answers" in " ".join(text.split())
    assert f"]({m2t_checkpoint.parent / 'data' / 'robodesc' / 'README.md'})" in text  # local dataset card
    assert "123 steps\nof 8 samples, peak learning rate 0.0005, seed 7" in text


def test_hub_dataset_is_linked_and_listed(tmp_path):
    torch.manual_seed(0)
    model = CaptionerModel(
        CaptionerConfig(hidden=16, embed_dim=8, n_joint_steps=4, vocab_size=len(VOCAB)), VOCAB
    )
    ckpt = _checkpoint(tmp_path, model, dataset_repo="someone/robodesc-data")
    text = str(
        render_model_card(
            ckpt, {k: v for k, v in RESULTS.items() if not k.startswith(("bleu", "meteor", "rouge", "cider"))}
        )
    )
    meta = _front_matter(text)
    assert meta["datasets"] == ["someone/robodesc-data"]
    assert "[someone/robodesc-data](https://huggingface.co/datasets/someone/robodesc-data)" in text
    metrics = meta["model-index"][0]["results"][0]["metrics"]
    assert [m["type"] for m in metrics][-1] == "tag_all" and not any(m["type"] == "bleu1" for m in metrics)
    assert (
        "thesis captioner" in text
        and "cornia2020meshed" not in text
        and "Caption metrics (pycocoevalcap" not in text
    )


def test_cli_writes_a_card_that_huggingface_hub_parses(m2t_checkpoint, tmp_path, capsys):
    from huggingface_hub import ModelCard

    results = tmp_path / "results.json"
    results.write_text(json.dumps(RESULTS))
    assert main([str(m2t_checkpoint), "--results", str(results)]) == 0
    path = Path(capsys.readouterr().out.strip())
    assert path == m2t_checkpoint / "README.md"
    card = ModelCard.load(path)
    parsed = {r.metric_type: r.metric_value for r in card.data.eval_results}
    assert parsed["tag_all"] == 33.3125 and parsed["cider"] == 5.123456 and "tag_quantity" not in parsed
    out = write_model_card(m2t_checkpoint, results, out=tmp_path / "card.md")
    assert out.read_text() == path.read_text()
    assert main([str(tmp_path / "nowhere"), "--results", str(results)]) == 2
    assert "does not exist" in capsys.readouterr().err
