"""The Meshed-Memory Transformer baseline (thesis Table 4.2 rows 1-2): ``M2TConfig`` and ``M2TModel``."""

from robodesc.models.m2t.configuration_m2t import M2TConfig, M2TModality
from robodesc.models.m2t.modeling_m2t import M2TModel

__all__ = ["M2TConfig", "M2TModality", "M2TModel"]
