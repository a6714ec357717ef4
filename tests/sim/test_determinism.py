"""The same seed gives a bitwise identical episode in another process; another seed, another episode.

Each task runs in a fresh process twice: its states, actions, rendered frames and final MuJoCo state are
hashed, per seed. The recorder's data is these arrays, so recordings are reproducible from provenance.
"""

import subprocess
import sys

import pytest

from dataset_builder.tasks import TASKS

pytestmark = [pytest.mark.sim, pytest.mark.slow]

_DIGESTS = """
import hashlib, sys, numpy as np
from dataset_builder.episode import WorldPool, run_episode
task, seeds = sys.argv[1], [int(s) for s in sys.argv[2:]]
world = WorldPool(camera_size=64).get(task)
for seed in seeds:
    ep = run_episode(world, task, seed, record_every=4, render=True)
    h = hashlib.sha256()
    for a in (ep.states, ep.actions, ep.frames, world.d.qpos, world.d.qvel):
        h.update(np.ascontiguousarray(a).tobytes())
    print("digest", seed, ep.success, h.hexdigest())
"""


def _digests(task: str, *seeds: int) -> dict[int, tuple[str, str]]:
    proc = subprocess.run(
        [sys.executable, "-c", _DIGESTS, task, *map(str, seeds)], capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [ln.split()[1:] for ln in proc.stdout.splitlines() if ln.startswith("digest ")]
    return {int(seed): (success, digest) for seed, success, digest in rows}


@pytest.mark.parametrize("task", sorted(t.value for t in TASKS))
def test_same_seed_same_episode_across_processes_other_seed_other_episode(task):
    first, second = _digests(task, 3, 4), _digests(task, 3, 4)
    assert sorted(first) == [3, 4]
    assert first == second  # the same seeds in two processes: bitwise the same episodes
    assert first[3][1] != first[4][1]  # another seed: another episode
