"""Configuration of the Meshed-Memory Transformer baseline (Cornia et al., CVPR 2020; thesis Table 4.2)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import ClassVar

from robodesc.constants import BATCH_JOINTS, BATCH_REGIONS, BATCH_TOKENS
from robodesc.data.regions import EfficientNetLite0Regions
from robodesc.models.configuration import ModelConfig, RegionGrid


class M2TModality(StrEnum):
    """Inputs of the baseline: region features only (Table 4.2 row 1) or regions + joint tokens (row 2)."""

    IMAGE = "image"
    BOTH = "both"


@ModelConfig.register_subclass("m2t")
@dataclass
class M2TConfig(RegionGrid, ModelConfig):
    """Configuration of ``M2TModel``.

    Defaults are a CPU preset (d 128, 2 layers, 4 heads, FFN 512, 64 joint steps) that trains on two cores;
    ``M2TConfig.preset("thesis")`` gives the paper's sizes (d 512, 3 layers, 8 heads, FFN 2048, 40 memory
    slots) with the thesis' 270 joint steps. The model reads the same cached frozen-backbone regions as the
    captioner (``BATCH_REGIONS``: start-image then end-image EfficientNet-Lite0 regions).

    Attributes:
        modality: "image" (regions only) or "both" (the joint trace, each step linearly projected to the
            region feature width, is appended to the regions as ``n_joint_steps`` extra encoder tokens; the
            thesis' "M2T + ctrl", which concatenates without positional information, as here).
        d_model: Width of every encoder and decoder layer (paper 512).
        n_layers: Encoder layers = decoder layers (paper 3); the decoder attends to every encoder layer.
        n_heads: Attention heads (paper 8); ``d_model`` must be divisible by it.
        d_ff: Hidden width of the position-wise feed-forward blocks (paper 2048).
        n_memory: Learned memory slots per encoder self-attention (paper 40).
        n_joint_steps: Length T the joint trace is resampled to ("both" only; thesis 270).
        joint_dim: Values per joint step (2 x (6 joints + gripper) = 14).
        n_images: Images per example (start and end frame).
        region_grid: Regions per image are ``region_grid**2`` (5 -> 25, 160 px EfficientNet-Lite0 input).
        vocab_size: Number of tokens, specials included (must equal ``len(vocab)``).
        max_len: Tokens per caption including ``<sos>`` and ``<eos>`` (thesis 27).
        beam_size: Default beam width of ``strategy="beam"`` (paper 5).
        dropout: Dropout after the input projection, every attention and feed-forward block (paper 0.1).
    """

    # "image" (Table 4.2 row 1) | "both" (row 2, joints as extra tokens)
    modality: M2TModality = M2TModality.IMAGE
    # Model width (paper 512)
    d_model: int = 128
    # Encoder and decoder layers (paper 3)
    n_layers: int = 2
    # Attention heads (paper 8)
    n_heads: int = 4
    # Feed-forward width (paper 2048)
    d_ff: int = 512
    # Memory slots of the encoder's memory-augmented attention (paper 40)
    n_memory: int = 40
    # Joint trace length after resampling ("both"; thesis 270)
    n_joint_steps: int = 64
    # Values per joint step: 6 arm joints + 1 gripper, two arms
    joint_dim: int = 14
    # Images per example: start and end frame
    n_images: int = 2
    # Regions per image = region_grid**2
    region_grid: int = 5
    # Vocabulary size including the 4 special tokens
    vocab_size: int = 128
    # Tokens per caption including <sos> and <eos>
    max_len: int = 27
    # Default beam width (paper 5)
    beam_size: int = 5
    # Dropout probability (paper 0.1)
    dropout: float = 0.1

    PRESETS: ClassVar[dict[str, dict[str, object]]] = {
        "cpu": {},
        "thesis": {
            "d_model": 512,
            "n_layers": 3,
            "n_heads": 8,
            "d_ff": 2048,
            "n_memory": 40,
            "n_joint_steps": 270,
        },
    }

    def __post_init__(self) -> None:
        self.modality = self.check_choice("modality", M2TModality)
        self.check_positive_ints(
            *("d_model", "n_layers", "n_heads", "d_ff", "n_memory", "n_joint_steps"),
            *("joint_dim", "n_images", "region_grid", "beam_size"),
        )
        if self.d_model % self.n_heads:
            raise ValueError(f"`d_model` ({self.d_model}) must be divisible by `n_heads` ({self.n_heads}).")
        self.check_decoder_fields()

    @property
    def label(self) -> str:
        """Short description for tables, e.g. ``m2t (image, d=128)``."""
        return f"{self.type} ({self.modality.value}, d={self.d_model})"

    # --------------------------------------------------------------------------------- data needs
    @property
    def uses_joints(self) -> bool:
        """Whether the joint trace is appended to the encoder tokens."""
        return self.modality == M2TModality.BOTH

    @property
    def d_head(self) -> int:
        """Width of one attention head (paper 64)."""
        return self.d_model // self.n_heads

    @property
    def feature_dim(self) -> int:
        """F, width of one region feature (EfficientNet-Lite0: 1280)."""
        return EfficientNetLite0Regions.FEATURE_DIM

    @property
    def input_keys(self) -> tuple[str, ...]:
        """Batch keys the model reads for inference (``BATCH_TOKENS`` is added for training)."""
        return (BATCH_REGIONS, BATCH_JOINTS) if self.uses_joints else (BATCH_REGIONS,)

    @property
    def train_keys(self) -> tuple[str, ...]:
        """Batch keys the model reads for training."""
        return (*self.input_keys, BATCH_TOKENS)
