"""The same seed gives a bitwise identical episode in another process; another seed, another episode.

Each task runs in a fresh process twice: its states, actions, rendered frames and final MuJoCo state are
hashed, per seed. The recorder's data is these arrays, so recordings are reproducible from provenance.
An episode with a fault drawn from its seed (`--failure_rate`) is reproducible the same way, and its
failure is read the same in every process; without a fault the digests are those of the plain call.
"""

import subprocess
import sys

import pytest

from dataset_builder.tasks import TASKS

pytestmark = [pytest.mark.sim, pytest.mark.slow]

_DIGESTS = """
import hashlib, sys, numpy as np
from dataset_builder.episode import WorldPool, run_episode
from dataset_builder.faults import draw_fault
task, kind, seeds = sys.argv[1], sys.argv[2], [int(s) for s in sys.argv[3:]]
world = WorldPool(camera_size=64).get(task)
for seed in seeds:
    if kind == "-":
        ep = run_episode(world, task, seed, record_every=4, render=True)
    else:
        fault = None if kind == "none" else draw_fault(task, seed, kind)
        ep = run_episode(world, task, seed, record_every=4, render=True, fault=fault)
    h = hashlib.sha256()
    for a in (ep.states, ep.actions, ep.frames, world.d.qpos, world.d.qvel):
        h.update(np.ascontiguousarray(a).tobytes())
    failure = "-" if ep.failure is None else "/".join(x.value for x in ep.failure).replace(" ", "_")
    print("digest", seed, ep.success, failure, h.hexdigest())
"""


def _digests(task: str, *seeds: int, kind: str = "-") -> dict[int, tuple[str, ...]]:
    proc = subprocess.run(
        [sys.executable, "-c", _DIGESTS, task, kind, *map(str, seeds)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [ln.split()[1:] for ln in proc.stdout.splitlines() if ln.startswith("digest ")]
    return {int(seed): tuple(rest) for seed, *rest in rows}


@pytest.mark.parametrize("task", sorted(t.value for t in TASKS))
def test_same_seed_same_episode_across_processes_other_seed_other_episode(task):
    first, second = _digests(task, 3, 4), _digests(task, 3, 4)
    assert sorted(first) == [3, 4]
    assert first == second  # the same seeds in two processes: bitwise the same episodes
    assert first[3][-1] != first[4][-1]  # another seed: another episode
    assert _digests(task, 3, 4, kind="none") == first  # fault=None is the episode without faults


@pytest.mark.parametrize(("task", "kind"), [("pick", "carry_release"), ("exchange", "late_close")])
def test_a_failure_episode_is_the_same_across_processes(task, kind):
    first, second = _digests(task, 0, 1, kind=kind), _digests(task, 0, 1, kind=kind)
    assert first == second
    assert any(failure != "-" for _, failure, _ in first.values())  # a failure, read alike in both
