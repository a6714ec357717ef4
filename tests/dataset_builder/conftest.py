import pytest


@pytest.fixture(scope="session")
def pick_exchange_recording(tmp_path_factory):
    """A tiny dataset made by the recorder itself: 3 episodes (pick, exchange, pick)."""
    from dataset_builder.record import RecordConfig, record

    root = tmp_path_factory.mktemp("rec") / "ds"
    cfg = RecordConfig(tasks="pick,exchange", episodes=3, root=str(root), seed=5, fps=10)
    summary = record(cfg, progress=False)
    return cfg, root, summary


@pytest.fixture
def record_both_ways(tmp_path, monkeypatch):
    """Records the same episodes twice, the second time with `module.name` replaced; returns both roots.

    Call it as `record_both_ways(module, "name", replacement, tasks="pick", episodes=1)`: the roots are
    `tmp_path / "as_is"` and `tmp_path / "replaced"`.
    """
    from dataset_builder.record import RecordConfig, record

    def run(module, name, replacement, **cfg):
        cfg = {"tasks": "pick", "episodes": 1, "seed": 11, "fps": 10} | cfg
        as_is, replaced = tmp_path / "as_is", tmp_path / "replaced"
        record(RecordConfig(**cfg, root=str(as_is)), progress=False)
        with monkeypatch.context() as m:
            m.setattr(module, name, replacement)
            record(RecordConfig(**cfg, root=str(replaced)), progress=False)
        return as_is, replaced

    return run
