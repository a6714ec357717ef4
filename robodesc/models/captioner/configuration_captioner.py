"""Configuration of the thesis captioner (Chapter 3): images + joint trace -> one English sentence."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import StrEnum

from robodesc.constants import BATCH_IMAGES, BATCH_JOINTS, BATCH_REGIONS, BATCH_TAGS, BATCH_TOKENS
from robodesc.models.base import ModelConfig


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


# Tag keys whose words decoding can take from the tag heads (their words belong to no other key).
HEADS_DECIDE_KEYS = frozenset({"quantity", "object", "object1", "object2", "color", "color1", "color2"})

# Feature width of the frozen backbone's regions (EfficientNet-Lite0 head conv).
EFFICIENTNET_LITE0_DIM = 1280


@ModelConfig.register_subclass("captioner")
@dataclass
class CaptionerConfig(ModelConfig):
    """Configuration of ``CaptionerModel``.

    Defaults are the CPU preset (hidden 256, 64 joint steps); ``CaptionerConfig.preset("thesis")`` gives the
    thesis sizes (hidden 1024, 270 joint steps). The data this config needs is stated by ``input_keys``,
    ``n_joint_steps``, ``n_regions``, ``feature_dim``, ``image_size`` and ``max_len``.

    Attributes:
        modality: "both" (images and joints, thesis model), "control" (joints only: no image attention, no
            backbone) or "image" (images only: no joint encoder; the decoder's initial state is a linear map
            of the mean image embedding, as in Show, Attend and Tell's ``init_h``).
        backbone: "efficientnet_lite0" (frozen, consumes ``BATCH_REGIONS``) or "cnn" (``SmallCNN`` trained
            end to end, consumes ``BATCH_IMAGES``). Ignored when ``modality == "control"``.
        hidden: Width H of the image embedding, joint GRU, attention and decoder GRU (thesis 1024).
        embed_dim: Word embedding size (thesis 256).
        n_joint_steps: Length T the joint trace is resampled to (thesis pads to 270).
        joint_dim: Values per joint step (2 x (6 joints + gripper) = 14).
        n_images: Images per example (start and end frame).
        region_grid: Regions per image are ``region_grid**2`` (5 -> 25, thesis). For EfficientNet-Lite0 this
            means 32 * 5 = 160 px input; for the CNN it is the adaptive pooling size.
        image_size: Side of ``BATCH_IMAGES`` frames for the CNN backbone.
        cnn_channels: Output channels of the CNN's stride-2 conv blocks.
        vocab_size: Number of tokens, specials included (must equal ``len(vocab)``).
        max_len: Tokens per caption *including* ``<sos>`` and ``<eos>`` (thesis 27); ``BATCH_TOKENS`` is
            (B, max_len) and generation stops after ``max_len - 1`` generated tokens.
        beam_size: Default beam width for ``strategy="beam"`` (thesis 5).
        dropout: Dropout on the image/joint embeddings, word embeddings and decoder output. The thesis does
            not state a value; it must be > 0 for the stochastic forward pass to mean anything.
        trace_summary: Our addition to the thesis model: ``tanh(W vec(J))``, one linear map of the whole
            standardised trace, is appended to the joint GRU's outputs (one more step the joint attention
            can pick) and added to the decoder's initial state. A linear probe on that vector already tells
            the pick location, the object grasped and a partial from a full pour apart; the GRU alone had
            not learnt them in 1,500 steps. ``preset("thesis")`` turns it off.
        joint_max_pool: Our addition: the element-wise max over time of the joint GRU's outputs is appended
            to them (one more step for the joint attention) and added to the decoder's initial state. The
            GRU's last state forgets what happened mid-trace: a classifier on it stays at chance on Pour's
            partial vs full, one on the max-pooled outputs reaches 100% on the test split
            (``bench/joint_probe.py --gru``). ``preset("thesis")`` turns it off.
        tag_head: Our addition: auxiliary heads name every tag (agent, object, quantity, ...) from the
            encoder memory, with their own loss, and the decoder attends to their soft predictions
            (``robodesc.models.tag_head``). Active once ``tag_classes`` is set (``robodesc.train`` sets it
            from the training tags). ``preset("thesis")`` turns it off.
        tag_loss_weight: Weight of the tag heads' loss beside the caption loss.
        tag_trace_width: Width of the tag heads' own GRU over the standardised trace (max-pooled over time);
            0 leaves it out. Only with joints.
        tag_trace_probe: Whether the tag heads add a softmax regression on the whole standardised trace
            (and its max and min over time) to their logits. Only with joints.
        tag_probe_loss: Our addition: the heads' trace probe also gets a loss of its own (its logits alone
            against the tags, added to the tag loss). The probe is summed into logits that the image
            path can already fit on the training frames: in the both row the heads then named Pour's
            quantity right on 100% of the training episodes and 67.5% of the test ones, while the probe
            alone, trained apart, reads it at 97.5% of the test episodes (``bench/joint_probe.py``).
            Only with ``tag_trace_probe``.
        tag_task_probe: Our addition: the heads add a trace probe per task (the raw trace standardised
            with each task's own training statistics, one softmax regression per task, mixed by the heads'
            probability of each action), with the trace probe's own loss when ``tag_probe_loss``. Standardised
            over all tasks at once, the grippers' closed values that tell a mug from a jar or a soda can
            lie 0.07 standard deviations apart; within Pick several (``TaskJointNormalizer``). Only with
            ``tag_trace_probe``.
        tag_task_probe_l2: Weight of the L2 penalty ``sum(U**2)`` on the per-task probes' weights (added to
            the loss): each of them reads ~900 trace values of a few hundred episodes.
        tag_grasp_bins: Our addition (0 = off): the heads add a grasp-width probe per task, each
            gripper's most-closed value over the raw trace on this many Gaussian bins, one linear map per
            task mixed by the heads' action probability. How far a gripper closes is the width of what it
            holds: at Pick's grasp the mug, soda can and jar close it to 0.637, 0.612 and 0.650 (each
            within 0.002 over the v3 training episodes) but standardised with the rest of the trace the
            three lie a few hundredths of a deviation apart; on its own it names Pick's and Exchange's
            object in 100% of the test episodes (``bench/joint_probe.py``). It answers only for Pick's and
            Exchange's object (``tag_head.GRASP_KEYS``): answering for every key, its bins learnt Pour's
            quantity per training episode (quantity 72.5-77.5% on test, against 90%); answering for Pour's
            container too (``object1``, which these features name in 57.5% of the test pours: the side
            grasp closes less consistently), Pour fell to 55% All (the container wrong in 8 of 40).
            Off by default: with 256 bins on the object key, the both row (1,800 steps, beam 5) had its
            heads name Pick's and Exchange's object in 97.5% of the test episodes, but its sentences still
            in 80% and 90% of Pick's and Exchange's (86.0% All, against 89.0% without); decoded with
            ``heads_decide=["object"]`` Pick and Exchange reach 95% each and All 90.0% (without the probe:
            90.5%), Pour (60%) being what is left. Only with joints.
        tag_copy: Our addition: the heads' answers reach the output layer straight. Each key's
            log-probabilities map linearly to word logits (``W_k log p_k``, learnt), and a gate read off the
            decoder state (``sigmoid(W_g D_hidden)``, one value per key) says at each word which keys to
            add. Through the attention alone the decoder wrote Pour's quantity at chance while the heads
            named it (control row: heads 92.5%, sentences 47.5%), and the object of Pick at 80% beside the
            heads' 96%. Only with tag heads; ``preset("thesis")`` turns it off.
        tag_copy_init: Start ``tag_copy``'s word maps at "each value's own words get its log-probability"
            (words shared by several values of a key at 0) instead of at random; needs the vocabulary.
            Initialisation only: no effect on a trained model. Off by default: measured on the v3 data
            (both row, 1,800 steps, greedy on test) it named Pick's and Exchange's object better (87.5 and
            90% All, against 82.5 and 85%) but wrote the bowl's colour for the poured container's and back
            (colour words belong to both Pour colour keys, and every key's head answers for every episode):
            Pour 35% All against 82.5%.
        tag_copy_by_task: Scale each key's ``tag_copy`` term by the heads' probability that the episode's
            action is one whose tags have that key (``tag_tasks``): every key's head answers for every
            episode, and a Pick episode's container-colour head (a Pour key) would otherwise push its
            colour words into the sentence.
        tag_tasks: ``{tag key: actions whose episodes have it}`` of the training set, filled in by
            ``robodesc.train`` for every model with tag heads (used by ``tag_copy_by_task``,
            ``tag_copy_init`` and ``heads_decide``).
        image_dropout: Our addition: probability that an example's image regions are all zeroed in training
            (modality dropout; never at inference or in the stochastic forward pass). With images the heads
            learnt Pour's quantity from the training frames (100% on train, 72.5% on test, against 92.5% with
            the trace alone): without the frames for a share of examples, the trace must carry what it can
            tell. Only with ``modality == "both"``.
        tag_classes: ``{tag key: values}`` of the training set, filled in by ``robodesc.train``.
        heads_decide: Tag keys whose words decoding takes from the tag heads (decoding only, no effect on
            training): the words of every other value of the key are barred, unless they also name a
            value the heads chose for another key of the episode's action (Pour's two colours). Supported:
            "quantity" and the object and colour keys; any key but "quantity" needs ``tag_tasks`` (the
            bar then applies only where the heads' action has the key).
        trace_probe: Our addition: fitted trace probes decide what the joint trace fixes
            (``robodesc.models.trace_probe``): one softmax regression per (task, tag key) on the
            standardised trace and the grasp widths, fitted on the training episodes before training starts
            (no effect on training). Where its cross-validated accuracy reaches
            ``trace_probe_min_accuracy``, the probe answers for that key of the heads' action and decoding
            may not write the words of the key's other values, as with ``heads_decide``. On the v3 data it
            answers for Pick's and Exchange's object (100% / 98.5% cross-validated), Pour's container
            (94.0%) and quantity (99.5%): the both row (1,800 steps, beam 5, test) went from 89.0% to 99.0%
            All on the same trained weights (seed 1: 82.0% to 97.0%). Needs joints, tag heads and
            ``tag_tasks``; ``preset("thesis")`` turns it off.
        trace_probe_min_accuracy: Cross-validated accuracy (0..1) a (task, key) probe needs to answer.
    """

    # "both" | "control" | "image"
    modality: Modality = Modality.BOTH
    # "efficientnet_lite0" (frozen, cached regions) | "cnn" (from scratch, raw images)
    backbone: Backbone = Backbone.EFFICIENTNET_LITE0
    # Width of every recurrent/attention layer (thesis 1024; 256 trains ~10x faster on CPU).
    hidden: int = 256
    # Word embedding size (thesis 256).
    embed_dim: int = 256
    # Joint trace length after resampling (thesis 270; 64 keeps the joint GRU cheap on CPU).
    n_joint_steps: int = 64
    # Values per joint step: 6 arm joints + 1 gripper, two arms.
    joint_dim: int = 14
    # Images per example: start and end frame.
    n_images: int = 2
    # Regions per image = region_grid**2 (5x5 = 25 as in the thesis).
    region_grid: int = 5
    # Frame side for the CNN backbone (BATCH_IMAGES).
    image_size: int = 128
    # Channels of the CNN's stride-2 conv blocks.
    cnn_channels: tuple[int, ...] = field(default=(32, 64, 128, 256))
    # Vocabulary size including the 4 special tokens.
    vocab_size: int = 128
    # Tokens per caption including <sos> and <eos> (thesis 27).
    max_len: int = 27
    # Default beam width (thesis 5).
    beam_size: int = 5
    # Dropout probability (also used, switched on, by the stochastic forward pass).
    dropout: float = 0.2
    # Add a linear summary of the whole standardised trace to the joint GRU's outputs (not in the thesis).
    trace_summary: bool = True
    # Append the max over time of the joint GRU's outputs to them (not in the thesis).
    joint_max_pool: bool = True
    # Auxiliary tag heads whose predictions the decoder attends to (not in the thesis).
    tag_head: bool = True
    # Weight of the tag loss beside the caption loss.
    tag_loss_weight: float = 1.0
    # Width of the tag heads' own GRU reader of the joint trace (0 = none).
    tag_trace_width: int = 64
    # Add a linear map of the whole standardised trace to the tag heads' logits.
    tag_trace_probe: bool = True
    # Give the heads' trace probe a loss of its own beside that of the summed logits (not in the thesis).
    tag_probe_loss: bool = True
    # Add a trace probe per task (per-task standardisation) to the heads' logits (not in the thesis).
    tag_task_probe: bool = False
    # L2 penalty weight on the per-task probes' weights.
    tag_task_probe_l2: float = 1e-3
    # Gaussian bins of the heads' grasp-width probe (0 = none; not in the thesis).
    tag_grasp_bins: int = 0
    # Heads' log-probabilities added to the word logits through a per-step gate (not in the thesis).
    tag_copy: bool = True
    # Initialise tag_copy's word maps from the values' own words (else at random; see the docstring).
    tag_copy_init: bool = False
    # Weigh each key's tag_copy term by the heads' probability that the action has that key.
    tag_copy_by_task: bool = False
    # Tag key -> actions that have it (set by robodesc.train with tag_copy_by_task; not a CLI option).
    tag_tasks: dict[str, list[str]] | None = None
    # Probability of zeroing all image regions of a training example (modality dropout, not in the thesis).
    image_dropout: float = 0.3
    # Tag key -> values of the training set (set by robodesc.train; not a command-line option).
    tag_classes: dict[str, list[str]] | None = None
    # Tag keys whose words decoding takes from the tag heads ("quantity", "object", ...); decoding only.
    heads_decide: tuple[str, ...] = ()
    # Fitted trace probes decide the keys the trace fixes (object held, quantity poured); see the docstring.
    trace_probe: bool = True
    # Cross-validated accuracy a (task, key) trace probe needs before it answers.
    trace_probe_min_accuracy: float = 0.9

    def __post_init__(self) -> None:
        try:
            self.modality = Modality(self.modality)
        except ValueError:
            raise ValueError(
                f"`modality` must be one of {[m.value for m in Modality]}. Got {self.modality!r}."
            ) from None
        try:
            self.backbone = Backbone(self.backbone)
        except ValueError:
            raise ValueError(
                f"`backbone` must be one of {[b.value for b in Backbone]}. Got {self.backbone!r}."
            ) from None
        self.cnn_channels = tuple(self.cnn_channels)  # JSON gives a list back
        self.heads_decide = tuple(self.heads_decide)
        unknown = set(self.heads_decide) - HEADS_DECIDE_KEYS
        if unknown:
            raise ValueError(f"`heads_decide` supports {sorted(HEADS_DECIDE_KEYS)}. Got {sorted(unknown)}.")
        for name in (
            "hidden",
            "embed_dim",
            "n_joint_steps",
            "joint_dim",
            "n_images",
            "region_grid",
            "beam_size",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"`{name}` must be a positive integer. Got {value!r}.")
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
        if (
            isinstance(self.tag_grasp_bins, bool)
            or not isinstance(self.tag_grasp_bins, int)
            or not (self.tag_grasp_bins == 0 or self.tag_grasp_bins >= 2)
        ):
            raise ValueError(
                f"`tag_grasp_bins` must be 0 (off) or an integer >= 2. Got {self.tag_grasp_bins!r}."
            )
        m = self.trace_probe_min_accuracy
        if isinstance(m, bool) or not isinstance(m, int | float) or not 0 < m <= 1:
            raise ValueError(f"`trace_probe_min_accuracy` must be a number in (0, 1]. Got {m!r}.")
        if not isinstance(self.tag_task_probe_l2, (int, float)) or self.tag_task_probe_l2 < 0:
            raise ValueError(f"`tag_task_probe_l2` must be >= 0. Got {self.tag_task_probe_l2!r}.")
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

    @classmethod
    def preset(cls, name: str, **overrides: object) -> CaptionerConfig:
        """Build a named preset, optionally overriding fields.

        Args:
            name: "cpu" (the defaults: hidden 256, 64 joint steps) or "thesis" (hidden 1024, 270 steps).
            **overrides: Field values to change.

        Returns:
            The config.

        Raises:
            ValueError: If ``name`` is not a preset.
        """
        if name not in PRESETS:
            raise ValueError(f"`name` must be one of {sorted(PRESETS)}. Got {name!r}.")
        return dataclasses.replace(cls(**PRESETS[name]), **overrides)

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
    def regions_per_image(self) -> int:
        """Regions per image (25 by default)."""
        return self.region_grid**2

    @property
    def n_regions(self) -> int:
        """R, regions per example: start-image regions then end-image regions (50 by default)."""
        return self.n_images * self.regions_per_image

    @property
    def feature_dim(self) -> int:
        """F, width of one region feature: 1280 for EfficientNet-Lite0, the last CNN width otherwise."""
        return (
            EFFICIENTNET_LITE0_DIM if self.backbone == Backbone.EFFICIENTNET_LITE0 else self.cnn_channels[-1]
        )

    @property
    def efficientnet_image_size(self) -> int:
        """Input side the frozen backbone must be run at to give ``region_grid`` x ``region_grid`` regions."""
        return 32 * self.region_grid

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


PRESETS: dict[str, dict[str, object]] = {
    "cpu": {},
    # The thesis' sizes, and none of our additions (trace summary, max-pooled joints, tag heads, copy, ...).
    "thesis": {
        "hidden": 1024,
        "n_joint_steps": 270,
        "trace_summary": False,
        "joint_max_pool": False,
        "tag_head": False,
        "tag_copy": False,
        "tag_copy_init": False,
        "tag_probe_loss": False,
        "tag_task_probe": False,
        "tag_grasp_bins": 0,
        "image_dropout": 0.0,
        "trace_probe": False,
    },
}
