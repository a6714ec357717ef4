import socket
from pathlib import Path

import httpx
import pytest
import torch
from huggingface_hub import HfApi, PyTorchModelHubMixin, RepoCard, constants, hf_hub_download
from huggingface_hub.errors import HfHubHTTPError, RepositoryNotFoundError, RevisionNotFoundError
from torch import nn

CARD = "---\nlicense: mit\ntags:\n- robotics\n---\n\n# A card\n"


class TinyCaptioner(
    nn.Module, PyTorchModelHubMixin, library_name="robodesc-test", tags=["robotics"], license="mit"
):
    def __init__(self, state_dim: int = 14, hidden: int = 8):
        super().__init__()
        self.hidden = hidden
        self.proj = nn.Linear(state_dim, hidden)


@pytest.mark.parametrize("xet", [True, False], ids=["xet-pipeline", "no-xet"])
def test_model_push_then_from_pretrained(fake_hub, monkeypatch, xet):
    # upload_folder takes a streamed pipeline when hf_xet is installed and create_commit otherwise: test both
    monkeypatch.setattr(constants, "HF_HUB_DISABLE_XET", not xet)
    torch.manual_seed(0)
    model = TinyCaptioner(hidden=6)
    model.push_to_hub("robodesc/tiny-captioner")

    again = TinyCaptioner.from_pretrained("robodesc/tiny-captioner")
    assert again.hidden == 6
    for (k, a), (_, b) in zip(model.state_dict().items(), again.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    files = fake_hub.files("robodesc/tiny-captioner")
    assert {p.name for p in files.iterdir()} == {"config.json", "model.safetensors", "README.md"}
    assert "robodesc-test" in (files / "README.md").read_text()
    assert fake_hub.unhandled == []


def test_dataset_repo_files_tags_and_downloads(fake_hub, tmp_path):
    api = HfApi()
    url = api.create_repo("robodesc/ds", repo_type="dataset", exist_ok=True)
    assert api.create_repo("robodesc/ds", repo_type="dataset", exist_ok=True) == url
    assert url == f"{fake_hub.url}/datasets/robodesc/ds"
    (tmp_path / "up" / "meta").mkdir(parents=True)
    (tmp_path / "up" / "meta" / "info.json").write_text('{"a": 1}')
    (tmp_path / "up" / "README.md").write_text(CARD)
    api.upload_folder(repo_id="robodesc/ds", folder_path=tmp_path / "up", repo_type="dataset")
    api.create_tag("robodesc/ds", tag="v3.0", repo_type="dataset")
    api.delete_file("README.md", "robodesc/ds", repo_type="dataset")  # main moves on, the tag stays

    refs = api.list_repo_refs("robodesc/ds", repo_type="dataset")
    assert [t.name for t in refs.tags] == ["v3.0"] and refs.tags[0].target_commit != refs.branches[
        0
    ].target_commit
    tree = api.list_repo_tree("robodesc/ds", repo_type="dataset", revision="v3.0", recursive=True)
    assert sorted(f.path for f in tree) == ["README.md", "meta", "meta/info.json"]
    got = hf_hub_download("robodesc/ds", "README.md", repo_type="dataset", revision="v3.0")
    assert Path(got).read_text() == CARD
    with pytest.raises(HfHubHTTPError):  # deleted on main
        hf_hub_download("robodesc/ds", "README.md", repo_type="dataset", revision="main", force_download=True)
    assert (fake_hub.files("robodesc/ds", "v3.0", repo_type="dataset") / "meta" / "info.json").is_file()

    api.delete_tag("robodesc/ds", tag="v3.0", repo_type="dataset")
    with pytest.raises(RevisionNotFoundError):
        api.delete_tag("robodesc/ds", tag="v3.0", repo_type="dataset")
    assert fake_hub.unhandled == []


def test_writes_and_private_reads_need_the_token(fake_hub):
    with pytest.raises(HfHubHTTPError) as e:
        HfApi(token=False).create_repo("robodesc/nope", repo_type="dataset")
    assert e.value.response.status_code == 401
    api = HfApi()
    api.create_repo("robodesc/secret", private=True)
    api.upload_file(path_or_fileobj=b"x", path_in_repo="w.bin", repo_id="robodesc/secret")
    with pytest.raises(RepositoryNotFoundError):
        HfApi(token=False).model_info("robodesc/secret")
    assert api.model_info("robodesc/secret").private


def test_injected_failure_answers_the_status(fake_hub):
    fake_hub.fail["create"] = 500
    with pytest.raises(HfHubHTTPError) as e:
        HfApi().create_repo("robodesc/ds", repo_type="dataset")
    assert e.value.response.status_code == 500
    assert ("POST", "create", "/api/repos/create") in fake_hub.requests


def test_no_traffic_leaves_loopback_and_the_server_stops(fake_hub):
    with pytest.raises(OSError, match="no network access"):
        socket.getaddrinfo("huggingface.co", 443)
    RepoCard(CARD).validate()  # would post to huggingface.co unpatched
    assert fake_hub.requests[-1][1] == "validate_yaml"
    HfApi().create_repo("robodesc/m")
    with pytest.raises(ValueError, match="Invalid metadata"):  # README.md commits are validated first
        HfApi().upload_file(
            path_or_fileobj=b"---\nlicense: mit\n", path_in_repo="README.md", repo_id="robodesc/m"
        )
    fake_hub.stop()
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"{fake_hub.url}/api/models/robodesc/x/refs")
