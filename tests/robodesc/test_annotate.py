"""The offline annotator: a new dataset or in place (atomic), resumable, the same sentence as describe."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from dataset_builder import features as F
from dataset_builder.language.inverse import parse
from robodesc import annotate_write as W
from robodesc.annotate import AnnotateConfig, Annotator, annotate, main
from robodesc.data import DatasetConfig, EpisodeIndex


def checksums(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def strip_language(root: Path, no_task: set[int]) -> None:
    """Make a recorded dataset unlabeled: no tags, captions or language rows; `no_task` lose their task."""
    from lerobot.datasets.io_utils import load_info, load_tasks, write_info, write_tasks

    tasks = load_tasks(root)
    blank = len(tasks)
    tasks.loc[""] = blank
    write_tasks(tasks, root)
    drop = {F.TAGS, F.CAPTIONS, F.LANGUAGE_PERSISTENT, F.LANGUAGE_EVENTS}

    def replace(table: pa.Table, name: str, blank_value) -> pa.Table:
        eps = table.column("episode_index").to_pylist()
        old = table.column(name).to_pylist()
        new = [blank_value if e in no_task else v for e, v in zip(eps, old, strict=True)]
        i = table.schema.get_field_index(name)
        return table.set_column(i, name, pa.array(new, table.schema.field(i).type))

    for path in (root / "data").rglob("*.parquet"):
        table = pq.read_table(path)
        table = table.drop_columns([c for c in table.column_names if c in drop])
        pq.write_table(replace(table, "task_index", blank), path)
    for path in (root / "meta" / "episodes").rglob("*.parquet"):
        pq.write_table(replace(pq.read_table(path), "tasks", [""]), path)
    info = load_info(root)
    info.features = {k: v for k, v in info.features.items() if k not in drop}
    info.total_tasks = len(tasks)
    write_info(info, root)
    (root / "meta" / "robodesc_language.jsonl").unlink(missing_ok=True)


@pytest.fixture
def unlabeled(dataset_copy) -> Path:
    root = dataset_copy("test")
    strip_language(root, no_task={0})
    return root


def run(checkpoint, root: Path, **kw):
    return annotate(AnnotateConfig(checkpoint=str(checkpoint), dataset=DatasetConfig(root=str(root)),
                                   progress=False, **{"num_threads": 1, **kw}))  # fmt: skip


def test_annotates_an_unlabeled_dataset_into_a_new_one(trained_checkpoint, unlabeled, tmp_path):
    from lerobot.datasets import LeRobotDataset

    before = checksums(unlabeled)
    summary = run(trained_checkpoint, unlabeled, output_root=str(tmp_path / "out"))
    assert checksums(unlabeled) == before  # the source is never written
    out = tmp_path / "out"
    assert summary.target == out and summary.predicted == 2 and summary.skipped == 0
    journal = W.read_journal(out / "meta" / W.JOURNAL_FILE)
    assert sorted(journal) == [0, 1]
    prov = json.loads((out / "meta" / W.ANNOTATION_FILE).read_text())
    assert prov["checkpoint"] == str(trained_checkpoint) and prov["source"] == str(unlabeled.absolute())
    assert prov["episodes"] == 2 and prov["beam_size"] == 5

    ds = LeRobotDataset("local/out", root=out)
    original = LeRobotDataset("local/in", root=unlabeled)
    assert len(ds) == len(original) and W.PREDICTED_TAGS in ds.meta.features
    for k in (0, len(ds) - 1):  # the first frame of episode 0, the last of episode 1
        item = ds[k]
        pred = journal[int(item["episode_index"])]
        assert json.loads(item[W.PREDICTED_TAGS]) == pred["tags"] == parse(pred["sentence"])
        assert float(item[W.PREDICTED_CONFIDENCE]) == pytest.approx(pred["confidence"], rel=1e-6)
        assert 0.0 < pred["confidence"] <= 1.0
        rows = [r for r in item[F.LANGUAGE_PERSISTENT] if r["style"] == W.PREDICTED_STYLE]
        assert [r["content"] for r in rows] == [pred["sentence"]]
    # episode 0 had no task: it gets the sentence; episode 1 keeps its own
    assert journal[0]["sentence"] and ds[0]["task"] == journal[0]["sentence"]
    assert ds[len(ds) - 1]["task"] == original[len(original) - 1]["task"] != ""


def test_annotation_keeps_the_recorded_language_rows(trained_checkpoint, dataset_copy, tmp_path):
    from lerobot.datasets import LeRobotDataset

    root = dataset_copy("test")
    run(trained_checkpoint, root, output_root=str(tmp_path / "out"))
    before = LeRobotDataset("local/in", root=root)[0][F.LANGUAGE_PERSISTENT]
    after = LeRobotDataset("local/out", root=tmp_path / "out")[0][F.LANGUAGE_PERSISTENT]
    assert before and [r for r in after if r["style"] != W.PREDICTED_STYLE] == before
    assert sum(r["style"] == W.PREDICTED_STYLE for r in after) == 1


def test_in_place_is_atomic_and_a_rerun_finishes_it(trained_checkpoint, unlabeled, monkeypatch):
    before = checksums(unlabeled)

    def crash(a, b):
        raise OSError("simulated crash at the final rename")

    monkeypatch.setattr(W, "_exchange", crash)
    with pytest.raises(OSError, match="simulated crash"):
        run(trained_checkpoint, unlabeled, in_place=True)
    assert checksums(unlabeled) == before  # the old files, whole
    monkeypatch.undo()
    summary = run(trained_checkpoint, unlabeled, in_place=True)
    assert summary.predicted == 0 and summary.skipped == 2  # the predictions survived in the journal
    assert sorted(W.read_journal(unlabeled / "meta" / W.JOURNAL_FILE)) == [0, 1]
    assert not unlabeled.with_name(unlabeled.name + ".annotating").exists()


def test_a_rerun_continues_after_a_crash_and_skips_what_is_done(trained_checkpoint, unlabeled, tmp_path,
                                                                monkeypatch):  # fmt: skip
    out = tmp_path / "out"
    real = Annotator.predict
    calls = []

    def predict_once(self, positions, raw=None):
        if calls:
            raise RuntimeError("killed")
        calls.append(positions)
        return real(self, positions, raw)

    monkeypatch.setattr(Annotator, "predict", predict_once)
    with pytest.raises(RuntimeError, match="killed"):
        run(trained_checkpoint, unlabeled, output_root=str(out), batch_size=1, workers=1)
    assert not out.exists()
    monkeypatch.undo()
    summary = run(trained_checkpoint, unlabeled, output_root=str(out), batch_size=1, workers=1)
    assert (summary.predicted, summary.skipped) == (1, 1)
    assert sorted(W.read_journal(out / "meta" / W.JOURNAL_FILE)) == [0, 1]
    stamp = (out / "meta" / "info.json").stat().st_mtime_ns
    summary = run(trained_checkpoint, unlabeled, output_root=str(out))
    assert (summary.predicted, summary.skipped) == (0, 2)
    assert (out / "meta" / "info.json").stat().st_mtime_ns == stamp  # nothing rewritten


@pytest.mark.parametrize("threads", [1, 2])
def test_the_annotator_says_what_describe_says(trained_checkpoint, recorded, tmp_path, threads):
    from robodesc.describe import DescribeConfig, describe

    # one episode a batch, two worker processes: each episode predicted in a worker, forked with one
    # thread, spawned with two
    out = tmp_path / "out"
    summary = run(trained_checkpoint, recorded.test, output_root=str(out), batch_size=1, workers=2,
                  num_threads=threads)  # fmt: skip
    assert summary.predicted == 2
    journal = W.read_journal(tmp_path / "out" / "meta" / W.JOURNAL_FILE)
    for episode in (0, 1):
        dataset = DatasetConfig(root=str(recorded.test))
        cfg = DescribeConfig(checkpoint=str(trained_checkpoint), dataset=dataset, episode=episode, n_passes=1)
        assert describe(cfg).sentence == journal[episode]["sentence"]


def test_torchcodec_frames_are_pyav_frames(recorded):
    fast = EpisodeIndex.load(DatasetConfig(root=str(recorded.train), video_backend="torchcodec"))
    ref = EpisodeIndex.load(DatasetConfig(root=str(recorded.train), video_backend="pyav"))
    for i in range(len(ref)):
        a, b = fast.frames(i), ref.frames(i)
        assert a.shape == (2, 3, 64, 64) and a.dtype == torch.uint8
        assert torch.equal(a, b)
    assert not torch.equal(ref.frames(0)[0], ref.frames(0)[1])  # first and last differ: two lookups


def test_bad_inputs_are_one_line_and_exit_2(trained_checkpoint, recorded, tmp_path, capsys):
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "notes.txt").write_text("mine")
    cases = {
        "does not exist": [f"--checkpoint={trained_checkpoint}", f"--dataset.root={tmp_path / 'nope'}"],
        "not a robodesc checkpoint": [f"--checkpoint={tmp_path}", f"--dataset.root={recorded.test}"],
        "is not an annotation of": [
            f"--checkpoint={trained_checkpoint}",
            f"--dataset.root={recorded.test}",
            f"--output_root={theirs}",
        ],  # fmt: skip
        "not both": [
            f"--checkpoint={trained_checkpoint}",
            f"--dataset.root={recorded.test}",
            f"--output_root={theirs}",
            "--in_place=true",
        ],  # fmt: skip
    }
    for needle, argv in cases.items():
        assert main(argv) == 2, needle
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:") and needle in err[0], (needle, err)
    assert (theirs / "notes.txt").read_text() == "mine" and len(list(theirs.iterdir())) == 1
