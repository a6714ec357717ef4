"""robodesc.refit_probe: probes for a checkpoint trained without them, trained weights unchanged."""

import dataclasses
import json
import shutil

import torch

from robodesc.constants import TRAIN_CONFIG_FILE
from robodesc.models.captioner import CaptionerModel
from robodesc.refit_probe import main


def test_a_checkpoint_without_probes_gets_them_and_keeps_its_weights(trained_checkpoint, recorded, tmp_path):
    trained = CaptionerModel.from_pretrained(trained_checkpoint)
    old = CaptionerModel(dataclasses.replace(trained.config, trace_probe=False), trained.vocab)
    old.load_state_dict({k: v for k, v in trained.state_dict().items() if ".trace_probe." not in k})
    folder = tmp_path / "old"
    old.save_pretrained(folder)
    shutil.copy(trained_checkpoint / TRAIN_CONFIG_FILE, folder / TRAIN_CONFIG_FILE)
    assert main([f"--checkpoint={folder}"]) == 0  # fitted on the checkpoint's own training dataset
    refitted = CaptionerModel.from_pretrained(folder)
    assert refitted.config.trace_probe and refitted.model.trace_probe is not None
    assert json.loads((folder / "config.json").read_text())["trace_probe"] is True
    before = old.state_dict()
    after = refitted.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # every trained weight as it was
    probe = refitted.model.trace_probe
    assert probe.norm.mean.abs().sum() > 0  # the standardisation was fitted on the recorded traces
    assert not (folder / ".refit").exists()


def test_bad_checkpoints_and_datasets_are_named(trained_checkpoint, tmp_path, caplog):
    folder = tmp_path / "ckpt"
    shutil.copytree(trained_checkpoint, folder)
    (folder / TRAIN_CONFIG_FILE).unlink()
    assert main([f"--checkpoint={folder}"]) == 2 and "--dataset.root" in caplog.text
    assert main([f"--checkpoint={folder}", f"--dataset.root={tmp_path / 'nowhere'}"]) == 2
    assert "nowhere" in caplog.text
    assert main([f"--checkpoint={tmp_path / 'missing'}"]) == 2 and "missing" in caplog.text
