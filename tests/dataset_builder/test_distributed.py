import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dataset_builder import features as F
from dataset_builder.distributed import make_executor, n_shards, record_sharded, shard_summary, shards_done
from dataset_builder.record import RecordConfig

pytestmark = [pytest.mark.sim, pytest.mark.slow]


def _episodes(root):
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("x/y", root=root, video_backend="pyav")
    out = []
    for e in range(ds.meta.total_episodes):
        ep = ds.meta.episodes[e]
        a, b = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
        cols = ds.hf_dataset.select_columns([F.OBS_STATE, F.ACTION, F.TAGS, F.SEED])[a:b]
        out.append(
            {
                "seed": int(cols[F.SEED][0]),
                "tags": json.loads(cols[F.TAGS][0]),
                "states": np.stack([np.asarray(s) for s in cols[F.OBS_STATE]]),
                "actions": np.stack([np.asarray(s) for s in cols[F.ACTION]]),
            }
        )
    return out


def test_sharding_does_not_change_the_data(pick_exchange_recording, tmp_path):
    cfg, root, _ = pick_exchange_recording
    sharded = RecordConfig(
        tasks=cfg.tasks,
        episodes=cfg.episodes,
        seed=cfg.seed,
        fps=cfg.fps,
        workers=2,
        shard_size=1,
        root=str(tmp_path / "merged"),
    )
    # three shards on two workers: one worker records two shards in the worlds it kept from the first
    assert n_shards(sharded.episodes, sharded.shard_size) == 3
    merged = record_sharded(sharded)
    one, many = _episodes(root), _episodes(merged)
    assert [e["seed"] for e in one] == [e["seed"] for e in many] == [cfg.slot_seed(k) for k in range(3)]
    for x, y in zip(one, many, strict=True):
        assert x["tags"] == y["tags"]
        np.testing.assert_array_equal(x["states"], y["states"])
        np.testing.assert_array_equal(x["actions"], y["actions"])
    assert record_sharded(sharded) == merged  # complete: a rerun does nothing
    # The language rows survive the merge (each shard's language file is carried over by seed).
    from dataset_builder.language_check import episode_rows

    rows_one, rows_many = episode_rows(root), episode_rows(merged)
    assert sorted(rows_one) == sorted(rows_many) == [0, 1, 2]
    for e in rows_one:
        assert rows_one[e]["persistent"] == rows_many[e]["persistent"]
        assert rows_one[e]["events"] == rows_many[e]["events"]
    assert {r["style"] for r in rows_many[1]["persistent"]} == {
        "task_aug",
        "plan",
        "subtask",
        "memory",
        "motion",
    }
    # One data file and one video file per shard (never the growing files rewritten at every shard),
    # and the merged dataset passes the validator end to end.
    from dataset_builder.validate import validate

    assert len(list((merged / "data").rglob("*.parquet"))) == 3
    assert len(list((merged / "videos").rglob("*.mp4"))) == 3
    report = validate(merged)
    assert report.ok and report.episodes == 3, report.text()
    # The final summary and the progress bar read the shards' stats: every episode, per task.
    summary = shard_summary(sharded, merged, wall_s=10.0)
    assert {t.value: n for t, n in summary.recorded.items()} == {"pick": 2, "exchange": 1}
    assert all(summary.attempts[t] >= summary.recorded[t] for t in summary.recorded)
    assert shards_done(sharded)[0] == 3
    report = summary.report()
    assert "pick" in report and "episodes=    2" in report and "episodes/hour" in report
    assert "this run: 3 episodes, wall time 10.0 s, 1080 episodes/hour" in report
    summary.this_run = 1  # a rerun that resumed from 2 recorded episodes rates only its own
    assert "this run: 1 episodes, wall time 10.0 s, 360 episodes/hour" in summary.report()
    # A shard left by a recorder of other physics (before the switch to Euler) is never merged in.
    import shutil

    from dataset_builder.distributed import merge_shards, shard_dir
    from dataset_builder.record import RecordError

    # Nor a shard whose camera an older recorder wrote in AV1 beside the others' h264.
    info_path = shard_dir(merged) / "shard-00002" / "meta" / "info.json"
    info_text = info_path.read_text()
    assert json.loads(info_text)["features"][F.OBS_IMAGE]["info"]["video.codec"] == "h264"
    shutil.rmtree(merged)
    info_path.write_text(info_text.replace('"video.codec": "h264"', '"video.codec": "av1"'))
    mixed = r"different codecs \(\{'h264': \['shard-00000', 'shard-00001'\], 'av1'"
    with pytest.raises(RecordError, match=mixed):
        merge_shards(sharded)
    assert not merged.exists()
    info_path.write_text(info_text)
    prov_path = shard_dir(merged) / "shard-00001" / "meta" / F.PROVENANCE_FILE
    prov = json.loads(prov_path.read_text())
    del prov["scene"]["integrator"]
    prov_path.write_text(json.dumps(prov))
    with pytest.raises(RecordError, match=r"shard-00001 holds episodes simulated with .*'implicitfast'"):
        merge_shards(sharded)
    assert not merged.exists()
    # ... nor recorded into again or moved aside as if unreadable: the rerun stops with the reason.
    import dataclasses

    from dataset_builder.distributed import RecordShard
    from dataset_builder.record import RecordMismatchError

    step = RecordShard(dataclasses.asdict(sharded) | {"root": str(merged)})
    with pytest.raises(RecordMismatchError, match="'implicitfast' integrator"):
        list(step.run(rank=1))
    assert prov_path.is_file() and not list(shard_dir(merged).glob("shard-00001.broken-*"))


def test_a_worker_keeps_its_worlds_from_shard_to_shard():
    from dataset_builder.distributed import worker_worlds

    pool = worker_worlds(32)
    assert worker_worlds(32) is pool and worker_worlds(64) is not pool
    world = pool.get("pick")
    assert worker_worlds(32).get("pick") is world  # compiled once per process


def test_slurm_pipeline_is_built_without_a_cluster(tmp_path):
    cfg = RecordConfig(
        episodes=100,
        shard_size=25,
        workers=4,
        slurm_partition="cpu",
        slurm_time="02:00:00",
        root=str(tmp_path / "ds"),
    )
    ex = make_executor(cfg, local=False)
    assert ex.tasks == 4
    args = ex.get_sbatch_args(max_array=4)
    assert args["partition"] == "cpu" and args["time"] == "02:00:00" and args["array"] == "0-3%4"
    script = ex.get_launch_file_contents(args, "srun python -u -c 'launch'")
    assert "#SBATCH --partition=cpu" in script and ".venv/bin/activate" in script
    step = ex.pipeline[0]
    shard3 = step.shard_config(3)
    assert shard3.first_slot == 75 and shard3.episodes == 25 and shard3.dataset_root().name == "shard-00003"


_CMD = [
    sys.executable,
    "-m",
    "dataset_builder.record",
    "--tasks",
    "pick",
    "--episodes",
    "4",
    "--workers",
    "2",
    "--shard_size",
    "1",
    "--seed",
    "20",
]


@pytest.mark.parametrize("whole_group", [True, False], ids=["group", "parent-only"])
def test_sigkill_then_rerun_gives_exactly_n_episodes_without_gaps(tmp_path, whole_group):
    """SIGKILL of the recorder and its workers, or of the recorder alone (its workers live on, orphaned,
    and must stop at their next episode instead of writing beside the rerun)."""
    root = tmp_path / "ds"
    cmd = [*_CMD, "--root", str(root)]
    env = dict(os.environ)
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    shards = root.parent / f"{root.name}.shards"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:  # kill once a shard has written episodes
        if any(shards.glob("shard-*/data/*/*.parquet")):
            break
        time.sleep(0.5)
    time.sleep(2)
    if whole_group:
        os.killpg(proc.pid, signal.SIGKILL)
    else:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (root / "meta" / F.PROVENANCE_FILE).exists()  # not merged yet
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    cfg = RecordConfig(tasks="pick", episodes=4, seed=20)
    eps = _episodes(root)
    assert [e["seed"] for e in eps] == [cfg.slot_seed(k) for k in range(4)]
    # no worker of the killed recorder is left recording (an orphan stops at its next episode); datatrove's
    # Manager server process, forked by the killed recorder, lingers asleep and is cleaned up here
    deadline = time.time() + 60
    while _group_workers(proc.pid) and time.time() < deadline:
        time.sleep(0.5)
    left = _group_workers(proc.pid)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    assert not left, f"workers of the killed recorder still running after the rerun: {left}"


def _group_workers(pgid: int) -> list[int]:
    """Pids of the multiprocess pool workers in process group `pgid`."""
    found = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat[2]) == pgid and stat[0] != "Z" and b"spawn_main" in cmd:
            found.append(int(d))
    return found
