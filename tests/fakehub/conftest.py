import pytest

from fakehub.server import running_fake_hub


@pytest.fixture
def fake_hub(tmp_path, monkeypatch):
    """A running FakeHub with the huggingface_hub client pointed at it; stopped at teardown."""
    with running_fake_hub(tmp_path / "hub", monkeypatch) as hub:
        yield hub
