"""Base of every model config: a draccus choice registry (``--model.type=captioner``) and shared checks.

``ModelConfig`` follows lerobot's ``PreTrainedConfig``: a training config holds ``model: ModelConfig`` and
draccus picks the subclass registered under ``--model.type`` (the captioner by default). It holds what every
config shares: named presets, field checks, ``for_training_data`` (the fields the training set decides)
and ``label``.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Sequence
from enum import StrEnum
from typing import ClassVar, TypeVar

import draccus

# The model a config file or command line gets when it names no `type`.
DEFAULT_MODEL_TYPE = "captioner"

E = TypeVar("E", bound=StrEnum)


@dataclasses.dataclass
class ModelConfig(draccus.ChoiceRegistry, abc.ABC):
    """Base of all model configs; subclasses register with ``@ModelConfig.register_subclass(name)``."""

    # Named presets: {name: field overrides}; "cpu" is the defaults.
    PRESETS: ClassVar[dict[str, dict[str, object]]] = {"cpu": {}}

    @classmethod
    def default_choice_name(cls) -> str | None:
        """The model draccus picks when ``--model.type`` is not given (so ``--model.hidden=512`` works)."""
        return DEFAULT_MODEL_TYPE

    @classmethod
    def preset(cls, name: str, **overrides: object) -> ModelConfig:
        """Build a named preset of ``PRESETS`` (e.g. "cpu", "thesis"), optionally overriding fields.

        Raises:
            ValueError: If ``name`` is not a preset.
        """
        if name not in cls.PRESETS:
            raise ValueError(f"`name` must be one of {sorted(cls.PRESETS)}. Got {name!r}.")
        return dataclasses.replace(cls(**cls.PRESETS[name]), **overrides)

    def check_choice(self, name: str, choices: type[E]) -> E:
        """The field ``name`` as a member of the str Enum ``choices``; ValueError naming both otherwise."""
        value = getattr(self, name)
        try:
            return choices(value)
        except ValueError:
            raise ValueError(
                f"`{name}` must be one of {[c.value for c in choices]}. Got {value!r}."
            ) from None

    def check_positive_ints(self, *names: str) -> None:
        """Raise a ValueError naming the first of the fields ``names`` that is not a positive integer."""
        for name in names:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"`{name}` must be a positive integer. Got {value!r}.")

    def check_decoder_fields(self) -> None:
        """Validates the fields every captioning model has (``vocab_size``, ``max_len``, ``dropout``).

        Raises:
            ValueError: Naming the bad field and its value.
        """
        if not isinstance(self.vocab_size, int) or self.vocab_size < 5:
            raise ValueError(
                f"`vocab_size` must be an integer >= 5 (4 special tokens + 1 word). Got {self.vocab_size!r}."
            )
        if not isinstance(self.max_len, int) or self.max_len < 3:
            raise ValueError(
                f"`max_len` must be an integer >= 3 (<sos>, one word, <eos>). Got {self.max_len!r}."
            )
        if (
            isinstance(self.dropout, bool)
            or not isinstance(self.dropout, int | float)
            or not 0.0 <= self.dropout < 1.0
        ):
            raise ValueError(f"`dropout` must be a float in [0, 1). Got {self.dropout!r}.")
        self.dropout = float(self.dropout)

    def for_training_data(self, vocab_size: int, tags: Sequence[str]) -> ModelConfig:
        """This config with the fields the training data decides (here the vocabulary size).

        Args:
            vocab_size: Size of the vocabulary built from the training captions.
            tags: The training episodes' stored tags (JSON strings), for models that learn them.
        """
        return dataclasses.replace(self, vocab_size=vocab_size)

    @property
    def type(self) -> str:
        """The registered name of this config (``--model.type``)."""
        return self.get_choice_name(self.__class__)

    @property
    def label(self) -> str:
        """Short description of the model for tables and messages (its type by default)."""
        return self.type

    @property
    @abc.abstractmethod
    def input_keys(self) -> tuple[str, ...]:
        """Batch keys (from ``robodesc.constants``) this model reads, so the loader knows what to produce."""


class Backbone(StrEnum):
    """Where the image region features come from."""

    # Frozen ImageNet EfficientNet-Lite0 at 160 px; the loader supplies cached BATCH_REGIONS.
    EFFICIENTNET_LITE0 = "efficientnet_lite0"
    # SmallCNN trained end to end from BATCH_IMAGES.
    CNN = "cnn"


class RegionGrid:
    """Properties of a config whose images are ``n_images`` frames of ``region_grid**2`` regions each."""

    n_images: int
    region_grid: int

    @property
    def regions_per_image(self) -> int:
        """Regions per image (25 by default)."""
        return self.region_grid**2

    @property
    def n_regions(self) -> int:
        """R, regions per example: start-image regions then end-image regions (50 by default)."""
        return self.n_images * self.regions_per_image

    @property
    def efficientnet_image_size(self) -> int:
        """Input side the frozen backbone must be run at to give ``region_grid`` x ``region_grid`` regions."""
        return 32 * self.region_grid
