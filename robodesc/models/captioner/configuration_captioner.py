"""Configuration of the thesis captioner (Chapter 3): images + joint trace -> one English sentence."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

from robodesc import constants
from robodesc.data.grounding import CARTESIAN_DIM
from robodesc.data.regions import EfficientNetLite0Regions
from robodesc.models.configuration import Backbone, ModelConfig, RegionGrid


class Modality(StrEnum):
    """Which inputs the captioner attends to."""

    BOTH = "both"
    CONTROL = "control"
    IMAGE = "image"


@ModelConfig.register_subclass("captioner")
@dataclass
class CaptionerConfig(RegionGrid, ModelConfig):
    """Configuration of ``CaptionerModel``.

    Defaults are the CPU preset (hidden 256, 64 joint steps); ``CaptionerConfig.preset("thesis")`` gives the
    thesis sizes (hidden 1024, 270 joint steps) without our additions. The data this config needs is stated
    by ``input_keys``, ``n_joint_steps``, ``n_regions``, ``feature_dim``, ``image_size`` and ``max_len``.
    Why each addition is there: ``docs/design.md``.

    Attributes:
        modality: "both" (images and joints, the thesis model), "control" (joints only) or "image" (images
            only; the decoder then starts from a linear map of the mean image embedding, as Show, Attend and
            Tell's ``init_h``).
        backbone: "efficientnet_lite0" (frozen, consumes cached ``BATCH_REGIONS``) or "cnn" (``SmallCNN``
            trained end to end, consumes ``BATCH_IMAGES``). Ignored when ``modality == "control"``.
        hidden: Width H of the image embedding, joint GRU, attention and decoder GRU (thesis 1024).
        embed_dim: Word embedding size (thesis 256).
        n_joint_steps: Length T the joint trace is resampled to (thesis pads to 270).
        joint_dim: Values per joint step (2 x (6 joints + gripper) = 14).
        n_images: Images per example (start and end frame).
        region_grid: Regions per image are ``region_grid**2`` (5 -> 25, thesis): 160 px input for
            EfficientNet-Lite0, the adaptive pooling size for the CNN.
        image_size: Side of ``BATCH_IMAGES`` frames for the CNN backbone.
        cnn_channels: Output channels of the CNN's stride-2 conv blocks.
        vocab_size: Number of tokens, specials included (must equal ``len(vocab)``).
        max_len: Tokens per caption *including* ``<sos>`` and ``<eos>`` (thesis 27).
        beam_size: Default beam width for ``strategy="beam"`` (thesis 5).
        dropout: Dropout on the embeddings and the decoder output. The thesis states no value; it must be
            > 0 for the stochastic forward pass to mean anything.
        trace_summary: Append ``tanh(W vec(J))``, one linear map of the whole standardised trace, to the
            joint GRU's outputs and add it to the decoder's start state: what the whole motion says, in
            one step the attention can pick.
        joint_max_pool: Append the element-wise max over time of the joint GRU's outputs to them and add it
            to the start state: the GRU's last state forgets what happened mid-trace (how far Pour tilted).
        image_dropout: Probability that all image regions of a training example are zeroed (never at
            inference), so the trace must carry what it can tell. Only with ``modality == "both"``.
        grounded: Role heads name each role of the episode (``dataset_builder.language.roles``: what was
            held, its colour, the bowl, who, where, how much) with one classifier per role shared by every
            task, over the values the schema admits for the task; what was held and its colour are read
            from crops of the start frame where the first grasp happened, read off the trace by forward
            kinematics (``robodesc.data.grounding``); the trace gains a Cartesian part. The decoder writes
            the sentence with its value slots open (``<object>``) and they are filled from the heads'
            answers, so no decoder state ties a value to the task it was trained with.
        role_loss_weight: Weight of the role heads' loss beside the caption loss.
        relight: Re-light the crops at random in training (tint, intensity, ambient floor, contrast).
        crop_dim: Width of each crop's encoding.
    """

    # "both" | "control" | "image"
    modality: Modality = Modality.BOTH
    # "efficientnet_lite0" (frozen, cached regions) | "cnn" (from scratch, raw images)
    backbone: Backbone = Backbone.EFFICIENTNET_LITE0
    # Width of every recurrent/attention layer (thesis 1024; 256 trains ~10x faster on CPU)
    hidden: int = 256
    # Word embedding size (thesis 256)
    embed_dim: int = 256
    # Joint trace length after resampling (thesis 270; 64 keeps the joint GRU cheap on CPU)
    n_joint_steps: int = 64
    # Values per joint step: 6 arm joints + 1 gripper, two arms
    joint_dim: int = 14
    # Images per example: start and end frame
    n_images: int = 2
    # Regions per image = region_grid**2 (5x5 = 25 as in the thesis)
    region_grid: int = 5
    # Frame side for the CNN backbone (BATCH_IMAGES)
    image_size: int = 128
    # Channels of the CNN's stride-2 conv blocks
    cnn_channels: tuple[int, ...] = field(default=(32, 64, 128, 256))
    # Vocabulary size including the 4 special tokens
    vocab_size: int = 128
    # Tokens per caption including <sos> and <eos> (thesis 27)
    max_len: int = 27
    # Default beam width (thesis 5)
    beam_size: int = 5
    # Dropout probability (also used, switched on, by the stochastic forward pass)
    dropout: float = 0.2
    # Linear summary of the whole standardised trace beside the joint GRU's outputs (not in the thesis)
    trace_summary: bool = True
    # Max over time of the joint GRU's outputs beside them (not in the thesis)
    joint_max_pool: bool = True
    # Probability of zeroing all image regions of a training example (modality dropout, not in the thesis)
    image_dropout: float = 0.3
    # Role heads on grounded crops and geometry; the decoder writes open value slots (not in the thesis)
    grounded: bool = True
    # Weight of the role heads' loss beside the caption loss
    role_loss_weight: float = 1.0
    # Random re-lighting of the crops in training
    relight: bool = True
    # Width of each crop's encoding
    crop_dim: int = 128
    # Role heads for the outcome, failure phase and result too (set when the training data holds failure
    # episodes, `--failure_rate`; checkpoints of data without failures have none)
    outcome_roles: bool = False

    PRESETS: ClassVar[dict[str, dict[str, object]]] = {
        "cpu": {},
        # The thesis' sizes, and none of our additions.
        "thesis": {
            "hidden": 1024,
            "n_joint_steps": 270,
            "trace_summary": False,
            "joint_max_pool": False,
            "image_dropout": 0.0,
            "grounded": False,
        },
    }

    def __post_init__(self) -> None:
        self.modality = self.check_choice("modality", Modality)
        self.backbone = self.check_choice("backbone", Backbone)
        self.cnn_channels = tuple(self.cnn_channels)  # JSON gives a list back
        self.check_positive_ints(
            "hidden", "embed_dim", "n_joint_steps", "joint_dim", "n_images", "region_grid", "beam_size"
        )
        if not self.cnn_channels or any(
            isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in self.cnn_channels
        ):
            raise ValueError(
                f"`cnn_channels` must be a non-empty tuple of positive integers. Got {self.cnn_channels!r}."
            )
        min_side = 2 ** len(self.cnn_channels)
        if not isinstance(self.image_size, int) or self.image_size < min_side:
            raise ValueError(
                f"`image_size` must be an integer >= {min_side} for {len(self.cnn_channels)} stride-2 convs. "
                f"Got {self.image_size!r}."
            )
        self.check_decoder_fields()
        self._check_additions()

    def _check_additions(self) -> None:
        """Validate the fields of our additions."""
        p = self.image_dropout
        if isinstance(p, bool) or not isinstance(p, int | float) or not 0 <= p < 1:
            raise ValueError(f"`image_dropout` must be a number in [0, 1). Got {self.image_dropout!r}.")
        w = self.role_loss_weight
        if isinstance(w, bool) or not isinstance(w, int | float) or w < 0:
            raise ValueError(f"`role_loss_weight` must be a number >= 0. Got {self.role_loss_weight!r}.")
        self.check_positive_ints("crop_dim")

    def for_training_data(self, vocab_size: int, tags: Sequence[str]) -> CaptionerConfig:
        """This config with the vocabulary's size (the role heads' classes come from the schema).

        The outcome roles (`outcome_roles`) are added where a training episode failed.
        """
        from dataset_builder.language.schema import is_failure

        failures = self.outcome_roles or any(
            is_failure(json.loads(t) if isinstance(t, str) else t) for t in tags
        )
        return dataclasses.replace(self, vocab_size=vocab_size, outcome_roles=failures)

    @property
    def label(self) -> str:
        """Short description for tables, e.g. ``captioner (both, H=256)``."""
        return f"{self.type} ({self.modality.value}, H={self.hidden})"

    # --------------------------------------------------------------------------------- data needs
    @property
    def uses_images(self) -> bool:
        """Whether the model attends to image regions."""
        return self.modality in (Modality.BOTH, Modality.IMAGE)

    @property
    def uses_joints(self) -> bool:
        """Whether the model encodes the joint trace."""
        return self.modality in (Modality.BOTH, Modality.CONTROL)

    @property
    def uses_crops(self) -> bool:
        """Whether the role heads read crops (grounded, with images and the trace that places them)."""
        return self.grounded and self.uses_images and self.uses_joints

    @property
    def open_slots(self) -> bool:
        """Whether captions are written with their value slots open (``dataset_builder.language.roles``)."""
        return self.grounded

    @property
    def cartesian_trace(self) -> bool:
        """Whether the trace the model reads carries the Cartesian part (``robodesc.data.grounding``)."""
        return self.grounded and self.uses_joints

    @property
    def trace_dim(self) -> int:
        """Values per step of the trace the model reads: the joints, plus the Cartesian part if grounded."""
        return self.joint_dim + (CARTESIAN_DIM if self.cartesian_trace else 0)

    @property
    def needs_regions(self) -> bool:
        """Whether batches must carry cached ``BATCH_REGIONS`` (frozen backbone)."""
        return self.uses_images and self.backbone == Backbone.EFFICIENTNET_LITE0

    @property
    def needs_images(self) -> bool:
        """Whether batches must carry raw ``BATCH_IMAGES`` frames (CNN backbone)."""
        return self.uses_images and self.backbone == Backbone.CNN

    @property
    def feature_dim(self) -> int:
        """F, width of one region feature: 1280 for EfficientNet-Lite0, the last CNN width otherwise."""
        if self.backbone == Backbone.EFFICIENTNET_LITE0:
            return EfficientNetLite0Regions.FEATURE_DIM
        return self.cnn_channels[-1]

    @property
    def input_keys(self) -> tuple[str, ...]:
        """Batch keys the model reads for inference (``BATCH_TOKENS`` is added for training)."""
        keys = []
        if self.needs_regions:
            keys.append(constants.BATCH_REGIONS)
        if self.needs_images:
            keys.append(constants.BATCH_IMAGES)
        if self.uses_joints:
            keys.append(constants.BATCH_JOINTS)
        if self.cartesian_trace:
            keys.append(constants.BATCH_GEOMETRY)
        if self.uses_crops:
            keys += [constants.BATCH_HELD, constants.BATCH_TARGET, constants.BATCH_WHITE]
        return tuple(keys)

    @property
    def train_keys(self) -> tuple[str, ...]:
        """Batch keys the model reads for training (the role targets too, when grounded)."""
        roles = (constants.BATCH_ROLES,) if self.grounded else ()
        return (*self.input_keys, constants.BATCH_TOKENS, *roles)
