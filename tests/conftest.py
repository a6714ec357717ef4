"""Test-wide environment, shared example tags, and the `sim` marker of every test on a recorded dataset.

The environment (offline hub, private caches, headless rendering, one thread) is set before anything
imports mujoco, torch or huggingface_hub (pytest imports conftest first).
"""

import os
import tempfile

import pytest

_TMP = tempfile.mkdtemp(prefix="robodesc-tests-")
os.environ["HF_HUB_OFFLINE"] = "1"  # an incomplete local root must never try the network
os.environ["HF_HOME"] = os.path.join(_TMP, "hf")
os.environ["HF_DATASETS_CACHE"] = os.path.join(_TMP, "hf", "datasets")
os.environ["HF_LEROBOT_HOME"] = os.path.join(_TMP, "lerobot")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("SVT_LOG", "1")

import tag_examples  # noqa: E402  (tests/ is on sys.path: this conftest's folder)

# Fixtures that record a dataset with the simulator (directly, or through a fixture that does): a test
# that uses one steps MuJoCo, however it is written.
RECORDING_FIXTURES = frozenset({"recorded", "pick_exchange_recording", "record_both_ways"})


def pytest_collection_modifyitems(config, items):
    """Marks `sim` every test that uses a recording fixture (fixture closures include their dependencies)."""
    for item in items:
        if RECORDING_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.sim)


@pytest.fixture
def example_tags() -> dict[str, dict]:
    """One valid tag set per task (`tests/tag_examples.py`), keyed by task name."""
    return {task: dict(tags) for task, tags in tag_examples.BY_TASK.items()}
