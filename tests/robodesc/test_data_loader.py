"""The dataset loader: episode index, items per modality, region cache, errors on bad datasets."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
import torch

from dataset_builder.features import CAPTIONS, OBS_IMAGE, OBS_STATE, TAGS
from robodesc.constants import (
    BATCH_CAPTION,
    BATCH_IMAGES,
    BATCH_JOINTS,
    BATCH_REGIONS,
    BATCH_TAGS,
    BATCH_TOKENS,
)
from robodesc.data import (
    BATCH_EPISODE,
    BATCH_REFERENCES,
    CaptionDataset,
    DataNeeds,
    DatasetConfig,
    DatasetFormatError,
    EpisodeIndex,
    EpochBatchSampler,
    build_vocabulary,
    collate,
    resample_joints,
)
from robodesc.data import cache as cache_module
from robodesc.data.vocab import tokenize
from robodesc.models.captioner import CaptionerConfig


@pytest.fixture(scope="module")
def index(recorded) -> EpisodeIndex:
    return EpisodeIndex.load(DatasetConfig(root=str(recorded.train)))


@pytest.fixture(scope="module")
def lerobot_ds(recorded):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset("local/train", root=recorded.train, video_backend="pyav")


def test_index_reads_captions_tags_and_traces(index, lerobot_ds):
    assert len(index) == 4
    for i in range(len(index)):
        ep = lerobot_ds.meta.episodes[index.episode_ids[i]]
        first, last = lerobot_ds[ep["dataset_from_index"]], lerobot_ds[ep["dataset_to_index"] - 1]
        refs = index.captions(i)
        assert refs[0] == first["task"] and refs[1:] == json.loads(first[CAPTIONS])
        assert len(refs) == 5
        assert json.loads(index.tags[i]) == json.loads(first[TAGS])
        trace = index.joints(i)
        assert trace.shape == (ep["length"], 14)
        assert torch.equal(trace[0], first[OBS_STATE]) and torch.equal(trace[-1], last[OBS_STATE])


def test_frames_are_the_first_and_last_frame(index, lerobot_ds):
    for i in (0, len(index) - 1):
        ep = lerobot_ds.meta.episodes[index.episode_ids[i]]
        frames = index.frames(i)
        assert frames.dtype == torch.uint8 and frames.shape == (2, 3, 64, 64)
        for j, row in enumerate((ep["dataset_from_index"], ep["dataset_to_index"] - 1)):
            expected = (lerobot_ds[row][OBS_IMAGE] * 255).round().to(torch.uint8)
            assert torch.equal(frames[j], expected)


def test_resample_joints_keeps_endpoints_and_pads_with_last_state():
    trace = torch.arange(30, dtype=torch.float32).reshape(10, 3)
    out = resample_joints(trace, 64)
    assert out.shape == (64, 3)
    assert torch.equal(out[0], trace[0]) and torch.allclose(out[-1], trace[-1])
    assert torch.all(out[1:, 0] >= out[:-1, 0])  # monotone input stays monotone
    padded = resample_joints(trace, 16, "pad")
    assert torch.equal(padded[:10], trace) and torch.equal(padded[10:], trace[-1].expand(6, 3))
    assert torch.equal(resample_joints(trace, 4, "pad"), trace[:4])
    assert torch.equal(resample_joints(trace[:1], 5), trace[:1].expand(5, 3))


@pytest.mark.parametrize(
    ("modality", "backbone", "image_key"),
    [
        ("control", "efficientnet_lite0", None),
        ("image", "efficientnet_lite0", BATCH_REGIONS),
        ("both", "efficientnet_lite0", BATCH_REGIONS),
        ("both", "cnn", BATCH_IMAGES),
    ],
)
def test_items_hold_what_the_model_needs(index, modality, backbone, image_key):
    vocab = build_vocabulary(index)
    cfg = CaptionerConfig(modality=modality, backbone=backbone, vocab_size=len(vocab), grounded=False)
    ds = CaptionDataset(index, DataNeeds.of(cfg), vocab, progress=False)
    assert len(ds) == 5 * len(index)  # canonical + 4 paraphrases per episode
    batch = collate([ds[k] for k in range(6)])
    assert batch[BATCH_JOINTS].shape == (6, cfg.n_joint_steps, 14)
    assert batch[BATCH_TOKENS].shape == (6, cfg.max_len) and batch[BATCH_TOKENS].dtype == torch.long
    assert batch[BATCH_CAPTION][:5] == index.captions(0) and batch[BATCH_EPISODE][5] == index.episode_ids[1]
    assert batch[BATCH_REFERENCES][0] == index.captions(0)
    assert json.loads(batch[BATCH_TAGS][0])["task"] in ("pick", "exchange")
    assert vocab.decode(batch[BATCH_TOKENS][0].tolist()) == " ".join(tokenize(index.captions(0)[0]))
    present = {BATCH_REGIONS, BATCH_IMAGES} & set(batch)
    assert present == ({image_key} if image_key else set())
    if image_key == BATCH_REGIONS:
        assert batch[BATCH_REGIONS].shape == (6, 50, 1280) and batch[BATCH_REGIONS].dtype == torch.float32
    if image_key == BATCH_IMAGES:
        assert batch[BATCH_IMAGES].shape == (6, 2, 3, 128, 128)  # 64 px frames resized to the model's size
        assert float(batch[BATCH_IMAGES].min()) >= 0.0 and float(batch[BATCH_IMAGES].max()) <= 1.0


def test_grounded_items_carry_crops_geometry_open_tokens_and_role_targets(index):
    from dataset_builder.language.roles import ROLES, role_values, roles_of
    from robodesc.constants import BATCH_GEOMETRY, BATCH_HELD, BATCH_ROLES, BATCH_TARGET, BATCH_WHITE
    from robodesc.data.dataset import open_sentence

    vocab = build_vocabulary(index, open_slots=True)
    assert "<object>" in vocab and "mug" not in vocab
    cfg = CaptionerConfig(vocab_size=len(vocab))
    ds = CaptionDataset(index, DataNeeds.of(cfg), vocab, progress=False)
    batch = collate([ds[k] for k in range(0, 10, 5)])  # the canonical sentence of episodes 0 and 1
    assert batch[BATCH_JOINTS].shape == (2, cfg.n_joint_steps, 28)
    torch.testing.assert_close(batch[BATCH_JOINTS][0, :, :14], ds.trace(0)[:, :14])
    assert batch[BATCH_HELD].dtype == torch.uint8 and batch[BATCH_HELD].shape == (2, 3, 40, 40)
    assert batch[BATCH_TARGET].shape == (2, 3, 48, 48) and batch[BATCH_WHITE].shape == (2, 3)
    assert batch[BATCH_GEOMETRY].shape[0] == 2
    for b, i in enumerate((0, 1)):
        tags = json.loads(index.tags[i])
        opened = open_sentence(index.captions(i)[0], index.tags[i])
        assert vocab.decode(batch[BATCH_TOKENS][b].tolist()) == " ".join(tokenize(opened))
        roles = roles_of(tags)
        for j, role in enumerate(ROLES):
            want = role_values(role).index(roles[role]) if role in roles else -1
            assert int(batch[BATCH_ROLES][b, j]) == want


def test_caption_choices_and_per_episode(index):
    cfg = CaptionerConfig(modality="control")
    needs = DataNeeds.of(cfg)
    assert len(CaptionDataset(index, needs, captions="canonical")) == len(index)
    assert len(CaptionDataset(index, needs, captions="paraphrases")) == 4 * len(index)
    per_episode = CaptionDataset(index, needs, per_episode=True)
    assert [per_episode[k][BATCH_CAPTION] for k in range(len(index))] == index.tasks
    assert BATCH_TOKENS not in per_episode[0]  # no vocabulary: inference items


def test_region_cache_is_built_once_beside_the_dataset(dataset_copy, monkeypatch):
    root = dataset_copy("train")
    index = EpisodeIndex.load(DatasetConfig(root=str(root)))
    needs = DataNeeds.of(CaptionerConfig())
    first = CaptionDataset(index, needs, progress=False).regions
    fingerprint = cache_module.dataset_fingerprint(root / "meta")
    path = root / "cache" / "robodesc" / f"efficientnet_lite0_160px-{fingerprint}.safetensors"
    assert path.is_file()
    assert first.shape == (4, 50, 1280) and first.dtype == torch.float16

    # Same as running the backbone directly on the episode's two frames.
    from robodesc.data.regions import EfficientNetLite0Regions

    direct = EfficientNetLite0Regions().extract(index.frames(2)).reshape(50, 1280)
    torch.testing.assert_close(first[2].float(), direct, atol=2e-2, rtol=1e-2)

    # A second load reads the file: the backbone is not built again.
    def boom(*args, **kwargs):
        raise AssertionError("the backbone must not run when the cache is valid")

    monkeypatch.setattr("robodesc.data.regions.EfficientNetLite0Regions", boom)
    again = CaptionDataset(index.with_episodes([3, 1]), needs, progress=False).regions
    assert torch.equal(again, first[[3, 1]])


def test_cache_is_invalidated_when_the_dataset_changes(dataset_copy):
    root = dataset_copy("train")
    before = cache_module.dataset_fingerprint(root / "meta")
    index = EpisodeIndex.load(DatasetConfig(root=str(root)))
    old_path = cache_module.cache_path(index, "frames_64px")
    cache_module.load_frames(index, progress=False)
    info = root / "meta" / "info.json"
    info.write_text(
        json.dumps(json.loads(info.read_text()), indent=2, sort_keys=True)
    )  # same dataset, new bytes
    after = cache_module.dataset_fingerprint(root / "meta")
    assert after != before
    new_path = cache_module.cache_path(EpisodeIndex.load(DatasetConfig(root=str(root))), "frames_64px")
    assert new_path != old_path and old_path.is_file() and not new_path.exists()


def test_missing_feature_is_named(dataset_copy):
    root = dataset_copy("test")
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    del info["features"][TAGS]
    info_path.write_text(json.dumps(info))
    with pytest.raises(DatasetFormatError, match=rf"{root}.*{TAGS}"):
        EpisodeIndex.load(DatasetConfig(root=str(root)))


def test_missing_or_foreign_root_is_named(tmp_path):
    with pytest.raises(DatasetFormatError, match="does not exist"):
        EpisodeIndex.load(DatasetConfig(root=str(tmp_path / "nowhere")))
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetFormatError, match="not a LeRobotDataset"):
        EpisodeIndex.load(DatasetConfig(root=str(tmp_path / "empty")))
    with pytest.raises(ValueError, match="root"):
        DatasetConfig()


def test_episode_selection(recorded):
    index = EpisodeIndex.load(DatasetConfig(root=str(recorded.train), episodes=[2, 0]))
    full = EpisodeIndex.load(DatasetConfig(root=str(recorded.train)))
    assert index.episode_ids == [2, 0] and index.tasks == [full.tasks[2], full.tasks[0]]
    assert torch.equal(index.joints(0), full.joints(2))
    with pytest.raises(DatasetFormatError, match="episodes 0..3"):
        EpisodeIndex.load(DatasetConfig(root=str(recorded.train), episodes=[7]))


def test_epoch_batch_sampler_is_deterministic_and_resumable():
    full = list(EpochBatchSampler(23, 4, seed=5, epoch=1))
    assert len(full) == 5 and all(len(b) == 4 for b in full)
    assert full == list(EpochBatchSampler(23, 4, seed=5, epoch=1))
    assert full != list(EpochBatchSampler(23, 4, seed=5, epoch=2))
    assert list(EpochBatchSampler(23, 4, seed=5, epoch=1, start_batch=3)) == full[3:]
    ranks = [list(EpochBatchSampler(23, 2, seed=5, epoch=1, rank=r, world_size=2)) for r in range(2)]
    assert [a + b for a, b in zip(*ranks, strict=True)] == full  # two processes split each global batch


def test_vocabulary_covers_every_training_sentence(index):
    vocab = build_vocabulary(index)
    words = {w for i in range(len(index)) for s in index.captions(i) for w in tokenize(s)}
    assert set(vocab.words) == words


def test_repo_id_loads_from_the_lerobot_home(recorded):
    home = Path(os.environ["HF_LEROBOT_HOME"])
    shutil.copytree(recorded.test, home / "local" / "hub_copy", dirs_exist_ok=True)
    index = EpisodeIndex.load(DatasetConfig(repo_id="local/hub_copy"))  # offline: HF_HUB_OFFLINE=1
    assert len(index) == 2 and index.root == home / "local" / "hub_copy"
    assert index.tasks == EpisodeIndex.load(DatasetConfig(root=str(recorded.test))).tasks
