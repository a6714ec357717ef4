"""The demo's train -> evaluate -> model card stage, on the recorder-made test datasets."""

import json

import pytest
import yaml


@pytest.mark.slow  # a training loop
def test_demo_trains_evaluates_and_renders_the_model_card(recorded, tmp_path):
    from dataset_builder.record import RecordConfig
    from robodesc.demo import DemoConfig, train_and_evaluate

    rec = RecordConfig(tasks="pick,exchange", episodes=4, root=str(recorded.train))
    test = RecordConfig(tasks="pick,exchange", episodes=2, split="test", root=str(recorded.test))
    out = train_and_evaluate(DemoConfig(output_dir=str(tmp_path), train_steps=2), rec, test, tmp_path)
    results = json.loads((tmp_path / "eval" / "results.json").read_text())
    card = out["model_card"].read_text()
    assert card.startswith("---\n")
    meta = yaml.safe_load(card.split("---\n")[1])
    metrics = {m["type"]: m["value"] for m in meta["model-index"][0]["results"][0]["metrics"]}
    assert metrics["tag_all"] == results["all"] and metrics["tag_agent"] == results["agent"]
    assert (tmp_path / "model" / "checkpoints" / "last" / "model.safetensors").is_file()
