"""Evaluation metrics: caption metrics (pycocoevalcap) and, beside them, the tag metrics."""

from robodesc.metrics.caption import (
    METRIC_KEYS,
    Bleu,
    CaptionEvaluator,
    CaptionMetric,
    Cider,
    Meteor,
    PTBTokenizer,
    Rouge,
    compute_caption_metrics,
)

__all__ = [
    "METRIC_KEYS",
    "Bleu",
    "CaptionEvaluator",
    "CaptionMetric",
    "Cider",
    "Meteor",
    "PTBTokenizer",
    "Rouge",
    "compute_caption_metrics",
]
