"""The one check of root, settings and lock before any work, for the one-process and the sharded recorder.

None of these records an episode: a dataset of other settings is a provenance and an info.json written
by the recorder's own functions, and the sharded recorder fails the test if it gets to build its executor.
"""

import json
import subprocess
import sys
import textwrap
import time

import pytest

from dataset_builder import features as F
from dataset_builder.provenance import write_provenance
from dataset_builder.record import RecordConfig, main

BASE = ["--tasks", "pick", "--episodes", "2", "--fps", "10", "--camera_size", "32"]


def fake_dataset(root, next_slot=0, **settings):
    """A root that the guard sees as a robodesc dataset recorded with `settings` (no episodes in it)."""
    cfg = RecordConfig(**({"tasks": "pick", "episodes": 2, "fps": 10, "camera_size": 32} | settings))
    write_provenance(root, cfg, episodes_done=next_slot, next_slot=next_slot)
    info = {"features": {F.OBS_IMAGE: {"dtype": "video", "info": {"video.codec": "h264"}}}}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    return root


@pytest.fixture
def no_work(monkeypatch):
    """Fails a test whose recorder gets to record: a dataset opened or a shard executor built."""
    from dataset_builder import distributed, recorder

    def started(*args, **kwargs):
        raise AssertionError("the recorder started working on a root it should have refused")

    monkeypatch.setattr(distributed, "make_executor", started)
    monkeypatch.setattr(recorder, "open_dataset", started)


def _refused(capsys, args, *needles):
    t0 = time.perf_counter()
    assert main([*BASE, *args]) == 2
    assert time.perf_counter() - t0 < 30  # within seconds, not after the recording
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_regular_file_as_root_is_refused_and_leaves_no_lock(tmp_path, capsys, no_work, workers):
    root = tmp_path / "file"
    root.write_text("mine")
    _refused(capsys, ["--root", str(root), "--workers", workers], str(root), "is a file")
    _refused(capsys, ["--root", str(root / "ds"), "--workers", workers], str(root), "is a file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"] and root.read_text() == "mine"


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_folder_that_is_not_a_dataset_is_refused(tmp_path, capsys, no_work, workers):
    root = tmp_path / "mine"
    root.mkdir()
    (root / "precious.txt").write_text("keep me")
    _refused(capsys, ["--root", str(root), "--workers", workers], str(root), "not a robodesc dataset")
    assert [p.name for p in root.iterdir()] == ["precious.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no shards, no lock file


@pytest.mark.parametrize("workers", ["1", "2"])
@pytest.mark.parametrize(
    ("flag", "value", "theirs"),
    [("--fps", "5", "--fps 10"), ("--camera_size", "64", "--camera_size 32"), ("--seed", "3", "--seed 0")],
)
def test_a_dataset_of_other_settings_is_refused_naming_them(
    tmp_path, capsys, no_work, workers, flag, value, theirs
):
    root = fake_dataset(tmp_path / "ds")
    line = _refused(capsys, ["--root", str(root), "--workers", workers, flag, value], str(root), theirs)
    assert f"(this command: {value})" in line


def test_a_dataset_of_another_condition_is_refused(tmp_path, capsys, no_work):
    root = fake_dataset(tmp_path / "ds")
    _refused(
        capsys, ["--root", str(root), "--workers", "2", "--condition", "lighting"], "--condition standard"
    )


def test_a_complete_dataset_of_other_settings_is_refused_not_nothing_to_do(tmp_path, capsys, no_work):
    root = fake_dataset(tmp_path / "ds", next_slot=2)  # complete: both slots done
    args = ["--root", str(root), "--workers", "2", "--fps", "10", "--camera_size", "64"]
    _refused(capsys, [*args, "--condition", "lighting"], "--camera_size 32 (this command: 64)", "--condition")


def test_a_sharded_recording_does_not_merge_into_an_unfinished_dataset(tmp_path, capsys, no_work):
    root = fake_dataset(tmp_path / "ds", next_slot=1)
    _refused(capsys, ["--root", str(root), "--workers", "2"], "merges its shards into a new folder")


def test_a_shard_of_other_settings_is_refused_before_any_shard_starts(tmp_path, capsys, no_work):
    from dataset_builder.distributed import shard_configs

    root = tmp_path / "ds"
    cfg = RecordConfig(
        tasks="pick", episodes=2, fps=10, camera_size=32, shard_size=1, workers=2, root=str(root)
    )
    shard = shard_configs(cfg)[1]
    fake_dataset(shard.dataset_root(), first_slot=shard.first_slot, episodes=1, repo_id=shard.repo_id, fps=5)
    _refused(capsys, ["--root", str(root), "--workers", "2", "--shard_size", "1"], "shard-00001", "--fps 5")


_HOLD = """
import os, sys, time
from pathlib import Path
from dataset_builder.root_guard import root_lock
with root_lock(Path(sys.argv[1])):
    if sys.argv[2] == "fork" and os.fork() == 0:
        time.sleep(60)  # a child forked while the lock is held (datatrove's manager) outlives its parent
        os._exit(0)
    print("held", flush=True)
    if sys.argv[2] == "fork":
        os._exit(0)  # the parent dies without releasing anything
    time.sleep(60)
"""


def _hold(root, mode):
    proc = subprocess.Popen([sys.executable, "-c", _HOLD, str(root), mode], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_second_recorder_of_a_root_is_refused_at_start(tmp_path, capsys, no_work, workers):
    root = tmp_path / "ds"
    holder = _hold(root, "hold")
    try:
        _refused(
            capsys, ["--root", str(root), "--workers", workers], "another recorder is writing", str(root)
        )
    finally:
        holder.kill()
        holder.wait()
    assert not root.exists()


def test_the_lock_dies_with_its_process_not_with_its_forked_children(tmp_path):
    from dataset_builder.root_guard import root_lock

    root = tmp_path / "ds"
    holder = _hold(root, "fork")
    holder.wait()
    with root_lock(root):  # the forked child still runs, and does not hold the lock
        pass


def test_one_process_cannot_claim_a_root_twice(tmp_path):
    from dataset_builder.record import RecordError
    from dataset_builder.root_guard import root_lock

    with (
        root_lock(tmp_path / "ds"),
        pytest.raises(RecordError, match="another recorder"),
        root_lock(tmp_path / "ds"),
    ):
        pass


def test_python_m_catches_the_errors_of_every_recorder_module(tmp_path):
    """`python -m dataset_builder.record` runs as `__main__`: its except clause must catch the class
    that the sharded recorder raises (one definition, in record_config)."""
    import dataset_builder.distributed as distributed
    import dataset_builder.record as record
    import dataset_builder.record_config as record_config
    import dataset_builder.root_guard as root_guard

    assert (
        record.RecordError is record_config.RecordError is distributed.RecordError is root_guard.RecordError
    )
    root = fake_dataset(tmp_path / "ds")
    cmd = [
        sys.executable,
        "-m",
        "dataset_builder.record",
        *BASE,
        "--root",
        str(root),
        "--workers",
        "2",
        "--fps",
        "5",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and "--fps 10 (this command: 5)" in proc.stderr
    assert not (tmp_path / "ds.shards").exists()


_SHARDED_QUIETLY = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from dataset_builder import distributed
    from dataset_builder.record import RecordConfig

    def run(self, data=None, rank=0, world_size=1):  # a shard that records nothing
        yield from ()

    distributed.RecordShard.run = run
    distributed.merge_shards = lambda cfg: cfg.dataset_root()
    cfg = RecordConfig(tasks="pick", episodes=2, shard_size=1, workers=1, root=sys.argv[1])
    distributed.record_sharded(cfg)
    """
)


def test_datatroves_logs_go_to_the_shards_log_folder_not_the_terminal(tmp_path):
    root = tmp_path / "ds"
    proc = subprocess.run(
        [sys.executable, "-c", _SHARDED_QUIETLY, str(root)], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "recording (shards)" in proc.stderr  # the one progress bar
    for banner in ("PIPELINE", "Launching pipeline", "Stats", "tasks completed"):
        assert banner not in proc.stderr, proc.stderr
    logs = (tmp_path / "ds.shards" / "logs" / "recorder.log").read_text()
    assert "PIPELINE" in logs and "Launching pipeline" in logs


_HALF_WRITTEN = """
import json, sys, time
from pathlib import Path
from dataset_builder import features as F
from dataset_builder.provenance import write_provenance
from dataset_builder.record import RecordConfig
from dataset_builder.root_guard import root_lock
root = Path(sys.argv[1])
with root_lock(root):
    (root / "meta").mkdir(parents=True)
    info = {"features": {F.OBS_IMAGE: {"dtype": "video", "info": {"video.codec": "h264"}}}}
    (root / "meta" / "info.json").write_text(json.dumps(info))  # created, provenance not yet written
    print("held", flush=True)
    time.sleep(3)
    write_provenance(root, RecordConfig(tasks="pick", episodes=2, fps=10, camera_size=32), 0, 0)
"""


def test_a_waiting_recorder_reads_the_root_only_once_it_holds_the_lock(tmp_path):
    """A shard's new writer waits for its orphaned one: what the root holds is judged under the lock,
    never half-written (a half-written shard judged unreadable would be moved aside under its writer)."""
    from dataset_builder.root_guard import claim_root

    root = tmp_path / "ds"
    holder = subprocess.Popen(
        [sys.executable, "-c", _HALF_WRITTEN, str(root)], stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline().strip() == "held"
    cfg = RecordConfig(tasks="pick", episodes=2, fps=10, camera_size=32, root=str(root))
    with claim_root(cfg, wait=True) as prov:
        assert prov is not None and prov["next_slot"] == 0
    assert holder.wait() == 0
