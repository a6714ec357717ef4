"""The thesis captioner: configuration (``CaptionerConfig``) and model (``CaptionerModel``)."""

from robodesc.models.captioner.configuration_captioner import Backbone, CaptionerConfig, Modality
from robodesc.models.captioner.modeling_captioner import (
    CaptionerModel,
    DecodeStrategy,
    GenerationOutput,
    StochasticForwardOutput,
)

__all__ = [
    "Backbone",
    "CaptionerConfig",
    "CaptionerModel",
    "DecodeStrategy",
    "GenerationOutput",
    "Modality",
    "StochasticForwardOutput",
]
