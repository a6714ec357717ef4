"""The released captioner in the repository: fp16 weights that load, and name fresh episodes' tags."""

import json

import pytest
import torch

from robodesc.demo import RELEASE


def test_release_stores_half_weights_and_float_buffers(trained_checkpoint, tmp_path):
    from safetensors.torch import load_file

    from robodesc.evaluate import load_checkpoint
    from robodesc.release import ReleaseConfig, release

    results = tmp_path / "results.json"
    results.write_text(json.dumps({"all": 50.0, "model": "m", "n_episodes": 2}))
    out = release(ReleaseConfig(str(trained_checkpoint), str(results), str(tmp_path / "rel")))
    original, _ = load_checkpoint(str(trained_checkpoint))
    loaded, _ = load_checkpoint(str(out))
    stored = load_file(out / "model.safetensors")
    buffers = {name for name, _ in original.named_buffers()}
    assert any(v.dtype == torch.float16 for v in stored.values())
    assert all(stored[k].dtype != torch.float16 for k in buffers if k in stored)
    for (name, a), (_, b) in zip(original.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert b.dtype == a.dtype, name  # cast back to the model's dtype on load
        if a.is_floating_point():
            assert torch.equal(b, a.half().to(a.dtype) if name not in buffers else a), name
    assert (out / "README.md").read_text().startswith("---\n") and (out / "training_data.json").is_file()


def test_release_refuses_a_folder_that_is_not_a_checkpoint(tmp_path, capsys):
    from robodesc.release import main

    results = tmp_path / "r.json"
    results.write_text("{}")
    assert main([f"--checkpoint={tmp_path}", f"--results={results}", f"--output_dir={tmp_path / 'o'}"]) == 2
    assert not (tmp_path / "o").exists()


def test_release_never_deletes_a_folder_that_is_not_a_release(trained_checkpoint, tmp_path):
    from robodesc.release import main

    results = tmp_path / "r.json"
    results.write_text(json.dumps({"all": 50.0, "model": "m", "n_episodes": 2}))
    precious = tmp_path / "data"
    precious.mkdir()
    (precious / "keep.txt").write_text("x")
    args = [f"--checkpoint={trained_checkpoint}", f"--results={results}"]
    assert main([*args, f"--output_dir={precious}"]) == 2
    assert (precious / "keep.txt").read_text() == "x"
    assert main([*args, f"--output_dir={tmp_path / 'rel'}"]) == 0
    assert main([*args, f"--output_dir={tmp_path / 'rel'}"]) == 0  # an earlier release is replaced
    assert not (tmp_path / ".rel.releasing").exists()


@pytest.mark.slow  # records 5 episodes at the release's 128 px, then annotates them
def test_released_captioner_names_most_tags_of_fresh_episodes(tmp_path):
    from dataset_builder.record import RecordConfig, record
    from robodesc.demo import annotate_with_release

    assert (RELEASE / "model.safetensors").is_file(), "the released checkpoint is missing from the repo"
    root = tmp_path / "fresh"
    # test-split seeds far from any study recording: episodes the release never saw
    record(RecordConfig(episodes=5, root=str(root), split="test", seed=7000), progress=False)
    metrics = annotate_with_release(str(RELEASE), root, tmp_path / "annotated")
    assert metrics["action"] == 100.0 and metrics["agent"] >= 80.0
    correct, counts = metrics["correct"], metrics["counts"]
    keys = [k for k in counts if k not in ("all", "object_color") and counts[k]]
    assert sum(correct[k] for k in keys) >= 0.75 * sum(counts[k] for k in keys)
