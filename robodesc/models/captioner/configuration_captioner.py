"""Configuration of the thesis captioner (Chapter 3): images + joint trace -> one English sentence."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import ClassVar

from robodesc.constants import BATCH_IMAGES, BATCH_JOINTS, BATCH_REGIONS, BATCH_TAGS, BATCH_TOKENS
from robodesc.models.backbones import EfficientNetLite0Regions
from robodesc.models.captioner.tags import tag_classes_of, tag_tasks_of
from robodesc.models.configuration import ModelConfig, RegionGrid


class Modality(StrEnum):
    """Which inputs the captioner attends to."""

    BOTH = "both"
    CONTROL = "control"
    IMAGE = "image"


class Backbone(StrEnum):
    """Where the image region features come from."""

    # Frozen ImageNet EfficientNet-Lite0 at 160 px; the loader supplies cached BATCH_REGIONS.
    EFFICIENTNET_LITE0 = "efficientnet_lite0"
    # SmallCNN trained end to end from BATCH_IMAGES.
    CNN = "cnn"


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
        tag_head: Auxiliary heads name every tag (agent, object, quantity, ...) from the encoder memory with
            a loss of their own, and the decoder attends to their soft answers: a tag decided by one word
            of one task gets too little of the caption loss to be learnt. Active once ``tag_classes`` is set.
        tag_loss_weight: Weight of the tag heads' loss beside the caption loss.
        tag_trace_width: Width of the tag heads' own GRU reader of the standardised trace (max-pooled over
            time); 0 leaves it out. Only with joints.
        tag_trace_probe: Add a linear map of the whole standardised trace (and its max and min over time)
            straight to the heads' logits, where a linear read of the trace is not squashed by a tanh.
            Only with joints.
        tag_probe_loss: Give that trace probe a loss of its own, so it learns what the trace tells even where
            the image path already fits the training frames. Only with ``tag_trace_probe``.
        tag_copy: Add the heads' answers to the word logits (``sum_k gate_k W_k log p_k``, the gate read off
            the decoder state), so a key the heads know reaches its word without passing the attention.
        image_dropout: Probability that all image regions of a training example are zeroed (never at
            inference), so the trace must carry what it can tell. Only with ``modality == "both"``.
        tag_classes: ``{tag key: values}`` of the training set, set by ``robodesc.train``.
        tag_tasks: ``{tag key: actions whose episodes have it}`` of the training set, set by
            ``robodesc.train``; the trace probes' word bar applies a key only within its actions.
        trace_probe: Fitted trace probes (``robodesc.models.captioner.trace_probe``) decide, at decoding,
            the keys the joint trace fixes (what was held, how much was poured): one softmax regression per
            (task, key), fitted on the training episodes before training (no effect on the weights); where
            it answers, the words of the key's other values are barred. Needs joints, tag heads and
            ``tag_tasks``; switched off for one evaluation with ``--off=[trace_probe]``.
        trace_probe_min_accuracy: Cross-validated accuracy (0..1) a (task, key) probe needs to answer.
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
    # Auxiliary tag heads whose answers the decoder attends to (not in the thesis)
    tag_head: bool = True
    # Weight of the tag loss beside the caption loss
    tag_loss_weight: float = 1.0
    # Width of the tag heads' own GRU reader of the joint trace (0 = none)
    tag_trace_width: int = 64
    # Linear map of the whole standardised trace added to the tag heads' logits
    tag_trace_probe: bool = True
    # A loss of its own for the heads' trace probe
    tag_probe_loss: bool = True
    # The heads' log-probabilities added to the word logits through a per-step gate (not in the thesis)
    tag_copy: bool = True
    # Probability of zeroing all image regions of a training example (modality dropout, not in the thesis)
    image_dropout: float = 0.3
    # Tag key -> values of the training set (set by robodesc.train; not a command-line option)
    tag_classes: dict[str, list[str]] | None = None
    # Tag key -> actions that have it (set by robodesc.train; not a command-line option)
    tag_tasks: dict[str, list[str]] | None = None
    # Fitted trace probes decide the keys the trace fixes (object held, quantity poured) at decoding
    trace_probe: bool = True
    # Cross-validated accuracy a (task, key) trace probe needs before it answers
    trace_probe_min_accuracy: float = 0.9

    PRESETS: ClassVar[dict[str, dict[str, object]]] = {
        "cpu": {},
        # The thesis' sizes, and none of our additions.
        "thesis": {
            "hidden": 1024,
            "n_joint_steps": 270,
            "trace_summary": False,
            "joint_max_pool": False,
            "tag_head": False,
            "tag_copy": False,
            "tag_probe_loss": False,
            "image_dropout": 0.0,
            "trace_probe": False,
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
        """Validate the fields of our additions (tag heads, image dropout, trace probes)."""
        if isinstance(self.tag_trace_width, bool) or not isinstance(self.tag_trace_width, int):
            raise ValueError(f"`tag_trace_width` must be an integer >= 0. Got {self.tag_trace_width!r}.")
        if self.tag_trace_width < 0:
            raise ValueError(f"`tag_trace_width` must be an integer >= 0. Got {self.tag_trace_width!r}.")
        p = self.image_dropout
        if isinstance(p, bool) or not isinstance(p, int | float) or not 0 <= p < 1:
            raise ValueError(f"`image_dropout` must be a number in [0, 1). Got {self.image_dropout!r}.")
        w = self.tag_loss_weight
        if isinstance(w, bool) or not isinstance(w, int | float) or w < 0:
            raise ValueError(f"`tag_loss_weight` must be a number >= 0. Got {self.tag_loss_weight!r}.")
        m = self.trace_probe_min_accuracy
        if isinstance(m, bool) or not isinstance(m, int | float) or not 0 < m <= 1:
            raise ValueError(f"`trace_probe_min_accuracy` must be a number in (0, 1]. Got {m!r}.")
        if self.tag_classes is not None:
            ok = isinstance(self.tag_classes, dict) and all(
                isinstance(k, str)
                and isinstance(v, list | tuple)
                and bool(v)
                and all(isinstance(x, str) for x in v)
                for k, v in self.tag_classes.items()
            )
            if not ok or not self.tag_classes:
                raise ValueError(
                    "`tag_classes` must map tag keys to non-empty lists of values, e.g. "
                    f"{{'agent': ['left robot', 'right robot']}}. Got {self.tag_classes!r}."
                )
            self.tag_classes = {k: list(v) for k, v in self.tag_classes.items()}
        if self.tag_tasks is not None:
            tasks = self.tag_tasks
            if not isinstance(tasks, dict) or not all(
                isinstance(v, list | tuple) and all(isinstance(x, str) for x in v) for v in tasks.values()
            ):
                raise ValueError(
                    f"`tag_tasks` must map tag keys to lists of actions, e.g. {{'quantity': ['pour']}}. "
                    f"Got {self.tag_tasks!r}."
                )
            self.tag_tasks = {k: list(v) for k, v in self.tag_tasks.items()}

    def for_training_data(self, vocab_size: int, tags: Sequence[str]) -> CaptionerConfig:
        """This config with the vocabulary size and, with tag heads, the training tags' classes and tasks."""
        fields: dict[str, object] = {"vocab_size": vocab_size}
        if self.tag_head and self.tag_classes is None:
            fields["tag_classes"] = tag_classes_of(tags)
        if self.tag_head and self.tag_tasks is None:
            fields["tag_tasks"] = tag_tasks_of(tags)
        return dataclasses.replace(self, **fields)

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
    def uses_tag_head(self) -> bool:
        """Whether the model has tag heads (switched on and given the training set's tag classes)."""
        return self.tag_head and bool(self.tag_classes)

    @property
    def uses_trace_probe(self) -> bool:
        """Whether the model has trace probes (on, with joints, tag heads, an action key and tag_tasks)."""
        return (
            self.trace_probe
            and self.uses_joints
            and self.uses_tag_head
            and "action" in self.tag_classes
            and self.tag_tasks is not None
        )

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
            keys.append(BATCH_REGIONS)
        if self.needs_images:
            keys.append(BATCH_IMAGES)
        if self.uses_joints:
            keys.append(BATCH_JOINTS)
        return tuple(keys)

    @property
    def train_keys(self) -> tuple[str, ...]:
        """Batch keys the model reads for training (the tags too, with tag heads)."""
        return (*self.input_keys, BATCH_TOKENS, *((BATCH_TAGS,) if self.uses_tag_head else ()))
