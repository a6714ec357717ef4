"""Recordings with `--language false`: a policy rollout's dataset, its task the intended instruction."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from recording_seeds import mixed_failure_seed

from dataset_builder import features as F
from dataset_builder.language import is_failure
from dataset_builder.outcomes import OUTCOMES_FILE, episode_tags, outcomes
from dataset_builder.record import RecordConfig, main, record
from dataset_builder.rollout import (
    OUTCOME_KEYS,
    OUTCOME_LINES,
    instruction,
    read_instruction,
    rollout_outcomes,
)
from dataset_builder.validate import validate

pytestmark = pytest.mark.sim


def _cfg(root, **kw) -> dict:
    seed = mixed_failure_seed(0.5, 3, split="test")
    fixed = {"tasks": "pick", "episodes": 3, "seed": seed, "fps": 10, "camera_size": 32}
    return fixed | {"failure_rate": 0.5, "split": "test", "root": str(root)} | kw


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """The same slots recorded without language and with it: (rollout root, labeled root)."""
    base = tmp_path_factory.mktemp("rollout")
    for name, language in (("rollout", False), ("labeled", True)):
        record(RecordConfig(**_cfg(base / name, language=language)), progress=False)
    return base / "rollout", base / "labeled"


def _episodes(root):
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/robodesc", root=root, video_backend="pyav")
    out = {}
    for e in range(ds.meta.total_episodes):
        ep = ds.meta.episodes[e]
        a, b = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
        rows = ds.hf_dataset.select_columns([F.OBS_STATE, "task_index"])[a:b]
        out[e] = {"task": ds[a]["task"], "states": np.stack([np.asarray(s) for s in rows[F.OBS_STATE]])}
    return ds, out


def test_a_rollout_has_no_language_and_its_task_is_the_intended_instruction(both):
    rollout, labeled = both
    ds, episodes = _episodes(rollout)
    for key in (F.TAGS, F.CAPTIONS, F.LANGUAGE_PERSISTENT, F.LANGUAGE_EVENTS):
        assert key not in ds.meta.features
    assert not (rollout / "meta" / "robodesc_language.jsonl").exists()
    assert (
        json.loads((rollout / "meta" / F.PROVENANCE_FILE).read_text())["record_config"]["language"] is False
    )
    assert "language" not in json.loads((labeled / "meta" / F.PROVENANCE_FILE).read_text())["record_config"]
    _, same = _episodes(labeled)
    truth = episode_tags(labeled)
    assert len(episodes) == len(truth) == 3
    for e, ep in episodes.items():
        np.testing.assert_array_equal(ep["states"], same[e]["states"])  # the same episodes
        intended = read_instruction(ep["task"])
        assert ep["task"] == instruction(intended)
        if is_failure(truth[e]):  # the tags it would have had: its own without the outcome, as a success
            assert {k: v for k, v in truth[e].items() if k not in OUTCOME_KEYS}.items() <= intended.items()
        else:
            assert intended == truth[e] and ep["task"] == same[e]["task"]
    # the simulator's check is kept, always, and says what the labeled recording's tags say
    listed = json.loads((rollout / "meta" / OUTCOMES_FILE).read_text())
    assert listed == outcomes(truth) == outcomes(rollout_outcomes(rollout))


def test_validate_and_the_card_accept_a_rollout_and_catch_a_wrong_outcomes_file(both, tmp_path):
    rollout, _ = both
    rep = validate(rollout)
    assert rep.ok and rep.unlabeled, rep.text()
    assert "unlabeled" in rep.text()
    card = (rollout / "README.md").read_text()
    assert "**Unlabeled (`--language false`):**" in card and "annotation.tags" not in card
    bad = tmp_path / "bad"
    shutil.copytree(rollout, bad)
    listed = json.loads((bad / "meta" / OUTCOMES_FILE).read_text())
    listed["failed"], listed["success"] = listed["success"], listed["failed"]
    (bad / "meta" / OUTCOMES_FILE).write_text(json.dumps(listed))
    problems = " ".join(m for _, m in validate(bad, decode_video=False).problems)
    assert "does not list the episodes whose tags say they failed" in problems
    (bad / "meta" / OUTCOME_LINES).write_text("")
    problems = " ".join(m for _, m in validate(bad, decode_video=False).problems)
    assert f"no line in meta/{OUTCOME_LINES}" in problems


def test_a_rollout_resumes_and_refuses_a_command_with_language(both, tmp_path, capsys):
    rollout, _ = both
    root = tmp_path / "more"
    shutil.copytree(rollout, root)
    args = [f"--{k}={v}" for k, v in _cfg(root).items()]
    assert main([*args, "--language=true"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--language False (this command: True)" in err[0], err
    record(RecordConfig(**_cfg(root, episodes=4, language=False)), progress=False)
    lines = rollout_outcomes(root)
    assert len(lines) == 4 and json.loads((root / "meta" / OUTCOMES_FILE).read_text()) == outcomes(lines)
    assert validate(root, decode_video=False).ok


@pytest.mark.slow
def test_a_sharded_rollout_is_the_one_process_rollout(both, tmp_path):
    from dataset_builder.distributed import record_sharded

    rollout, _ = both
    sharded = RecordConfig(**_cfg(tmp_path / "merged", language=False, workers=2, shard_size=2))
    merged = record_sharded(sharded, progress=False)
    (_, one), (_, many) = _episodes(rollout), _episodes(merged)
    assert [e["task"] for e in one.values()] == [e["task"] for e in many.values()]
    for e in one:
        np.testing.assert_array_equal(one[e]["states"], many[e]["states"])
    assert rollout_outcomes(merged) == rollout_outcomes(rollout)
    assert not (merged / "meta" / "robodesc_language.jsonl").exists()
    assert validate(merged, decode_video=False).ok


def test_features_without_language_lack_only_the_labels():
    assert F.features(64) == F.features(64, language=True)
    assert set(F.features(64)) - set(F.features(64, language=False)) == {F.TAGS, F.CAPTIONS}
