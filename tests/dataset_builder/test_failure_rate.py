"""`--failure_rate`: its checks, which slots record failures, and the recorder's choice among a slot's tries.

No simulator here: the tries are stand-ins for `run_episode`'s episodes (tests/sim/test_failures.py runs
the real ones).
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from dataset_builder.faults import FAULT_RANGES, FaultKind, draw_fault
from dataset_builder.language.schema import FailurePhase, Result, Task
from dataset_builder.provenance import _record_config, comparable_settings
from dataset_builder.record import RecordConfig, main
from dataset_builder.recorder import RecordSummary, _record_slot


@pytest.mark.parametrize("value", ["-0.1", "1.5", "nan", "lots"])
def test_a_bad_failure_rate_is_one_line_and_exit_2(value, capsys, tmp_path):
    assert main([f"--failure_rate={value}", "--tasks=pick", f"--root={tmp_path / 'ds'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "failure_rate" in err[0] and "Traceback" not in err[0], err
    assert not (tmp_path / "ds").exists()


def test_failure_slots_are_drawn_from_the_slot_seed_at_the_share_asked():
    cfg = RecordConfig(tasks="pick", episodes=4000, failure_rate=0.3)
    picked = [cfg.failure_slot(k) for k in cfg.slots()]
    assert 0.27 < sum(picked) / len(picked) < 0.33
    shard = RecordConfig(tasks="pick", episodes=100, first_slot=1200, failure_rate=0.3)
    assert [shard.failure_slot(k) for k in shard.slots()] == picked[1200:1300]  # shards and resumes agree
    assert not any(RecordConfig(tasks="pick", episodes=500).failure_slot(k) for k in range(500))
    assert all(RecordConfig(tasks="pick", episodes=50, failure_rate=1.0).failure_slot(k) for k in range(50))


def test_faults_are_drawn_per_seed_from_each_task_s_kinds():
    for task in Task:
        drawn = {draw_fault(task, seed) for seed in range(200)}
        assert {f.kind for f in drawn} == set(FAULT_RANGES[task])  # every kind of the task is drawn
        assert draw_fault(task, 7) == draw_fault(task, 7)
        for f in drawn:
            lo, hi = FAULT_RANGES[task][f.kind]
            assert lo <= f.amount <= hi
    with pytest.raises(ValueError, match="twist_short"):
        draw_fault(Task.PICK, 0, FaultKind.TWIST_SHORT)


def test_provenance_names_a_failure_rate_only_where_there_is_one():
    assert "failure_rate" not in _record_config(RecordConfig(tasks="pick"))
    assert _record_config(RecordConfig(tasks="pick", failure_rate=0.2))["failure_rate"] == 0.2
    old = _record_config(RecordConfig(tasks="pick"))  # as a recording from before failures reads back
    assert comparable_settings(old) == comparable_settings(vars(RecordConfig(tasks="pick")))
    assert comparable_settings(old) != comparable_settings(vars(RecordConfig(tasks="pick", failure_rate=0.2)))


@dataclass
class _Try:
    """What a stand-in try ended as."""

    success: bool
    failure: tuple | None = None
    reason: str = ""
    fault: object = None


def _slot(monkeypatch, tries: list[_Try], rate: float, attempts: int = 3):
    """Runs `_record_slot` on slot 0 with `tries` as the episodes; returns (chosen, faults given, summary)."""
    from dataset_builder import episode

    given, left = [], list(tries)

    def run_episode(world, task, seed, choices, record_every=1, condition="standard", fault=None):
        given.append(fault)
        return left.pop(0)

    class Worlds:
        def for_episode(self, *a):
            return None

    monkeypatch.setattr(episode, "run_episode", run_episode)
    cfg = RecordConfig(tasks="pick", episodes=1, failure_rate=rate, max_attempts=attempts)
    summary = RecordSummary(root=None)
    return _record_slot(cfg, 0, Worlds(), cfg.choices(), summary), given, summary


FAIL = _Try(False, (FailurePhase.CARRY, Result.DROPPED))
OK, UNNAMED = _Try(True), _Try(False, None, "planning failed")


def test_a_success_slot_takes_its_first_success_and_gives_no_fault(monkeypatch):
    chosen, given, _ = _slot(monkeypatch, [UNNAMED, OK, OK], rate=0.0)
    assert chosen is OK and given == [None, None]


def test_a_failure_slot_retries_faults_that_did_not_matter_and_keeps_the_failure(monkeypatch):
    chosen, given, summary = _slot(monkeypatch, [OK, UNNAMED, FAIL], rate=1.0)
    assert chosen is FAIL and all(f is not None for f in given) and len(given) == 3
    assert summary.failed == {"pick/carry": 1} and len(summary.failures) == 2


def test_a_failure_slot_whose_faults_never_mattered_records_its_last_success(monkeypatch):
    chosen, given, summary = _slot(monkeypatch, [OK, OK, OK], rate=1.0)
    assert chosen is OK and len(given) == 3 and not summary.failed and not summary.skipped
    late = _Try(True, reason="the last success")
    chosen, _, summary = _slot(monkeypatch, [OK, late, UNNAMED], rate=1.0)
    assert chosen is late and not summary.skipped
    chosen, _, summary = _slot(monkeypatch, [UNNAMED, UNNAMED, UNNAMED], rate=1.0)
    assert chosen is None and summary.skipped == [0]
