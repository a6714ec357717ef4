import hashlib
import json

import pytest

from dataset_builder import features as F
from dataset_builder.push import PushError, main, push_dataset

pytestmark = pytest.mark.sim  # uses the recorded session dataset

REPO = "robodesc/test-push"


def test_push_then_load_back_from_the_hub(pick_exchange_recording, fake_hub, tmp_path, file_hashes):
    from lerobot.datasets import LeRobotDataset

    _, root, _ = pick_exchange_recording
    before = file_hashes(root)
    url = push_dataset(root, REPO, decode_video=False)
    assert url == f"{fake_hub.url}/datasets/{REPO}"
    assert file_hashes(root) == before  # the push only reads the dataset folder
    assert list(fake_hub.refs(REPO, "dataset")["tags"]) == ["v3.0"]

    card = (fake_hub.files(REPO, "v3.0", "dataset") / "README.md").read_text()
    assert card.startswith("---\n") and "# robodesc: pick, exchange (train)" in card  # ours, at the tag
    assert f'LeRobotDataset("{REPO}")' in card and "root=" not in card  # loads from the hub
    assert "This dataset was created using [LeRobot]" not in card  # not lerobot's generic card

    local = LeRobotDataset("local/robodesc", root=root, video_backend="pyav")
    hub = LeRobotDataset(REPO, root=tmp_path / "download", video_backend="pyav")  # downloads from the hub
    assert hub.revision == "v3.0"
    assert (
        (hub.num_episodes, hub.num_frames) == (local.num_episodes, local.num_frames) == (3, local.num_frames)
    )
    downloaded = file_hashes(tmp_path / "download")
    assert {k: v for k, v in downloaded.items() if not k.startswith(".cache/")} == {
        **{k: v for k, v in before.items() if not k.startswith("images/")},
        "README.md": hashlib.sha256(card.encode()).hexdigest(),
    }
    for e in range(local.num_episodes):
        for i in (
            int(local.meta.episodes[e]["dataset_from_index"]),
            int(local.meta.episodes[e]["dataset_to_index"]) - 1,
        ):
            a, b = local[i], hub[i]
            assert json.loads(a[F.TAGS]) == json.loads(b[F.TAGS]) and a[F.TASK] == b[F.TASK]
            for key in (F.OBS_STATE, F.ACTION, F.OBS_IMAGE, F.SEED):
                assert (a[key] == b[key]).all(), (e, i, key)
    assert fake_hub.unhandled == []


def test_failed_commit_reports_and_leaves_the_dataset_intact(
    pick_exchange_recording, fake_hub, no_backoff, capsys, file_hashes
):
    _, root, _ = pick_exchange_recording
    before = file_hashes(root)
    fake_hub.fail["commit"] = 500
    assert main([str(root), "--repo-id", REPO, "--no-video"]) == 1
    err = capsys.readouterr().err
    assert f"dataset repo {REPO}" in err and "committing files" in err and "answered 500" in err
    assert "local dataset is unchanged" in err
    assert file_hashes(root) == before
    assert fake_hub.refs(REPO, "dataset")["tags"] == {}  # never tagged: loaders do not see a partial upload
    assert sum(r[1] == "commit" for r in fake_hub.requests) > 1  # retried before giving up


def test_unreachable_hub_fails_clearly(pick_exchange_recording, fake_hub, file_hashes):
    _, root, _ = pick_exchange_recording
    before = file_hashes(root)
    fake_hub.stop()
    with pytest.raises(PushError, match=r"robodesc/test-push .* creating the repository .*ConnectError") as e:
        push_dataset(root, REPO, decode_video=False)
    assert not e.value.refused
    assert file_hashes(root) == before


def test_no_token_refuses_before_any_request(
    pick_exchange_recording, fake_hub, monkeypatch, tmp_path, capsys
):
    _, root, _ = pick_exchange_recording
    monkeypatch.delenv("HF_TOKEN")
    assert main([str(root), "--repo-id", REPO]) == 2
    assert "no Hugging Face token" in capsys.readouterr().err
    assert fake_hub.requests == []


@pytest.mark.parametrize("repo_id", ["local/robodesc", "no-namespace", "bad//id"])
def test_bad_repo_id_is_refused(pick_exchange_recording, fake_hub, repo_id):
    with pytest.raises(PushError, match="repo id") as e:
        push_dataset(pick_exchange_recording[1], repo_id)
    assert e.value.refused and fake_hub.requests == []


def test_a_folder_that_is_not_a_dataset_is_refused(fake_hub, tmp_path):
    (tmp_path / "junk").mkdir()
    with pytest.raises(PushError, match="not a LeRobotDataset") as e:
        push_dataset(tmp_path / "junk", REPO)
    assert e.value.refused and fake_hub.requests == []


# ---------------------------------------------------------------------------------- record --push_to_hub
@pytest.fixture
def record_cli(pick_exchange_recording, monkeypatch):
    """`record.main` with the recording replaced by the session dataset; returns (run, calls)."""
    from dataset_builder import record as rec

    _, root, _ = pick_exchange_recording
    calls = []

    def fake_record(cfg, progress=True):
        calls.append(cfg)
        return rec.RecordSummary(root=root)

    monkeypatch.setattr(rec, "record", fake_record)
    args = ["--tasks", "pick,exchange", "--episodes", "3", "--root", str(root), "--seed", "5"]
    return (lambda *extra: rec.main([*args, *extra])), calls


def test_record_never_uploads_by_default(record_cli, fake_hub):
    run, calls = record_cli
    assert run() == 0 and len(calls) == 1
    assert fake_hub.requests == []


def test_record_push_to_hub_uploads_after_recording(record_cli, fake_hub, capsys):
    from dataset_builder.record import RecordConfig

    run, calls = record_cli
    assert run("--push_to_hub", REPO) == 0
    assert type(calls[0]) is RecordConfig  # the upload target is not part of the recording's provenance
    assert f"uploaded to {fake_hub.url}/datasets/{REPO}" in capsys.readouterr().out
    assert "v3.0" in fake_hub.refs(REPO, "dataset")["tags"]


def test_record_push_failure_keeps_the_recording(
    pick_exchange_recording, record_cli, fake_hub, no_backoff, capsys, file_hashes
):
    _, root, _ = pick_exchange_recording
    before = file_hashes(root)
    fake_hub.fail["preupload"] = 503
    run, _ = record_cli
    assert run("--push_to_hub", REPO) == 3
    err = capsys.readouterr().err
    assert "answered 503" in err and f"The recording at {root} is complete and kept" in err
    assert f"python -m dataset_builder.push {root} --repo-id {REPO}" in err
    assert file_hashes(root) == before


def test_record_push_to_hub_without_token_stops_before_recording(record_cli, fake_hub, monkeypatch, capsys):
    monkeypatch.delenv("HF_TOKEN")
    run, calls = record_cli
    assert run("--push_to_hub", REPO) == 2
    assert calls == [] and "nothing was recorded" in capsys.readouterr().err


def test_an_incomplete_dataset_is_refused_not_repaired_from_the_hub(
    pick_exchange_recording, fake_hub, tmp_path, file_hashes
):
    import shutil

    root = tmp_path / "ds"
    shutil.copytree(pick_exchange_recording[1], root)
    push_dataset(root, REPO, decode_video=False)  # the Hub now holds the complete dataset
    (root / "data" / "chunk-000" / "file-000.parquet").unlink()
    before, n_requests = file_hashes(root), len(fake_hub.requests)
    with pytest.raises(PushError, match="is incomplete") as e:
        push_dataset(root, REPO, decode_video=False)
    assert e.value.refused and len(fake_hub.requests) == n_requests  # lerobot did not fetch the missing file
    assert file_hashes(root) == before
