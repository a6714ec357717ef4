"""Training: smoke runs per modality, checkpoints, bitwise resume, config checks, CLI and accelerate."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from robodesc.constants import CONFIG_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE, WEIGHTS_FILE
from robodesc.data import DatasetConfig, Vocabulary
from robodesc.models.captioner import CaptionerModel
from robodesc.train import TrainConfig, get_lr, main, train


def _weights(folder: Path) -> dict[str, torch.Tensor]:
    return load_file(folder / WEIGHTS_FILE)


def _assert_same_tensors(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=lambda m, k=k: f"{k}: {m}")


@pytest.mark.slow  # a training loop
def test_train_writes_loadable_checkpoints(tiny_config, tiny_model, tmp_path):
    result = train(tiny_config(tmp_path / "run"))
    assert result.step == 4 and math.isfinite(result.train_loss)
    ckpt = result.checkpoint
    assert ckpt == tmp_path / "run" / "checkpoints" / "000004"
    assert (tmp_path / "run" / "checkpoints" / "last").resolve() == ckpt
    for name in (CONFIG_FILE, WEIGHTS_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE):
        assert (ckpt / name).is_file(), name
    model = CaptionerModel.from_pretrained(ckpt)
    _assert_same_tensors(dict(model.state_dict()), _weights(ckpt))
    assert len(model.vocab) == model.config.vocab_size
    assert "robot" in model.vocab and model.config.hidden == tiny_model().hidden
    # Periodic validation with the tag metric (every 2 steps).
    assert [h["step"] for h in result.history] == [2, 4]
    assert 0.0 <= result.val["all"] <= 100.0 and math.isfinite(result.val["val_loss"])
    saved = json.loads((ckpt / TRAIN_CONFIG_FILE).read_text())
    assert saved["model"]["vocab_size"] == len(model.vocab) and saved["steps"] == 4
    # The joint statistics are the training episodes' (fitted once, never trained).
    from robodesc.data import EpisodeIndex
    from robodesc.data.episodes import resample_joints

    index = EpisodeIndex.load(DatasetConfig(root=str(tiny_config(tmp_path / "x").dataset.root)))
    traces = torch.stack(
        [resample_joints(index.joints(i), model.config.n_joint_steps) for i in range(len(index))]
    )
    norm = model.model.joint_encoder.norm  # joints first, then the grounded model's Cartesian part
    torch.testing.assert_close(norm.mean[:, :14], traces.mean(0))
    # The event geometry's statistics too; the role heads' classes are the schema's, not the data's.
    from robodesc.data.grounding import Grounding

    geometry = Grounding.load(index, progress=False).geometry
    torch.testing.assert_close(model.model.roles.geometry_mean, geometry.mean(0))
    assert model.model.roles.heads["held_object"].out_features == 7  # 5 objects + 2 lids, for every task


@pytest.mark.parametrize(
    ("modality", "backbone"),
    [("control", "efficientnet_lite0"), ("image", "efficientnet_lite0"), ("both", "cnn")],
)
@pytest.mark.slow  # a training loop
def test_every_modality_trains(tiny_config, tiny_model, tmp_path, modality, backbone):
    model = tiny_model(modality=modality, backbone=backbone)
    result = train(tiny_config(tmp_path / "run", model=model, steps=2, eval_every=0))
    loaded = CaptionerModel.from_pretrained(result.checkpoint)
    assert loaded.config.modality == modality and loaded.config.backbone == backbone
    assert math.isfinite(result.train_loss)


@pytest.mark.slow  # a training loop
def test_resume_gives_the_same_weights_as_an_uninterrupted_run(tiny_config, tmp_path):
    # 20 samples / batch 4 = 5 steps per epoch: the resumed half crosses an epoch boundary.
    straight = train(tiny_config(tmp_path / "a", steps=8, save_every=4, eval_every=4))
    # Simulate a crash right after the step-4 checkpoint: drop the later one and point `last` back.
    crashed = tmp_path / "b"
    shutil.copytree(tmp_path / "a", crashed, symlinks=True)
    shutil.rmtree(crashed / "checkpoints" / "000008")
    (crashed / "checkpoints" / "last").unlink()
    (crashed / "checkpoints" / "last").symlink_to("000004")
    resumed = train(tiny_config(crashed, steps=8, save_every=4, eval_every=4, resume=True))
    assert resumed.step == 8
    _assert_same_tensors(_weights(straight.checkpoint), _weights(resumed.checkpoint))
    _assert_same_tensors(
        load_file(straight.checkpoint / "training_state" / "optimizer.safetensors"),
        load_file(resumed.checkpoint / "training_state" / "optimizer.safetensors"),
    )
    # And an interrupted run that is extended (constant lr, so the schedule does not depend on `steps`).
    const = {"lr_schedule": "constant", "warmup_steps": 0, "eval_every": 0}
    full = train(tiny_config(tmp_path / "c", steps=6, **const))
    train(tiny_config(tmp_path / "d", steps=3, **const))
    extended = train(tiny_config(tmp_path / "d", steps=6, resume=True, **const))
    _assert_same_tensors(_weights(full.checkpoint), _weights(extended.checkpoint))


@pytest.mark.slow  # a training loop
def test_resume_is_refused_when_it_cannot_match(tiny_config, tiny_model, recorded, tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(tiny_config(tmp_path / "fresh", resume=True))
    train(tiny_config(tmp_path / "run", steps=2, eval_every=0))
    with pytest.raises(FileExistsError, match="--resume=true"):
        train(tiny_config(tmp_path / "run", steps=2))
    other_data = DatasetConfig(root=str(recorded.test))
    with pytest.raises(ValueError, match="Vocabulary mismatch"):
        train(tiny_config(tmp_path / "run", steps=4, dataset=other_data, val_dataset=None, resume=True))
    wider = tiny_model(hidden=48)
    with pytest.raises(ValueError, match="model config differs.*hidden"):
        train(tiny_config(tmp_path / "run", steps=4, model=wider, resume=True))


def test_bad_dataset_is_named(tmp_path):
    from robodesc.data import DatasetFormatError

    cfg = TrainConfig(dataset=DatasetConfig(root=str(tmp_path / "nowhere")), output_dir=str(tmp_path / "run"))
    with pytest.raises(DatasetFormatError, match="nowhere"):
        train(cfg)


def test_config_checks_name_the_field(tmp_path):
    data = DatasetConfig(root=str(tmp_path))
    for field, value in (("batch_size", 0), ("lr_schedule", "linear"), ("val_fraction", 1.5), ("steps", 0)):
        with pytest.raises(ValueError, match=field):
            TrainConfig(dataset=data, **{field: value})


def test_lr_schedule(tmp_path):
    cfg = TrainConfig(dataset=DatasetConfig(root=str(tmp_path)), lr=1e-3, min_lr=1e-5, warmup_steps=10)
    assert get_lr(0, cfg, 100) == pytest.approx(1e-4) and get_lr(9, cfg, 100) == pytest.approx(1e-3)
    assert get_lr(10, cfg, 100) == pytest.approx(1e-3) and get_lr(100, cfg, 100) == pytest.approx(1e-5)
    assert 1e-5 < get_lr(55, cfg, 100) < 1e-3


@pytest.mark.slow  # a training loop
def test_cli_flags(recorded, tmp_path):
    out = tmp_path / "cli"
    rc = main(
        [
            f"--dataset.root={recorded.train}",
            f"--output_dir={out}",
            "--steps=2",
            "--batch_size=4",
            "--model.hidden=16",
            "--model.embed_dim=8",
            "--model.n_joint_steps=8",
            "--model.modality=control",
            "--eval_every=0",
            "--progress=false",
        ]
    )
    assert rc == 0
    saved = json.loads((out / TRAIN_CONFIG_FILE).read_text())
    assert saved["model"]["hidden"] == 16 and saved["model"]["modality"] == "control"
    assert (
        Vocabulary.load(out / "checkpoints" / "last" / TOKENIZER_FILE)
        == CaptionerModel.from_pretrained(out / "checkpoints" / "last").vocab
    )


@pytest.mark.slow
def test_accelerate_launch_two_cpu_processes(recorded, tmp_path):
    out = tmp_path / "ddp"
    accelerate = Path(sys.executable).with_name("accelerate")
    cmd = [
        # `--cpu` alone would start one process (accelerate needs mpirun for several CPU processes);
        # --multi_gpu starts 2 torchrun-style processes, which --device=cpu keeps on the CPU (gloo).
        str(accelerate),
        "launch",
        "--multi_gpu",
        "--num_processes",
        "2",
        "--num_machines",
        "1",
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        "-m",
        "robodesc.train",
        "--device=cpu",
        f"--dataset.root={recorded.train}",
        f"--val_dataset.root={recorded.test}",
        f"--output_dir={out}",
        "--steps=3",
        "--batch_size=2",
        "--model.hidden=16",
        "--model.embed_dim=8",
        "--model.n_joint_steps=8",
        "--eval_every=3",
        "--save_every=3",
        "--progress=false",
    ]
    # the processes import the code under test, wherever the installed package points
    repo = Path(__file__).resolve().parents[2]
    path = os.pathsep.join(filter(None, [str(repo), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": path}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    ckpt = out / "checkpoints" / "000003"
    state = ckpt / "training_state"
    assert (state / "rng_state_0.safetensors").is_file() and (state / "rng_state_1.safetensors").is_file()
    rng = [load_file(state / f"rng_state_{r}.safetensors")["torch"] for r in range(2)]
    assert not torch.equal(rng[0], rng[1])  # each process has its own dropout stream
    model = CaptionerModel.from_pretrained(ckpt)
    assert model.config.hidden == 16
    assert "3 steps of 2 x 2" in proc.stderr  # per-process batch 2, two processes
