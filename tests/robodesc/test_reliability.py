"""Damaged inputs get one line naming them and exit 2: checkpoints, datasets, caches, describe's flags."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from robodesc.checksums import CheckpointIntegrityError, sha256_of
from robodesc.constants import CHECKSUMS_FILE, TOKENIZER_FILE, WEIGHTS_FILE
from robodesc.data.vocab import Vocabulary


@pytest.fixture
def checkpoint(tmp_path) -> Path:
    """A tiny M2T checkpoint saved by `save_pretrained` (untrained: only its files matter here)."""
    from robodesc.models.m2t import M2TConfig, M2TModel

    vocab = Vocabulary.build(["the left robot took the red mug", "the right robot twisted the jar lid"])
    torch.manual_seed(0)
    config = M2TConfig(
        modality="both", d_model=32, n_heads=4, d_ff=64, n_joint_steps=8, vocab_size=len(vocab)
    )
    folder = tmp_path / "ckpt"
    M2TModel(config, vocab).save_pretrained(folder)
    return folder


def _cli(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=600)


def _one_line(proc: subprocess.CompletedProcess, *needles: str) -> str:
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def test_a_checkpoint_records_the_sha256_of_its_vocabulary_and_weights(checkpoint):
    sums = json.loads((checkpoint / CHECKSUMS_FILE).read_text())["sha256"]
    assert sums == {name: sha256_of(checkpoint / name) for name in (WEIGHTS_FILE, TOKENIZER_FILE)}


def test_a_vocabulary_with_two_words_swapped_is_refused_by_name(checkpoint):
    from robodesc.evaluate import CheckpointError, load_checkpoint
    from robodesc.models.m2t import M2TModel

    load_checkpoint(checkpoint)  # intact: loads
    vocab = json.loads((checkpoint / TOKENIZER_FILE).read_text())
    text = (
        json.dumps(vocab)
        .replace('"left"', '"LEFT"')
        .replace('"right"', '"left"')
        .replace('"LEFT"', '"right"')
    )
    assert text != json.dumps(vocab)
    (checkpoint / TOKENIZER_FILE).write_text(text)
    Vocabulary.load(checkpoint / TOKENIZER_FILE)  # still a valid vocabulary: only the checksum tells
    with pytest.raises(CheckpointIntegrityError, match=rf"{TOKENIZER_FILE} does not match the sha256"):
        M2TModel.from_pretrained(checkpoint)
    with pytest.raises(CheckpointError, match=TOKENIZER_FILE):
        load_checkpoint(checkpoint)


@pytest.mark.slow
@pytest.mark.parametrize("with_checksums", [True, False], ids=["checksums", "older-checkpoint"])
def test_truncated_weights_are_one_line_and_exit_2_in_evaluate_and_describe(
    checkpoint, tmp_path, with_checksums
):
    weights = checkpoint / WEIGHTS_FILE
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    if not with_checksums:
        (checkpoint / CHECKSUMS_FILE).unlink()  # saved before checksums existed: safetensors' own check
    np.save(tmp_path / "trace.npy", np.zeros((10, 14), np.float32))
    _one_line(
        _cli("robodesc.describe", f"--checkpoint={checkpoint}", f"--joints={tmp_path / 'trace.npy'}"),
        WEIGHTS_FILE,
    )
    _one_line(
        _cli("robodesc.evaluate", f"--checkpoint={checkpoint}", f"--dataset.root={tmp_path}"), WEIGHTS_FILE
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--checkpoint=ckpt", "--dataset.root=ds", "--episode=-1"], "`episode` must be >= 0"),
        (["--checkpoint=ckpt", "--episode=3"], "Describe either a dataset episode"),
        (["--checkpoint=ckpt", "--dataset.root=ds", "--episode=three"], "`episode`"),
        (["--checkpoint=ckpt", "--dataset.rot=ds"], "unrecognized arguments: --dataset.rot=ds"),
    ],
)
def test_describe_flags_get_one_line_and_exit_2(args, needle, capsys):
    from robodesc.describe import main

    assert main(args) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("error: ") and needle in err[0], err


def test_debug_shows_the_traceback(capsys):
    import draccus

    from robodesc.describe import main

    with pytest.raises(draccus.utils.ParsingError):
        main(["--checkpoint=ckpt", "--episode=-1", "--dataset.root=ds", "--debug"])


def test_the_cache_fingerprint_notices_a_truncated_video(tmp_path):
    from robodesc.data.cache import dataset_fingerprint

    root = tmp_path / "ds"
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text("{}")
    video = root / "videos" / "front" / "chunk-000" / "file-000.mp4"
    video.parent.mkdir(parents=True)
    video.write_bytes(b"\0" * 1000)
    before = dataset_fingerprint(root / "meta")
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)  # a copy keeps sizes and times: the same cache
    assert dataset_fingerprint(copy / "meta") == before
    video.write_bytes(b"\0" * 500)  # truncated
    assert dataset_fingerprint(root / "meta") != before


def test_a_deleted_data_parquet_is_named_not_a_hub_error(dataset_copy):
    from robodesc.data import DatasetConfig, DatasetFormatError, EpisodeIndex

    root = dataset_copy("test")
    (root / "data" / "chunk-000" / "file-000.parquet").unlink()
    with pytest.raises(DatasetFormatError, match=r"incomplete.*data/chunk-000/file-000\.parquet") as e:
        EpisodeIndex.load(DatasetConfig(root=str(root)))
    assert "Offline" not in str(e.value) and "Hub" not in str(e.value)


def test_a_truncated_video_under_a_built_cache_is_named(dataset_copy):
    from robodesc.data import DatasetConfig, DatasetFormatError, EpisodeIndex
    from robodesc.data.cache import load_frames

    root = dataset_copy("test")
    load_frames(EpisodeIndex.load(DatasetConfig(root=str(root))), progress=False)  # the cache is built
    video = next((root / "videos").rglob("*.mp4"))
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 3])
    index = EpisodeIndex.load(DatasetConfig(root=str(root)))
    with pytest.raises(DatasetFormatError, match=rf"{video.name} does not decode"):
        load_frames(index, progress=False)  # not the stale cache: a new fingerprint, a rebuild that fails
