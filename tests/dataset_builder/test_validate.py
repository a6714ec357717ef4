import json
import shutil

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from dataset_builder import features as F
from dataset_builder.validate import DatasetError, main, validate

pytestmark = pytest.mark.sim


def _copy(pick_exchange_recording, tmp_path):
    _, root, _ = pick_exchange_recording
    dst = tmp_path / "ds"
    shutil.copytree(root, dst)
    return dst


def _rewrite_column(root, column, fn):
    for path in sorted((root / "data").rglob("*.parquet")):
        t = pq.read_table(path)
        eps = t.column("episode_index").to_pylist()
        vals = [fn(e, v) for e, v in zip(eps, t.column(column).to_pylist(), strict=True)]
        i = t.column_names.index(column)
        t = t.set_column(i, column, pa.array(vals, type=t.schema.field(column).type))
        pq.write_table(t, path)


def test_recorded_dataset_passes(pick_exchange_recording, capsys):
    _, root, _ = pick_exchange_recording
    rep = validate(root)
    assert rep.ok, rep.text()
    assert rep.episodes == 3
    assert main([str(root)]) == 0
    assert "3 episodes checked, OK" in capsys.readouterr().out


def test_caption_disagreeing_with_tags_is_reported_with_its_episode(pick_exchange_recording, tmp_path):
    root = _copy(pick_exchange_recording, tmp_path)

    def swap(e, v):
        caps = json.loads(v)
        if e == 1:
            caps[2] = caps[2].replace("left", "LEFTX").replace("right", "left").replace("LEFTX", "right")
        return json.dumps(caps)

    _rewrite_column(root, F.CAPTIONS, swap)
    rep = validate(root, decode_video=False)
    assert not rep.ok
    assert {e for e, _ in rep.problems} == {1}
    assert any("caption 2" in m for _, m in rep.problems)
    assert main([str(root), "--no-video"]) == 1


def test_duplicate_seed_is_reported(pick_exchange_recording, tmp_path):
    root = _copy(pick_exchange_recording, tmp_path)
    _rewrite_column(root, F.SEED, lambda e, v: 7 if e in (0, 2) else v)
    rep = validate(root, decode_video=False)
    assert [(e, m) for e, m in rep.problems if "seed 7" in m] and {e for e, _ in rep.problems} == {2}


def test_foreign_dataset_is_named_not_a_robodesc_dataset(tmp_path):
    import numpy as np
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset.create(
        "other/ds",
        fps=10,
        root=tmp_path / "foreign",
        use_videos=False,
        features={"observation.state": {"dtype": "float32", "shape": (2,), "names": None}},
    )
    for _ in range(3):
        ds.add_frame({"observation.state": np.zeros(2, np.float32), "task": "x"})
    ds.save_episode()
    ds.finalize()
    rep = validate(tmp_path / "foreign", decode_video=False)
    assert not rep.ok and "not a robodesc dataset" in rep.problems[0][1]


def test_not_a_dataset_and_corrupt_files_get_clear_errors(pick_exchange_recording, tmp_path, capsys):
    assert main([str(tmp_path / "nowhere")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    root = _copy(pick_exchange_recording, tmp_path)
    (root / "meta" / "info.json").write_text("{ not json")
    with pytest.raises(DatasetError, match="info.json is not valid JSON"):
        validate(root)
    root2 = tmp_path / "ds2"
    shutil.copytree(pick_exchange_recording[1], root2)
    for p in (root2 / "data").rglob("*.parquet"):
        p.write_bytes(p.read_bytes()[:100])  # truncated
    assert main([str(root2)]) == 2
    err = capsys.readouterr().err
    assert "could not be loaded" in err and "Traceback" not in err


def test_a_deleted_data_parquet_is_named_not_reported_as_a_hub_problem(
    pick_exchange_recording, tmp_path, capsys
):
    root = _copy(pick_exchange_recording, tmp_path)
    (root / "data" / "chunk-000" / "file-000.parquet").unlink()
    with pytest.raises(DatasetError, match=r"is incomplete: 1 of the \d+ .*data/chunk-000/file-000\.parquet"):
        validate(root)
    assert main([str(root)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "file-000.parquet" in err[0] and "Offline" not in err[0] and "Hub" not in err[0]
