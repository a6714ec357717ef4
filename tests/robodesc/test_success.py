"""The success detector: its verdict per episode, its score against the simulator, its inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from dataset_builder.language import generate
from dataset_builder.outcomes import OUTCOMES_FILE
from dataset_builder.rollout import read_instruction
from robodesc import annotate_write as W
from robodesc.success import SuccessConfig, detect, main, run, score

PICK = {"task": "pick", "action": "pick", "agent": "left robot", "color": "red", "object": "mug",
        "direction": "front"}  # fmt: skip
DROPPED = PICK | {"outcome": "failed", "failure": "carry", "result": "dropped"}


def test_a_prediction_is_a_success_only_without_failure_and_on_every_intended_tag():
    assert detect(PICK, dict(PICK)) == ("success", [])
    assert detect(PICK, DROPPED) == ("failed", [])  # the right object, but dropped
    assert detect(PICK, PICK | {"agent": "right robot"}) == ("failed", ["agent"])
    assert detect(PICK, {"task": "pick", "action": "pick"}) == (
        "failed",
        ["agent", "color", "object", "direction"],
    )


def test_the_score_counts_every_cell():
    truth = {0: "success", 1: "success", 2: "failed", 3: "failed", 4: "failed", 5: "success"}
    verdicts = {0: "success", 1: "failed", 2: "failed", 3: "failed", 4: "success", 5: "success"}
    tasks = {0: "pick", 1: "pick", 2: "pick", 3: "open", 4: "open", 5: "open"}
    s = score(verdicts, truth, tasks)
    assert s["episodes"] == 6
    assert s["agreement"] == {"n": 4, "of": 6, "percent": 66.7}
    assert s["precision_failed"] == {"n": 2, "of": 3, "percent": 66.7}  # 1 of the 3 called failed succeeded
    assert s["recall_failed"] == {"n": 2, "of": 3, "percent": 66.7}  # 1 of the 3 failures called a success
    assert s["confusion"] == {"success": {"success": 2, "failed": 1}, "failed": {"success": 1, "failed": 2}}
    assert s["per_task"] == {
        "open": {"n": 2, "of": 3, "percent": 66.7},
        "pick": {"n": 2, "of": 3, "percent": 66.7},
    }
    none = score({0: "success"}, {0: "success"})
    assert none["precision_failed"] == {"n": 0, "of": 0, "percent": None}


def _annotated(root: Path, tasks: list[str], predicted: list[dict], failed: list[int] | None) -> Path:
    """A hand-made annotated dataset: one frame per episode, its task and predicted tags."""
    (root / "data" / "chunk-000").mkdir(parents=True)
    names = list(dict.fromkeys(tasks))
    pd.DataFrame({"task_index": range(len(names))}, index=pd.Index(names, name="task")).to_parquet(
        root / "meta" / "tasks.parquet"
    )
    table = pa.table({"episode_index": list(range(len(tasks))), "task_index": [names.index(t) for t in tasks],
                      W.PREDICTED_TAGS: [json.dumps(p) for p in predicted]})  # fmt: skip
    pq.write_table(table, root / "data" / "chunk-000" / "file-000.parquet")
    info = {"features": {W.PREDICTED_TAGS: {"dtype": "string", "shape": [1], "names": None}}}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    if failed is not None:
        listed = {
            "success": [e for e in range(len(tasks)) if e not in failed],
            "failed": failed,
            "failures": {},
        }
        (root / "meta" / OUTCOMES_FILE).write_text(json.dumps(listed))
    return root


def test_the_detector_reads_the_instruction_and_the_prediction_of_each_episode(tmp_path):
    (tmp_path / "a" / "meta").mkdir(parents=True)
    right = PICK | {"agent": "right robot"}
    tasks = [generate(PICK, 0).canonical, generate(PICK, 0).canonical, generate(right, 0).canonical]
    root = _annotated(tmp_path / "a", tasks, [PICK, DROPPED, PICK], failed=[1])
    rep = run(SuccessConfig(annotated=str(root)))
    assert [r["detector"] for r in rep["episodes_detail"]] == ["success", "failed", "failed"]
    assert rep["episodes_detail"][2]["tags_missed"] == ["agent"]
    assert rep["agreement"] == {"n": 2, "of": 3, "percent": 66.7}
    assert rep["recall_failed"] == {"n": 1, "of": 1, "percent": 100.0}
    assert main([f"--annotated={root}", f"--output={tmp_path / 'r.json'}"]) == 0
    assert json.loads((tmp_path / "r.json").read_text())["confusion"] == rep["confusion"]


def test_bad_inputs_are_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "plain" / "meta").mkdir(parents=True)
    (tmp_path / "plain" / "meta" / "info.json").write_text(json.dumps({"features": {}}))
    (tmp_path / "a" / "meta").mkdir(parents=True)
    no_outcomes = _annotated(tmp_path / "a", [generate(PICK, 0).canonical], [PICK], failed=None)
    (tmp_path / "b" / "meta").mkdir(parents=True)
    described = _annotated(tmp_path / "b", ["The left robot tried to pick up the red mug"], [PICK], failed=[])
    cases = {
        "does not exist": [f"--annotated={tmp_path / 'nope'}"],
        "is not annotated": [f"--annotated={tmp_path / 'plain'}"],
        "no readable meta/robodesc_outcomes.json": [f"--annotated={no_outcomes}"],
        "is not an intended instruction": [f"--annotated={described}"],
        "Give --annotated": [],
    }
    for needle, argv in cases.items():
        assert main(argv) == 2, needle
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:") and needle in err[0], (needle, err)


def test_a_rollout_annotated_by_a_checkpoint_is_scored(trained_checkpoint, tmp_path):
    from dataset_builder.record import RecordConfig, record
    from robodesc.annotate import AnnotateConfig, annotate
    from robodesc.data import DatasetConfig

    src, out = tmp_path / "rollouts", tmp_path / "annotated"
    cfg = RecordConfig(tasks="pick", episodes=2, root=str(src), split="test", camera_size=64, language=False,
                       failure_rate=0.5, seed=3)  # fmt: skip
    record(cfg, progress=False)
    annotate(AnnotateConfig(checkpoint=str(trained_checkpoint), dataset=DatasetConfig(root=str(src)),
                            output_root=str(out), progress=False, workers=1))  # fmt: skip
    rep = run(SuccessConfig(annotated=str(out), outcomes=str(src)))
    journal = W.read_journal(out / "meta" / W.JOURNAL_FILE)
    listed = json.loads((src / "meta" / OUTCOMES_FILE).read_text())
    assert rep["episodes"] == len(journal) == 2
    for row in rep["episodes_detail"]:
        e = row["episode"]
        assert row["simulator"] == ("failed" if e in listed["failed"] else "success")
        assert row["detector"] == detect(read_instruction(row["task"]), journal[e]["tags"])[0]
    agree = sum(r["detector"] == r["simulator"] for r in rep["episodes_detail"])
    assert rep["agreement"]["n"] == agree and rep["agreement"]["of"] == 2
