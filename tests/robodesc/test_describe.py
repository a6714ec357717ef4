"""Describe: one episode (from a dataset or from files) -> sentence with per-word confidence."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from robodesc.data import DatasetConfig, EpisodeIndex
from robodesc.describe import DescribeConfig, describe, main


@pytest.fixture(scope="module")
def from_dataset(trained_checkpoint, recorded):
    cfg = DescribeConfig(
        checkpoint=str(trained_checkpoint),
        dataset=DatasetConfig(root=str(recorded.test)),
        episode=1,
        n_passes=30,
    )
    return describe(cfg)


def test_sentence_with_per_word_confidence(from_dataset, recorded):
    d = from_dataset
    # the words the decoder wrote, its open value slots (<object>) filled in the sentence
    written = [w for w in d.words if w != "<eos>" and not w.startswith("<")]
    assert " ".join(written) == " ".join(w for w in d.sentence.lower().split() if w in written)
    assert len(d.words) == len(d.confidence) == len(d.std) >= 1
    assert all(0.0 <= c <= 1.0 for c in d.confidence) and all(s >= 0.0 for s in d.std)
    assert d.reference == EpisodeIndex.load(DatasetConfig(root=str(recorded.test))).tasks[1]
    text = d.format()
    assert text.startswith(d.sentence) and "±" in text


def test_files_give_the_same_sentence_as_the_episode(from_dataset, trained_checkpoint, recorded, tmp_path):
    index = EpisodeIndex.load(DatasetConfig(root=str(recorded.test)))
    frames = index.frames(1).permute(0, 2, 3, 1).numpy()
    for name, frame in zip(("start.png", "end.png"), frames, strict=True):
        Image.fromarray(frame).save(tmp_path / name)
    np.save(tmp_path / "joints.npy", index.joints(1).numpy())
    cfg = DescribeConfig(
        checkpoint=str(trained_checkpoint),
        start_image=str(tmp_path / "start.png"),
        end_image=str(tmp_path / "end.png"),
        joints=str(tmp_path / "joints.npy"),
        n_passes=30,
    )
    d = describe(cfg)
    assert d.words == from_dataset.words
    np.testing.assert_allclose(d.confidence, from_dataset.confidence, atol=1e-5)


def test_cli_prints_the_sentence(trained_checkpoint, recorded, capsys):
    rc = main(
        [
            f"--checkpoint={trained_checkpoint}",
            f"--dataset.root={recorded.test}",
            "--episode=0",
            "--n_passes=10",
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert printed.splitlines()[0] and "reference:" in printed


def test_an_empty_sentence_is_said_not_left_blank():
    from robodesc.describe import Description

    text = Description(sentence="", words=["<eos>"], confidence=[0.9], std=[0.01]).format()
    assert text.splitlines()[0] == "(no words: the model ended the sentence at once)"
    assert "<eos>" in text and "reference:" not in text


def test_bad_inputs_are_named(trained_checkpoint, recorded, tmp_path, caplog):
    with pytest.raises(ValueError, match="either a dataset episode"):
        DescribeConfig(checkpoint=str(trained_checkpoint))
    rc = main([f"--checkpoint={trained_checkpoint}", f"--dataset.root={recorded.test}", "--episode=9"])
    assert rc == 2 and "no episode 9" in caplog.text
    rc = main([f"--checkpoint={tmp_path}", f"--dataset.root={recorded.test}"])
    assert rc == 2 and "not a robodesc checkpoint" in caplog.text
    (tmp_path / "trace.txt").write_text("1,2")
    with pytest.raises(ValueError, match="trace.txt"):
        describe(
            DescribeConfig(
                checkpoint=str(trained_checkpoint),
                joints=str(tmp_path / "trace.txt"),
                start_image="a.png",
                end_image="b.png",
            )
        )
