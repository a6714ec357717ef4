"""Model push to the local Hub stand-in, loading it back, failures that leave the checkpoint intact."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from huggingface_hub.errors import EntryNotFoundError
from safetensors.torch import load_file

from robodesc.constants import CHECKSUMS_FILE, CONFIG_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE, WEIGHTS_FILE
from robodesc.data import DatasetConfig
from robodesc.evaluate import EvalConfig, evaluate
from robodesc.hub import HubPushError, from_pretrained, main, push_model
from robodesc.models.captioner import CaptionerModel

REPO = "robodesc/test-model"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def results_json(evaluated) -> Path:
    """results.json (tag + caption metrics, figures) of the session's tiny trained checkpoint."""
    return evaluated[1] / "results.json"


def test_push_then_load_back(trained_checkpoint, results_json, fake_hub, tmp_path, file_hashes):
    before = file_hashes(trained_checkpoint)
    url = push_model(trained_checkpoint, REPO, results=results_json)
    assert url == f"{fake_hub.url}/{REPO}"
    assert file_hashes(trained_checkpoint) == before  # only read
    files = fake_hub.files(REPO)
    results = json.loads(results_json.read_text())
    figures = {f"figures/{Path(p).name}" for p in results["figures"].values()}
    uploaded = {p.relative_to(files).as_posix() for p in files.rglob("*") if p.is_file()}
    assert (
        uploaded
        == {
            CONFIG_FILE,
            WEIGHTS_FILE,
            TOKENIZER_FILE,
            CHECKSUMS_FILE,
            TRAIN_CONFIG_FILE,
            "results.json",
            "README.md",
        }
        | figures
    )
    for name in (CONFIG_FILE, WEIGHTS_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE):
        assert (files / name).read_bytes() == (trained_checkpoint / name).read_bytes(), name
    assert all((files / f).read_bytes()[:8] == PNG_MAGIC for f in figures)
    card = (files / "README.md").read_text()
    assert "model-index:" in card and f'from_pretrained("{REPO}")' in card
    assert f"value: {results['all']}" in card and f"value: {results['bleu1']}" in card

    model = from_pretrained(REPO)  # downloads from the hub, whatever the model type
    assert isinstance(model, CaptionerModel) and not model.training
    weights = load_file(trained_checkpoint / WEIGHTS_FILE)
    for k, v in model.state_dict().items():
        torch.testing.assert_close(v, weights[k], rtol=0, atol=0)
    local = CaptionerModel.from_pretrained(trained_checkpoint)
    assert model.vocab == local.vocab and model.config == local.config
    assert fake_hub.unhandled == []


def test_m2t_round_trips_through_the_hub(fake_hub, tmp_path):
    from robodesc.data.vocab import Vocabulary
    from robodesc.models.m2t import M2TConfig, M2TModel

    vocab = Vocabulary.build(["the left robot took the red mug"])
    torch.manual_seed(0)
    model = M2TModel(M2TConfig(d_model=32, n_heads=4, d_ff=64, vocab_size=len(vocab)), vocab)
    model.save_pretrained(tmp_path / "ckpt")
    push_model(tmp_path / "ckpt", REPO)  # no train_config.json, no results: still a valid card
    loaded = from_pretrained(REPO)
    assert isinstance(loaded, M2TModel) and loaded.config == model.config
    batch = {"image_regions": torch.rand(2, 50, 1280)}
    assert loaded.generate(batch, strategy="beam") == model.eval().generate(batch, strategy="beam")


def test_failed_commit_reports_and_leaves_the_checkpoint_intact(
    trained_checkpoint, results_json, fake_hub, no_backoff, capsys, file_hashes
):
    before = file_hashes(trained_checkpoint)
    fake_hub.fail["commit"] = 500
    rc = main(
        ["push", "--checkpoint", str(trained_checkpoint), "--repo-id", REPO, "--results", str(results_json)]
    )
    assert rc == 1
    err = capsys.readouterr().err
    assert f"model repo {REPO}" in err and "committing files" in err and "answered 500" in err
    assert "checkpoint is unchanged" in err
    assert file_hashes(trained_checkpoint) == before
    assert sum(r[1] == "commit" for r in fake_hub.requests) > 1  # retried before giving up
    with pytest.raises(EntryNotFoundError):  # the repo was created, but nothing was committed to it
        from_pretrained(REPO)


def test_unreachable_hub_fails_clearly(trained_checkpoint, fake_hub):
    fake_hub.stop()
    with pytest.raises(HubPushError, match=rf"{REPO} .* creating the repository .*ConnectError") as e:
        push_model(trained_checkpoint, REPO)
    assert not e.value.refused


def test_refusals_send_nothing(trained_checkpoint, fake_hub, monkeypatch, tmp_path, capsys):
    for repo_id in ("local/robodesc", "no-namespace", "bad//id"):
        with pytest.raises(HubPushError, match="repo id") as e:
            push_model(trained_checkpoint, repo_id)
        assert e.value.refused
    (tmp_path / "empty").mkdir()
    with pytest.raises(HubPushError, match="is not a robodesc checkpoint") as e:
        push_model(tmp_path / "empty", REPO)
    assert e.value.refused
    monkeypatch.delenv("HF_TOKEN")
    assert main(["push", "--checkpoint", str(trained_checkpoint), "--repo-id", REPO]) == 2
    assert "no Hugging Face token" in capsys.readouterr().err
    assert fake_hub.requests == []


@pytest.mark.slow  # a training loop
def test_training_and_evaluation_never_upload(tiny_config, fake_hub, recorded, tmp_path):
    from robodesc.train import train

    result = train(tiny_config(tmp_path / "run", steps=1, eval_every=0))
    evaluate(
        EvalConfig(
            checkpoint=str(result.checkpoint),
            dataset=DatasetConfig(root=str(recorded.test)),
            output_dir=str(tmp_path / "eval"),
            caption_metrics=False,
            figures=False,
            progress=False,
        )
    )
    assert fake_hub.requests == []
