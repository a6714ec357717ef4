"""The thesis captioner: configuration (``CaptionerConfig``) and model (``CaptionerModel``).

Its parts: ``network`` (the ``nn.Module`` and its data flow), ``blocks`` (attention, encoders),
``tag_head`` and ``tags`` (the auxiliary tag heads), ``trace_probe`` (the fitted trace probes).
"""

from robodesc.models.captioner.configuration_captioner import Backbone, CaptionerConfig, Modality
from robodesc.models.captioner.modeling_captioner import CaptionerModel

__all__ = ["Backbone", "CaptionerConfig", "CaptionerModel", "Modality"]
