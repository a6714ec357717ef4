"""The recorded dataset is consumable unchanged by lerobot's own training script with a stock policy (ACT)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_lerobot_train_runs_act_on_a_recorded_dataset(pick_exchange_recording, tmp_path):
    _, root, _ = pick_exchange_recording
    out = tmp_path / "act"
    cmd = [
        sys.executable,
        "-m",
        "lerobot.scripts.lerobot_train",
        "--dataset.repo_id=local/robodesc",
        f"--dataset.root={root}",
        "--policy.type=act",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null",  # no torchvision download offline
        "--policy.chunk_size=8",
        "--policy.n_action_steps=8",
        "--policy.dim_model=64",
        "--policy.dim_feedforward=128",
        "--policy.n_encoder_layers=1",
        "--policy.n_decoder_layers=1",
        "--steps=2",
        "--batch_size=2",
        "--num_workers=0",
        "--save_freq=2",
        "--log_freq=1",
        f"--output_dir={out}",
        "--wandb.enable=false",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-3000:]
    assert "step:2" in log and "loss:" in log
    model_dir = out / "checkpoints" / "last" / "pretrained_model"
    assert (model_dir / "model.safetensors").is_file()
    cfg = json.loads((model_dir / "config.json").read_text())
    assert cfg["type"] == "act"
    # The policy saw our features under their dataset names.
    assert "observation.images.front" in cfg["input_features"]
    assert cfg["output_features"]["action"]["shape"] == [14]
    assert Path(root, "meta", "info.json").is_file()  # the dataset itself is untouched
