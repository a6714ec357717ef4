import pytest


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """A tiny dataset made by the recorder itself: 3 episodes (pick, exchange, pick)."""
    from dataset_builder.record import RecordConfig, record

    root = tmp_path_factory.mktemp("rec") / "ds"
    cfg = RecordConfig(tasks="pick,exchange", episodes=3, root=str(root), seed=5, fps=10)
    summary = record(cfg, progress=False)
    return cfg, root, summary
