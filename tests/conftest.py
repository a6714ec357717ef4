"""Test-wide environment, example tags, the local Hub stand-in, and the `sim` marker of recording tests.

The environment (offline hub, private caches, headless rendering, one thread) is set before anything
imports mujoco, torch or huggingface_hub (pytest imports conftest first).
"""

import hashlib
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


@pytest.fixture
def fake_hub(tmp_path, monkeypatch):
    """A running FakeHub (tests/fakehub) with huggingface_hub pointed at it; stopped at teardown."""
    from fakehub.server import running_fake_hub

    with running_fake_hub(tmp_path / "hub", monkeypatch) as hub:
        yield hub


@pytest.fixture
def no_backoff(monkeypatch):
    """huggingface_hub retries 5xx answers with 1+2+4+8+8 s of sleep: keep the retries, skip the sleeps."""
    import time

    from huggingface_hub.utils import _http

    class _Time:
        def __getattr__(self, name):
            return getattr(time, name)

        @staticmethod
        def sleep(_seconds):
            pass

    monkeypatch.setattr(_http, "time", _Time())


@pytest.fixture
def file_hashes():
    """Factory: ``file_hashes(root)`` -> {path below root: sha256} of every file below ``root``."""

    def hashes(root) -> dict[str, str]:
        return {
            p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in root.rglob("*")
            if p.is_file()
        }

    return hashes
