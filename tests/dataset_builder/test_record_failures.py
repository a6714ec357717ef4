"""Recordings with `--failure_rate`: failures written honestly, listed, selectable; else nothing changes."""

from __future__ import annotations

import hashlib
import json

import pytest
from recording_seeds import mixed_failure_seed

from dataset_builder import faults
from dataset_builder.language import parse
from dataset_builder.language.schema import is_failure, validate_tags
from dataset_builder.outcomes import OUTCOMES_FILE, episode_tags, success_episodes
from dataset_builder.record import RecordConfig, record
from dataset_builder.validate import validate

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    seed = mixed_failure_seed(0.5, 3)
    cfg = RecordConfig(tasks="pick", episodes=3, seed=seed, fps=10, camera_size=64, failure_rate=0.5,
                       root=str(tmp_path_factory.mktemp("fail") / "ds"))  # fmt: skip
    return cfg, record(cfg, progress=False)


def test_failure_slots_hold_failures_and_the_rest_successes(mixed):
    cfg, summary = mixed
    root = summary.root
    tags = episode_tags(root)
    assert len(tags) == 3
    for e, t in tags.items():
        assert validate_tags(t) == t
        if not cfg.failure_slot(e):
            assert not is_failure(t)  # a success slot never records a failure
    failed = [e for e, t in tags.items() if is_failure(t)]
    assert sum(summary.failed.values()) == len(failed)
    assert success_episodes(root) == [e for e in sorted(tags) if e not in failed]
    rep = validate(root, decode_video=False)
    assert rep.ok, rep.text()
    assert sum(sum(m.values()) for m in rep.failures.values()) == len(failed)


def test_failures_are_listed_described_and_successes_selectable(mixed):
    from lerobot.datasets import LeRobotDataset

    _, summary = mixed
    root = summary.root
    tags = episode_tags(root)
    listed = (
        json.loads((root / "meta" / OUTCOMES_FILE).read_text())
        if any(map(is_failure, tags.values()))
        else None
    )
    if listed is None:
        pytest.skip("every failure slot's faults happened not to matter")
    ok = listed["success"]
    ds = LeRobotDataset("local/robodesc", root=root, episodes=ok, video_backend="pyav")
    assert sorted({int(i) for i in ds.hf_dataset["episode_index"]}) == ok
    card = (root / "README.md").read_text()
    assert "### Failure episodes" in card and OUTCOMES_FILE in card
    for e in listed["failed"]:
        task_sentence = next(r for r in LeRobotDataset("local/robodesc", root=root, episodes=[e],
                                                         video_backend="pyav"))["task"]  # fmt: skip
        assert parse(task_sentence) == tags[e] and " tried to " in task_sentence


def _files(root):
    skip = {"README.md", "robodesc.json"}  # they name the root
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name not in skip}  # fmt: skip


def test_a_recording_without_failures_never_draws_a_fault(record_both_ways):
    def boom(*a, **k):
        raise AssertionError("a fault was drawn for a recording without failures")

    as_is, replaced = record_both_ways(faults, "draw_fault", boom)
    assert _files(as_is) == _files(replaced)
    assert not (as_is / "meta" / OUTCOMES_FILE).exists()
    prov = json.loads((as_is / "meta" / "robodesc.json").read_text())
    assert "failure_rate" not in prov["record_config"]
