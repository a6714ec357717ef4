import contextlib
import json
import os
import subprocess
import sys

import pytest

from dataset_builder import features as F
from dataset_builder.language import parse
from dataset_builder.record import RecordConfig, RecordError, main, record
from dataset_builder.root_guard import root_lock

pytestmark = pytest.mark.sim


def _load(root, repo_id="local/robodesc"):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset(repo_id, root=root, video_backend="pyav")


def test_dataset_loads_offline_with_the_schema(pick_exchange_recording):
    cfg, root, summary = pick_exchange_recording
    ds = _load(root)
    assert ds.meta.total_episodes == 3 and ds.fps == 10
    assert summary.recorded["pick"] == 2 and summary.recorded["exchange"] == 1
    feats = ds.meta.features
    for key in F.REQUIRED_KEYS:
        assert key in feats, key
    assert feats[F.OBS_STATE]["names"][0] == "left_shoulder_pan" and feats[F.OBS_STATE]["shape"] == (14,)
    assert feats[F.OBS_IMAGE]["shape"] == (128, 128, 3)
    assert ds.meta.info["robot_type"] == F.ROBOT_TYPE
    item = ds[0]
    assert tuple(item[F.OBS_IMAGE].shape) == (3, 128, 128)
    assert float(item[F.OBS_IMAGE].std()) > 0.01  # a real picture, not a blank frame


def test_each_episode_carries_tags_captions_seed_and_task_aug_rows(pick_exchange_recording):
    cfg, root, _ = pick_exchange_recording
    ds = _load(root)
    seeds = []
    for e in range(ds.meta.total_episodes):
        ep = ds.meta.episodes[e]
        first = ds[int(ep["dataset_from_index"])]
        last = ds[int(ep["dataset_to_index"]) - 1]
        tags = json.loads(first[F.TAGS])
        caps = json.loads(first[F.CAPTIONS])
        assert tags == json.loads(last[F.TAGS])
        assert len(caps) == 4 and len(set(caps)) == 4
        task = tags["task"]
        assert parse(first[F.TASK], task=task) == tags  # the canonical sentence
        for c in caps:
            assert parse(c, task=task) == tags
        rows = first[F.LANGUAGE_PERSISTENT]
        assert [r["content"] for r in rows if r["style"] == "task_aug"] == caps
        seeds.append(int(first[F.SEED]))
    assert seeds == [cfg.slot_seed(k) for k in range(3)]  # no failures: consecutive seeds, in order


def test_provenance_regenerates_an_episode(pick_exchange_recording):
    from dataset_builder.episode import WorldPool, run_episode

    cfg, root, _ = pick_exchange_recording
    prov = json.loads((root / "meta" / F.PROVENANCE_FILE).read_text())
    assert prov["versions"]["robosuite"] == "1.5.1" and prov["episodes_done"] == 3
    from dataset_builder.tasks import TASKS

    timestep = prov["scene"]["timestep"]  # per task: each runs its own physics step
    assert set(timestep) == set(prov["record_config"]["tasks_resolved"])
    assert all(timestep[t] == pytest.approx(1 / (20 * TASKS[t].substeps)) for t in timestep)
    ds = _load(root)
    ep0 = ds.meta.episodes[0]
    first = ds[int(ep0["dataset_from_index"])]
    tags = json.loads(first[F.TAGS])
    worlds = WorldPool()  # the task's own world: what the recorder used
    try:
        again = run_episode(
            worlds.get(tags["task"]),
            tags["task"],
            int(first[F.SEED]),
            record_every=prov["scene"]["record_every"],
            render=False,
        )
    finally:
        worlds.close()
    assert again.tags == tags and len(again.states) == int(ep0["length"])
    states = ds.hf_dataset.select_columns([F.OBS_STATE])[: int(ep0["length"])][F.OBS_STATE]
    assert float(abs(again.states[-1] - states[-1].numpy()).max()) == 0.0


def test_rerun_resumes_to_exactly_n_episodes(pick_exchange_recording, tmp_path):
    import shutil

    cfg, root, _ = pick_exchange_recording
    copy = tmp_path / "ds"
    shutil.copytree(root, copy)
    more = RecordConfig(tasks="pick,exchange", episodes=4, root=str(copy), seed=5, fps=10)
    summary = record(more, progress=False)
    assert summary.resumed_from == 3 and sum(summary.recorded.values()) == 1
    ds = _load(copy)
    assert ds.meta.total_episodes == 4
    seeds = [int(ds[int(ds.meta.episodes[e]["dataset_from_index"])][F.SEED]) for e in range(4)]
    assert seeds == [more.slot_seed(k) for k in range(4)]
    # asking again for 4 records nothing
    assert sum(record(more, progress=False).recorded.values()) == 0


def test_stop_ends_at_a_slot_and_a_rerun_continues(tmp_path):
    cfg = RecordConfig(tasks="pick", episodes=2, root=str(tmp_path / "ds"), seed=7, fps=10)
    asked = []
    policy = os.sched_getscheduler(0), os.sched_getparam(0)
    summary = record(cfg, progress=False, stop=lambda: asked.append(1) or len(asked) > 1)
    assert sum(summary.recorded.values()) == 1 and len(asked) == 2
    # the video encoder (SVT-AV1) must not leave the recorder at real-time priority
    assert (os.sched_getscheduler(0), os.sched_getparam(0)) == policy
    assert _load(cfg.dataset_root()).meta.total_episodes == 1
    assert sum(record(cfg, progress=False).recorded.values()) == 1
    ds = _load(cfg.dataset_root())
    seeds = [int(ds[int(ds.meta.episodes[e]["dataset_from_index"])][F.SEED]) for e in range(2)]
    assert seeds == [cfg.slot_seed(0), cfg.slot_seed(1)]


def test_a_kill_while_closing_the_files_never_records_a_slot_twice(tmp_path, monkeypatch):
    """The slots done are on record before the files are closed (killed in between, the old order left a
    readable dataset with a stale next slot, and the rerun recorded its last episode again)."""
    from lerobot.datasets import LeRobotDataset

    cfg = RecordConfig(tasks="pick", episodes=1, root=str(tmp_path / "ds"), seed=3, fps=10)

    def killed(self):
        raise KeyboardInterrupt  # the process dies while closing the files

    monkeypatch.setattr(LeRobotDataset, "finalize", killed)
    with pytest.raises(KeyboardInterrupt):
        record(cfg, progress=False)
    monkeypatch.undo()
    prov = json.loads((cfg.dataset_root() / "meta" / F.PROVENANCE_FILE).read_text())
    assert prov["next_slot"] == cfg.slots().stop
    try:
        again = sum(record(cfg, progress=False).recorded.values())
    except RecordError:  # unreadable files: refused, nothing written twice
        again = 0
    assert again == 0


def test_a_second_recorder_of_the_same_root_is_refused(tmp_path):
    cfg = RecordConfig(tasks="pick", episodes=1, root=str(tmp_path / "ds"), fps=10)
    with root_lock(cfg.dataset_root()), pytest.raises(RecordError, match="another recorder is writing"):
        record(cfg, progress=False)
    assert not cfg.dataset_root().exists()  # nothing was started


def test_existing_dataset_with_other_settings_is_refused(pick_exchange_recording):
    _, root, _ = pick_exchange_recording
    with pytest.raises(RecordError, match="other settings"):
        record(RecordConfig(tasks="pick", episodes=5, root=str(root), seed=5), progress=False)
    # the same settings but Pour's particles simulated throughout: other data
    cfg, _, _ = pick_exchange_recording
    other = RecordConfig(**{**vars(cfg), "episodes": 5, "carry_particles": False})
    with pytest.raises(RecordError, match=r"--carry_particles True \(this command: False\)"):
        record(other, progress=False)


def test_a_dataset_of_other_physics_is_neither_resumed_nor_merged(pick_exchange_recording, tmp_path):
    """Datasets recorded before the switch to Euler (no `integrator` in their provenance) were stepped by
    implicitfast: adding episodes of other physics to them is refused, and their card says which. So is
    adding to a dataset whose task was stepped at another timestep."""
    import shutil

    from cards.dataset_card import render_dataset_card
    from dataset_builder.provenance import check_same_physics

    cfg, root, _ = pick_exchange_recording
    prov = json.loads((root / "meta" / F.PROVENANCE_FILE).read_text())
    assert prov["scene"]["integrator"] == "euler"
    check_same_physics(root, prov)  # the same physics: fine
    copy = tmp_path / "old"
    shutil.copytree(root, copy)
    del prov["scene"]["integrator"]
    (copy / "meta" / F.PROVENANCE_FILE).write_text(json.dumps(prov))
    before = sorted(p.relative_to(copy) for p in copy.rglob("*"))
    again = RecordConfig(**{**vars(cfg), "episodes": 5, "root": str(copy)})
    with pytest.raises(RecordError, match=r"'implicitfast' integrator.*steps 'euler'.*Nothing was changed"):
        record(again, progress=False)
    assert sorted(p.relative_to(copy) for p in copy.rglob("*")) == before
    assert "**Physics:** MuJoCo implicitfast steps of" in render_dataset_card(copy).text
    # Nor one whose Pick was stepped at another timestep (a change of a task's substeps since).
    prov["scene"]["integrator"] = "euler"
    prov["scene"]["timestep"]["pick"] = 0.002
    (copy / "meta" / F.PROVENANCE_FILE).write_text(json.dumps(prov))
    with pytest.raises(RecordError, match=r"other physics timesteps .*'pick': \(2\.0, 3\.125\).*Nothing"):
        record(again, progress=False)
    assert sorted(p.relative_to(copy) for p in copy.rglob("*")) == before


def test_new_datasets_are_h264_and_an_av1_one_is_resumed_in_av1(
    pick_exchange_recording, tmp_path, monkeypatch
):
    """The camera codec moved from lerobot's SVT-AV1 to libx264 (dataset_builder.features): a dataset
    recorded before keeps its codec when resumed, and one in a codec we never write is refused."""
    import shutil

    from lerobot.configs import RGBEncoderConfig

    from cards.dataset_card import render_dataset_card
    from dataset_builder.record import RecordMismatchError
    from dataset_builder.validate import validate

    def codec(root):
        return json.loads((root / "meta" / "info.json").read_text())["features"][F.OBS_IMAGE]["info"]

    _, root, _ = pick_exchange_recording
    assert codec(root)["video.codec"] == "h264" and codec(root)["video.crf"] == F.CRF
    assert "| video (h264) |" in render_dataset_card(root).text
    old = tmp_path / "av1"
    with monkeypatch.context() as m:
        m.setattr(F, "encoder_for", lambda info=None: RGBEncoderConfig(vcodec=F.LEGACY_CODEC))
        record(RecordConfig(tasks="pick", episodes=1, root=str(old), seed=11, fps=10), progress=False)
    assert codec(old)["video.codec"] == "av1"
    summary = record(RecordConfig(tasks="pick", episodes=2, root=str(old), seed=11, fps=10), progress=False)
    assert summary.resumed_from == 1 and codec(old)["video.codec"] == "av1"
    report = validate(old)  # both episodes' first and last frames decode from the one AV1 file
    assert report.ok and report.episodes == 2, report.text()
    assert "| video (av1) |" in render_dataset_card(old).text
    foreign = tmp_path / "hevc"
    shutil.copytree(old, foreign)
    info = foreign / "meta" / "info.json"
    info.write_text(info.read_text().replace('"video.codec": "av1"', '"video.codec": "hevc"'))
    before = sorted(p.relative_to(foreign) for p in foreign.rglob("*"))
    with pytest.raises(RecordMismatchError, match=r"hevc.*Nothing was changed"):
        record(RecordConfig(tasks="pick", episodes=3, root=str(foreign), seed=11, fps=10), progress=False)
    assert sorted(p.relative_to(foreign) for p in foreign.rglob("*")) == before


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"tasks": "pick,fly"}, "fly"),
        ({"objects": "mug,teapot"}, "teapot"),
        ({"colors": "purple"}, "purple"),
        ({"episodes": 0}, "--episodes"),
        ({"episodes": -3}, "--episodes"),
        ({"fps": 7}, "--fps"),
        ({"split": "holdout"}, "--split"),
    ],
)
def test_bad_config_names_the_input_and_lists_valid_values(kwargs, message):
    with pytest.raises(RecordError, match=message) as err:
        RecordConfig(**kwargs)
    if "tasks" in kwargs:
        assert "pick" in str(err.value) and "exchange" in str(err.value)
    if "colors" in kwargs:
        assert "turquoise" in str(err.value)


def test_non_dataset_root_is_not_touched(tmp_path):
    root = tmp_path / "mine"
    root.mkdir()
    (root / "precious.txt").write_text("keep me")
    with pytest.raises(RecordError, match="not a robodesc dataset"):
        record(RecordConfig(episodes=1, root=str(root), tasks="pick"), progress=False)
    assert (root / "precious.txt").read_text() == "keep me" and sorted(p.name for p in root.iterdir()) == [
        "precious.txt"
    ]


def test_cli_exit_code_and_message_on_bad_input(tmp_path, capsys):
    assert main(["--tasks", "pick,fly", "--episodes", "1", "--root", str(tmp_path / "x")]) == 2
    assert "fly" in capsys.readouterr().err
    proc = subprocess.run(
        [sys.executable, "-m", "dataset_builder.record", "--episodes", "0", "--root", str(tmp_path / "y")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "--episodes" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "y").exists()


def test_dataset_card_is_rendered_from_the_dataset(pick_exchange_recording):
    from huggingface_hub import DatasetCard

    cfg, root, _ = pick_exchange_recording
    card = DatasetCard.load(root / "README.md")
    assert card.data.license == "apache-2.0" and "LeRobot" in card.data.tags
    text = card.text
    assert "| pick | 2 |" in text and "| exchange | 1 |" in text
    assert 'LeRobotDataset("local/robodesc"' in text and "mastersthesis" in text
    assert "robosuite 1.5.1" in text and "--episodes 3" in text
    assert "**Physics:** MuJoCo semi-implicit Euler steps of 2.0 ms (exchange), 3.125 ms (pick)" in text


def test_dataset_card_says_how_pours_particles_were_simulated(pick_exchange_recording, tmp_path):
    import shutil

    from cards.dataset_card import render_dataset_card
    from dataset_builder.provenance import pour_particles

    assert pour_particles(RecordConfig(tasks="pick,exchange")) is None
    assert pour_particles(RecordConfig(tasks="pour")) == {"n": 16, "carried_until_tilt": True}
    assert pour_particles(RecordConfig(tasks="pour", carry_particles=False))["carried_until_tilt"] is False
    _, root, _ = pick_exchange_recording
    assert "Pour's particles" not in render_dataset_card(root).text  # no Pour in it
    copy = tmp_path / "ds"
    shutil.copytree(root, copy)
    prov_path = copy / "meta" / "robodesc.json"
    prov = json.loads(prov_path.read_text())
    prov["scene"]["pour_particles"] = {"n": 16, "carried_until_tilt": True}
    prov_path.write_text(json.dumps(prov))
    text = render_dataset_card(copy).text
    assert "**Pour's particles:** 16 spheres per container; from the moment they" in text
    prov["scene"]["pour_particles"]["carried_until_tilt"] = False
    prov_path.write_text(json.dumps(prov))
    assert "**Pour's particles:** 16 spheres per container.\n" in render_dataset_card(copy).text


def test_image_embedding_is_skipped_only_where_no_column_holds_images(tmp_path):
    import datasets
    from lerobot.datasets import dataset_writer

    from dataset_builder.dataset_io import skip_noop_embedding

    original = dataset_writer.embed_images
    plain = datasets.Dataset.from_dict({"x": [1, 2]})
    png = tmp_path / "a.png"
    png.write_bytes(b"\x89PNG not read until embedded")
    images = datasets.Dataset.from_dict(
        {"im": [str(png)]}, features=datasets.Features({"im": datasets.Image()})
    )
    with skip_noop_embedding():
        assert dataset_writer.embed_images is not original
        assert dataset_writer.embed_images(plain) is plain  # nothing to embed: rows as they are
        embedded = dataset_writer.embed_images(images)  # a column of images: lerobot's own embedding
        assert (
            embedded is not images
            and embedded.with_format("arrow")["im"][0]["bytes"].as_py() == png.read_bytes()
        )
    assert dataset_writer.embed_images is original


def test_skipping_the_noop_embedding_writes_the_same_rows(record_both_ways):
    import pyarrow.parquet as pq

    from dataset_builder import dataset_io

    def rows(root):
        files = sorted((root / "data").rglob("*.parquet"))
        return pq.read_table(files[0]) if files else None

    skipped, full = record_both_ways(dataset_io, "skip_noop_embedding", contextlib.nullcontext)
    a, b = rows(skipped), rows(full)
    assert a is not None and a.num_rows > 10 and a.equals(b)


def test_cli_help_lists_the_flags():
    proc = subprocess.run(
        [sys.executable, "-m", "dataset_builder.record", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-500:]
    for flag in ("--tasks", "--episodes", "--root", "--seed", "--workers", "--fps", "--push_to_hub"):
        assert flag in proc.stdout
    assert "Total number of episodes" in proc.stdout


def test_flags_take_the_dashed_spelling_too():
    import draccus

    from dataset_builder.cli import error_line
    from dataset_builder.record_config import RecordCLIConfig, parse_config

    cli = parse_config(
        RecordCLIConfig,
        ["--camera-size=64", "--repo-id", "me/x", "--push-to-hub=me/x", "--max_attempts=2", "--tasks=pick"],
    )
    assert (cli.camera_size, cli.repo_id, cli.push_to_hub, cli.max_attempts) == (64, "me/x", "me/x", 2)
    assert cli.tasks == "pick"  # values keep their dashes and underscores as given
    with pytest.raises(draccus.utils.ParsingError) as err:
        parse_config(RecordCLIConfig, ["--camera-size=8"])
    assert isinstance(err.value.__cause__, RecordError) and "--camera_size" in error_line(err.value)
