"""Evaluation metrics: caption metrics (pycocoevalcap) and, beside them, the tag metrics."""

from robodesc.metrics.caption import (
    METRIC_KEYS,
    METRIC_NAMES,
    Bleu,
    CaptionEvaluator,
    CaptionMetric,
    Cider,
    Meteor,
    PTBTokenizer,
    Rouge,
    compute_caption_metrics,
)
from robodesc.metrics.tags import (
    FAILURE_METRIC_KEYS,
    TAG_METRIC_KEYS,
    TAG_METRIC_NAMES,
    compute_tag_metrics,
    per_item_correctness,
    per_outcome_metrics,
    per_task_metrics,
    predicted_tag_accuracy,
    predicted_tag_all,
)

__all__ = [
    "METRIC_KEYS",
    "METRIC_NAMES",
    "FAILURE_METRIC_KEYS",
    "TAG_METRIC_KEYS",
    "TAG_METRIC_NAMES",
    "Bleu",
    "CaptionEvaluator",
    "CaptionMetric",
    "Cider",
    "Meteor",
    "PTBTokenizer",
    "Rouge",
    "compute_caption_metrics",
    "compute_tag_metrics",
    "per_item_correctness",
    "per_outcome_metrics",
    "per_task_metrics",
    "predicted_tag_accuracy",
    "predicted_tag_all",
]
