"""Torch datasets of (episode, caption) samples for the captioner, built from an ``EpisodeIndex``.

What an item holds is decided by the model config (STYLE rule 6), never guessed: ``DataNeeds`` reads the
model's ``input_keys``, ``n_joint_steps``, ``max_len``, ``efficientnet_image_size`` and ``image_size``.

Item keys (tensors under the names of ``robodesc.constants``):

* ``BATCH_JOINTS`` (T, 14) float32, the joint trace resampled (or padded) to ``n_joint_steps``;
* ``BATCH_REGIONS`` (50, 1280) float32, cached frozen-backbone regions, if the model reads them;
* ``BATCH_IMAGES`` (2, 3, S, S) float32 in [0, 1], start and end frame, if the model reads them;
* ``BATCH_TOKENS`` (L,) int64, the caption encoded with the vocabulary (when one is given);
* ``BATCH_GEOMETRY`` (G,), ``BATCH_HELD``/``BATCH_TARGET`` uint8 crops and ``BATCH_WHITE`` (3,), the
  grounding of a grounded model (``robodesc.data.grounding``), and ``BATCH_ROLES`` (n_roles,) its targets;
* ``BATCH_CAPTION`` str (the caption of this sample), ``BATCH_TAGS`` str (tags JSON),
  ``BATCH_EPISODE`` int (dataset episode index), ``BATCH_REFERENCES`` list[str] (all sentences of the
  episode: canonical first, then the paraphrases).

Samples per episode (``CaptionChoice``): "all" gives one sample per sentence (canonical + 4 paraphrases =
5 per episode and epoch; the default for training), "canonical" one, "paraphrases" four. Evaluation uses
``per_episode=True``: one item per episode, tokens of the canonical sentence, all sentences as references.
"""

from __future__ import annotations

import functools
import json
import logging
from dataclasses import dataclass
from enum import StrEnum

import torch
from torch import Tensor
from torch.utils.data import Dataset

from dataset_builder.language.roles import ROLES, delexicalize, role_values, roles_of
from robodesc.constants import (
    BATCH_CAPTION,
    BATCH_GEOMETRY,
    BATCH_HELD,
    BATCH_IMAGES,
    BATCH_JOINTS,
    BATCH_REGIONS,
    BATCH_ROLES,
    BATCH_TAGS,
    BATCH_TARGET,
    BATCH_TOKENS,
    BATCH_WHITE,
)
from robodesc.data.cache import load_frames, load_regions
from robodesc.data.episodes import DatasetFormatError, EpisodeIndex, JointSampling, resample_joints
from robodesc.data.grounding import Grounding
from robodesc.data.vocab import Vocabulary, tokenize

logger = logging.getLogger(__name__)

# Passthrough keys of an item beside those of robodesc.constants (used by evaluation and figures).
BATCH_EPISODE = "episode_index"
BATCH_REFERENCES = "references"


class CaptionChoice(StrEnum):
    """Which sentences of an episode become training samples."""

    ALL = "all"
    CANONICAL = "canonical"
    PARAPHRASES = "paraphrases"


@dataclass(frozen=True)
class DataNeeds:
    """What a model config asks of the loader.

    Attributes:
        keys: Input batch keys (``config.input_keys``).
        n_joint_steps: Joint trace length.
        max_len: Tokens per caption including ``<sos>``/``<eos>``.
        region_image_size: Frozen-backbone input side (regions), if regions are needed.
        image_size: Frame side of ``BATCH_IMAGES``, if raw images are needed.
        cartesian_trace: Append the Cartesian trace to each joint step (``BATCH_JOINTS`` is (T, 28)).
        open_slots: Tokens of the caption with its value slots open (``dataset_builder.language.roles``).
        role_targets: Items carry ``BATCH_ROLES`` (training of role heads).
    """

    keys: tuple[str, ...]
    n_joint_steps: int
    max_len: int
    region_image_size: int = 160
    image_size: int = 128
    cartesian_trace: bool = False
    open_slots: bool = False
    role_targets: bool = False

    @classmethod
    def of(cls, model_config: object) -> DataNeeds:
        """Read the needs from a model config (``CaptionerConfig`` or any config with the same fields)."""
        return cls(
            keys=tuple(model_config.input_keys),
            n_joint_steps=int(model_config.n_joint_steps),
            max_len=int(model_config.max_len),
            region_image_size=int(getattr(model_config, "efficientnet_image_size", 160)),
            image_size=int(getattr(model_config, "image_size", 128)),
            cartesian_trace=bool(getattr(model_config, "cartesian_trace", False)),
            open_slots=bool(getattr(model_config, "open_slots", False)),
            role_targets=BATCH_ROLES in getattr(model_config, "train_keys", ()),
        )

    @property
    def grounding(self) -> bool:
        """Whether items need the grounding cache (``robodesc.data.grounding``)."""
        return self.cartesian_trace or BATCH_HELD in self.keys


class CaptionDataset(Dataset):
    """(episode, sentence) samples for training, or one item per episode for evaluation.

    Image inputs come from the caches of ``robodesc.data.cache`` (computed once, beside the dataset).

    Args:
        index: The episodes.
        needs: What the model reads (``DataNeeds.of(model_config)``).
        vocab: Vocabulary for ``BATCH_TOKENS``; None leaves tokens out (inference).
        captions: Which sentences are samples (ignored with ``per_episode``).
        joint_sampling: How traces reach ``needs.n_joint_steps``.
        per_episode: One item per episode (evaluation) instead of one per sentence.
        progress: Progress bars while building caches.

    Raises:
        DatasetFormatError: If the model needs images and the dataset has no front camera.
    """

    def __init__(
        self,
        index: EpisodeIndex,
        needs: DataNeeds,
        vocab: Vocabulary | None = None,
        captions: CaptionChoice | str = CaptionChoice.ALL,
        joint_sampling: JointSampling | str = JointSampling.RESAMPLE,
        per_episode: bool = False,
        progress: bool = True,
    ) -> None:
        self.index, self.needs, self.vocab = index, needs, vocab
        self.choice = CaptionChoice(captions)
        self.joint_sampling = JointSampling(joint_sampling)
        self.per_episode = per_episode
        if (BATCH_REGIONS in needs.keys or BATCH_IMAGES in needs.keys) and not index.has_video:
            raise DatasetFormatError(
                f"Dataset {index.config.name} has no camera feature, but the model reads {needs.keys}; "
                "use an image-free model (--model.modality=control)."
            )
        self.regions = (
            load_regions(index, needs.region_image_size, progress=progress)
            if BATCH_REGIONS in needs.keys
            else None
        )
        self.frames = (
            load_frames(index, needs.image_size, progress=progress) if BATCH_IMAGES in needs.keys else None
        )
        self.grounding = Grounding.load(index, progress=progress) if needs.grounding else None
        self.samples = self._make_samples()
        if vocab is not None:
            self._check_lengths()

    def _sentences(self, i: int) -> list[str]:
        refs = self.index.captions(i)
        if self.choice == CaptionChoice.CANONICAL:
            return refs[:1]
        if self.choice == CaptionChoice.PARAPHRASES:
            return refs[1:] or refs[:1]
        return refs

    def _make_samples(self) -> list[tuple[int, str]]:
        if self.per_episode:
            return [(i, self.index.tasks[i]) for i in range(len(self.index))]
        return [(i, s) for i in range(len(self.index)) for s in self._sentences(i)]

    def token_sentence(self, k: int) -> str:
        """The sentence sample ``k``'s tokens encode: the caption, or it with its value slots open."""
        i, sentence = self.samples[k]
        return open_sentence(sentence, self.index.tags[i]) if self.needs.open_slots else sentence

    def _check_lengths(self) -> None:
        limit = self.needs.max_len - 2
        long = [s for k in range(len(self.samples)) if len(tokenize(s := self.token_sentence(k))) > limit]
        if long:
            logger.warning(
                "%d of %d captions have more than max_len - 2 = %d words and are truncated, e.g. %r",
                len(long),
                len(self.samples),
                limit,
                long[0],
            )

    def __len__(self) -> int:
        return len(self.samples)

    def trace(self, i: int) -> Tensor:
        """(T, D) episode ``i``'s trace as the model reads it: resampled joints (+ the Cartesian part)."""
        trace = resample_joints(self.index.joints(i), self.needs.n_joint_steps, self.joint_sampling)
        if not self.needs.cartesian_trace:
            return trace
        cart = resample_joints(self.grounding.cartesian(i), self.needs.n_joint_steps, self.joint_sampling)
        return torch.cat([trace, cart], dim=1)  # (T, 14 + 14)

    def joint_traces(self) -> Tensor:
        """(N_episodes, T, D) every episode's trace as the model reads it (to fit its statistics)."""
        return torch.stack([self.trace(i) for i in range(len(self.index))])

    def __getitem__(self, k: int) -> dict:
        i, sentence = self.samples[k]
        item = {
            BATCH_JOINTS: self.trace(i),
            BATCH_CAPTION: sentence,
            BATCH_TAGS: self.index.tags[i],
            BATCH_EPISODE: self.index.episode_ids[i],
            BATCH_REFERENCES: self.index.captions(i),
        }
        if self.regions is not None:
            item[BATCH_REGIONS] = self.regions[i].float()  # (R, F)
        if self.frames is not None:
            item[BATCH_IMAGES] = self.frames[i].float() / 255.0  # (2, 3, S, S)
        if self.grounding is not None:
            item[BATCH_GEOMETRY] = self.grounding.geometry[i]  # (G,)
            if BATCH_HELD in self.needs.keys:
                item[BATCH_HELD] = self.grounding.held[i]  # (3, h, w) uint8
                item[BATCH_TARGET] = self.grounding.target[i]  # (3, h', w') uint8
                item[BATCH_WHITE] = self.grounding.white[i]  # (3,)
        if self.needs.role_targets:
            item[BATCH_ROLES] = role_targets(self.index.tags[i])  # (n_roles,)
        if self.vocab is not None:
            item[BATCH_TOKENS] = torch.tensor(
                self.vocab.encode(self.token_sentence(k), self.needs.max_len, truncate=True), dtype=torch.long
            )
        return item


def collate(items: list[dict]) -> dict:
    """Stack tensors along a new batch dim; everything else becomes a list."""
    out = {}
    for key in items[0]:
        values = [it[key] for it in items]
        out[key] = torch.stack(values) if isinstance(values[0], Tensor) else values
    return out


def to_device(batch: dict, device: torch.device | str) -> dict:
    """Move the tensors of a batch to ``device`` (other values pass through)."""
    return {k: v.to(device) if isinstance(v, Tensor) else v for k, v in batch.items()}


def build_vocabulary(index: EpisodeIndex, min_freq: int = 1, open_slots: bool = False) -> Vocabulary:
    """Vocabulary from every sentence (canonical and paraphrases) of the training episodes.

    With ``open_slots`` the sentences are read with their value slots open, as such a model writes them.
    """
    sentences = (
        open_sentence(s, index.tags[i]) if open_slots else s
        for i in range(len(index))
        for s in index.captions(i)
    )
    return Vocabulary.build(sentences, min_freq=min_freq)


@functools.lru_cache(maxsize=65536)
def open_sentence(sentence: str, tags_json: str) -> str:
    """``sentence`` with its value slots open (``dataset_builder.language.roles.delexicalize``)."""
    return delexicalize(sentence, json.loads(tags_json))


def role_targets(tags_json: str) -> Tensor:
    """(n_roles,) each role's value id for an episode's tags, -1 where its task lacks the role."""
    roles = roles_of(json.loads(tags_json))
    return torch.tensor(
        [role_values(r).index(roles[r]) if r in roles else -1 for r in ROLES], dtype=torch.long
    )


class EpochBatchSampler:
    """Deterministic, resumable shuffled batches: epoch ``e`` is a permutation seeded by ``seed + e``.

    Each global batch of ``batch_size * world_size`` indices is split between processes, rank ``r`` taking
    the ``r``-th slice, so data order is a pure function of (seed, epoch, batch) and a resumed run can start
    mid-epoch at exactly the batch an uninterrupted run would see. The incomplete last batch is dropped.

    Args:
        n_samples: Dataset length.
        batch_size: Samples per process and step.
        seed: Base seed of the permutations.
        epoch: Epoch to iterate.
        start_batch: First batch of the epoch to yield (for resuming).
        rank: This process.
        world_size: Number of processes.
    """

    def __init__(
        self,
        n_samples: int,
        batch_size: int,
        seed: int,
        epoch: int = 0,
        start_batch: int = 0,
        rank: int = 0,
        world_size: int = 1,
    ) -> None:
        self.n_samples, self.batch_size, self.seed = n_samples, batch_size, seed
        self.epoch, self.start_batch, self.rank, self.world_size = epoch, start_batch, rank, world_size

    @staticmethod
    def batches_per_epoch(n_samples: int, batch_size: int, world_size: int = 1) -> int:
        """Number of full global batches in one epoch."""
        return n_samples // (batch_size * world_size)

    def __len__(self) -> int:
        return max(
            0, self.batches_per_epoch(self.n_samples, self.batch_size, self.world_size) - self.start_batch
        )

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed + self.epoch)
        order = torch.randperm(self.n_samples, generator=g).tolist()
        per_step = self.batch_size * self.world_size
        for b in range(
            self.start_batch, self.batches_per_epoch(self.n_samples, self.batch_size, self.world_size)
        ):
            lo = b * per_step + self.rank * self.batch_size
            yield order[lo : lo + self.batch_size]
