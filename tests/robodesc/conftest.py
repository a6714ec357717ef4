"""Session fixtures of the captioner tests: datasets made by the recorder itself, and a tiny trained model.

The environment (offline hub, private HF caches, MUJOCO_GL=egl, one thread) is set in tests/conftest.py
before anything imports mujoco or huggingface_hub. ``recorded`` steps MuJoCo (the recorder), so every test
that uses it, directly or through the fixtures below, is a ``sim`` test; a test that uses
``trained_checkpoint`` waits for a training loop and is marked ``slow`` here.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

# Fixtures that train a model before the test runs: their tests are slow.
TRAINING_FIXTURES = frozenset({"trained_checkpoint"})
# Tiny model: trains in well under a second per step on one thread.
TINY_MODEL = {"hidden": 32, "embed_dim": 16, "n_joint_steps": 16, "dropout": 0.2}
TINY_CNN = (8, 8, 16, 16)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark ``slow`` the tests that use a fixture of ``TRAINING_FIXTURES``."""
    for item in items:
        if TRAINING_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)


@dataclass(frozen=True)
class RecordedDatasets:
    """Roots of the recorded datasets (4 train, 2 val and 2 test episodes; pick and exchange)."""

    train: Path
    val: Path
    test: Path


@pytest.fixture(scope="session")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> RecordedDatasets:
    """Record 4 train + 2 val + 2 test episodes with dataset_builder.record (64 px camera: quick)."""
    from dataset_builder.record import RecordConfig, record

    base = tmp_path_factory.mktemp("robodesc_datasets")
    roots = {}
    for split, n in (("train", 4), ("val", 2), ("test", 2)):
        root = base / split
        cfg = RecordConfig(
            tasks="pick,exchange",
            episodes=n,
            root=str(root),
            repo_id=f"local/{split}",
            split=split,
            camera_size=64,
        )
        summary = record(cfg, progress=False)
        assert sum(summary.recorded.values()) == n, summary.report()
        roots[split] = root
    return RecordedDatasets(**roots)


@pytest.fixture
def dataset_copy(recorded: RecordedDatasets, tmp_path: Path):
    """Factory: a private copy of a recorded dataset (for tests that modify it)."""

    def make(split: str = "train") -> Path:
        dst = tmp_path / f"{split}_copy"
        shutil.copytree(getattr(recorded, split), dst, ignore=shutil.ignore_patterns("cache"))
        return dst

    return make


def tiny_train_config(recorded: RecordedDatasets, output_dir: Path, **overrides):
    """A TrainConfig for a few steps of the tiny model on the recorded datasets."""
    from robodesc.data import DatasetConfig
    from robodesc.models.captioner import CaptionerConfig
    from robodesc.train import TrainConfig

    model = overrides.pop("model", None) or CaptionerConfig(**TINY_MODEL)
    values = {
        "dataset": DatasetConfig(root=str(recorded.train)),
        "val_dataset": DatasetConfig(root=str(recorded.test)),
        "model": model,
        "output_dir": str(output_dir),
        "steps": 4,
        "batch_size": 4,
        "warmup_steps": 1,
        "eval_every": 2,
        "save_every": 2,
        "log_every": 1,
        "progress": False,
        "device": "cpu",
    }
    values.update(overrides)
    return TrainConfig(**values)


@pytest.fixture(scope="session")
def trained_checkpoint(recorded: RecordedDatasets, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkpoint of the tiny both-modalities model after 10 steps (for evaluate and describe tests)."""
    from robodesc.train import train

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("robodesc_trained")
    result = train(tiny_train_config(recorded, out, steps=10, lr=3e-3, eval_every=10, save_every=10))
    return result.checkpoint


@pytest.fixture(scope="session")
def evaluated(trained_checkpoint: Path, recorded: RecordedDatasets, tmp_path_factory: pytest.TempPathFactory):
    """(results, output folder) of ``robodesc.evaluate`` on the test split with ``trained_checkpoint``."""
    from robodesc.data import DatasetConfig
    from robodesc.evaluate import EvalConfig, evaluate

    out = tmp_path_factory.mktemp("robodesc_eval")
    cfg = EvalConfig(
        checkpoint=str(trained_checkpoint),
        dataset=DatasetConfig(root=str(recorded.test)),
        output_dir=str(out),
        n_passes=20,
        progress=False,
    )
    return evaluate(cfg), out


@pytest.fixture
def tiny_config(recorded: RecordedDatasets):
    """Factory: ``tiny_config(output_dir, **overrides)`` -> TrainConfig on the recorded datasets."""

    def make(output_dir: Path, **overrides):
        return tiny_train_config(recorded, output_dir, **overrides)

    return make


@pytest.fixture
def tiny_model():
    """Factory: ``tiny_model(**overrides)`` -> CaptionerConfig of the tiny test model."""
    from robodesc.models.captioner import CaptionerConfig

    def make(**overrides):
        return CaptionerConfig(**{**TINY_MODEL, "cnn_channels": TINY_CNN, **overrides})

    return make
