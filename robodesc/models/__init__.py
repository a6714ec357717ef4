"""Captioning models. ``MODELS`` maps a model name (``config.type``) to its (config class, model class).

Example:
    >>> from robodesc.models import make_model
    >>> from robodesc.models.captioner import CaptionerConfig
    >>> model = make_model(CaptionerConfig(vocab_size=len(vocab)), vocab)  # doctest: +SKIP
"""

from __future__ import annotations

from robodesc.data.vocab import Vocabulary
from robodesc.models.base import RobodescModel
from robodesc.models.captioner import CaptionerConfig, CaptionerModel
from robodesc.models.configuration import ModelConfig
from robodesc.models.m2t import M2TConfig, M2TModel

# Explicit registry (STYLE §9: no mutable import-time registries).
MODELS: dict[str, tuple[type[ModelConfig], type[RobodescModel]]] = {
    "captioner": (CaptionerConfig, CaptionerModel),
    "m2t": (M2TConfig, M2TModel),
}


def make_model(config: ModelConfig, vocab: Vocabulary | None = None) -> RobodescModel:
    """Build the model that ``config`` describes.

    Args:
        config: A registered model config.
        vocab: Vocabulary held by the model (its size must match the config's ``vocab_size``).

    Returns:
        A freshly initialised model.

    Raises:
        KeyError: If the config's type is not in ``MODELS``.
    """
    name = config.type
    if name not in MODELS:
        raise KeyError(f"Unknown model type {name!r}; known: {sorted(MODELS)}.")
    config_cls, model_cls = MODELS[name]
    if not isinstance(config, config_cls):
        raise TypeError(f"Model {name!r} needs a {config_cls.__name__}. Got {type(config).__name__}.")
    return model_cls(config, vocab)


__all__ = ["MODELS", "ModelConfig", "RobodescModel", "make_model"]
