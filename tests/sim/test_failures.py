"""Failure episodes in the simulator: every failure phase is reached by a fault and read from the state.

Each case is one seeded episode with a fault of a given kind (its amount drawn from the seed as the
recorder draws it); the seeds were found with bench/failure_faults.py and are pinned here. What the test
checks is what the simulator shows, read by `failure_reading` (which never sees the fault): the phase,
the object's result, the failure tags and their sentence. A fault that did not matter gives a success
with a success's tags, and an episode without a fault is the episode of the recorder without failures.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from dataset_builder.episode import WorldPool, run_episode
from dataset_builder.faults import FaultKind, draw_fault
from dataset_builder.language import generate, parse
from dataset_builder.language.schema import is_failure, validate_tags

pytestmark = pytest.mark.sim

# (task, seed, fault kind) -> (phase, result), one per failure phase (bench/failure_faults.py).
CASES = {
    ("pick", 0, FaultKind.EARLY_CLOSE): ("grasp", "in place"),
    ("pick", 0, FaultKind.CARRY_RELEASE): ("carry", "dropped"),
    ("exchange", 1, FaultKind.LATE_CLOSE): ("handover", "dropped"),
    ("open", 1, FaultKind.PLACE_SHORT): ("release", "on the saucepan"),
    ("twist", 0, FaultKind.TWIST_SHORT): ("twist", "in place"),
    ("pour", 0, FaultKind.POUR_SHALLOW): ("pour", "not poured"),
}


@pytest.fixture(scope="module")
def worlds():
    pool = WorldPool(camera_size=32)
    yield pool
    pool.close()


def _marks(case):
    task, _, kind = case
    slow = task in ("pour", "exchange", "open")  # 5-15 s of simulation each
    return pytest.param(case, id=f"{task}-{kind.value}", marks=[pytest.mark.slow] if slow else [])


@pytest.mark.parametrize("case", [_marks(c) for c in CASES])
def test_each_failure_phase_is_reached_and_read_from_the_state(case, worlds):
    task, seed, kind = case
    phase, result = CASES[case]
    ep = run_episode(worlds.get(task), task, seed, render=False, fault=draw_fault(task, seed, kind))
    assert not ep.success and ep.failure is not None, ep.reason
    assert (ep.failure[0].value, ep.failure[1].value) == (phase, result), ep.reason
    tags = validate_tags(ep.tags)
    assert is_failure(tags) and (tags["failure"], tags["result"]) == (phase, result)
    captions = generate(tags, seed=seed)
    assert all(parse(s) == tags for s in captions.sentences)
    assert len(ep.states) == len(ep.actions) > 0


def test_a_fault_that_does_not_matter_is_a_success(worlds):
    # Pick seed 3: its grasp offset (drawn from the seed) still closes both fingers on the bottle.
    fault = draw_fault("pick", 3, FaultKind.GRASP_OFFSET)
    assert np.linalg.norm(fault.offset()) > 0.02
    ep = run_episode(worlds.get("pick"), "pick", 3, render=False, fault=fault)
    assert ep.success and ep.failure is None, ep.reason
    assert not is_failure(ep.tags) and validate_tags(ep.tags) == ep.tags
    assert ep.fault == fault


def _digest(ep) -> str:
    h = hashlib.sha256()
    for a in (ep.states, ep.actions, ep.frames):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def test_without_a_fault_the_episode_is_untouched_by_the_fault_machinery(worlds, monkeypatch):
    """No fault: nothing traced, no hold at the end, no fault drawn (tests/sim/test_determinism.py: the
    same seed, the same episode; the recorder with --failure_rate 0 gives every slot fault=None)."""
    from dataset_builder import episode, faults

    plain = run_episode(worlds.get("pick"), "pick", 4, render=True, record_every=4)

    def boom(*a, **k):
        raise AssertionError("the fault machinery ran for an episode without a fault")

    monkeypatch.setattr(episode, "Trace", boom)
    monkeypatch.setattr(episode, "read_failure", boom)
    monkeypatch.setattr(episode, "_then_hold", boom)
    monkeypatch.setattr(faults, "draw_fault", boom)
    again = run_episode(worlds.get("pick"), "pick", 4, render=True, record_every=4, fault=None)
    assert plain.success and again.failure is None and _digest(plain) == _digest(again)
