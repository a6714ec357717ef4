"""Language module: tag sets -> English sentences (templates) and sentences -> tags (inverse), plus metrics.

Pure Python, independent of the simulator. See the thesis sections 4.1 (sentence generation) and 4.2
(evaluation metric); `python -m dataset_builder.language --help` for the command line.
"""

from .inverse import parse
from .metrics import TagAccuracy, TagMetric, tag_correctness, tag_metrics
from .schema import (
    MISSING,
    TASK_TAGS,
    Agent,
    Bowl,
    Color,
    FailurePhase,
    GraspObject,
    Lid,
    Location,
    Outcome,
    Quantity,
    Result,
    Tag,
    Task,
    is_failure,
    tag_values,
    validate_tags,
)
from .tagsets import all_tag_sets, check_tags, failure_tag_sets, other_agent, sample_tags
from .templates import Captions, generate, vocabulary

__all__ = [
    "MISSING",
    "TASK_TAGS",
    "Agent",
    "Bowl",
    "Captions",
    "Color",
    "FailurePhase",
    "GraspObject",
    "Lid",
    "Location",
    "Outcome",
    "Quantity",
    "Result",
    "Tag",
    "TagAccuracy",
    "TagMetric",
    "Task",
    "all_tag_sets",
    "check_tags",
    "failure_tag_sets",
    "generate",
    "is_failure",
    "other_agent",
    "parse",
    "sample_tags",
    "tag_correctness",
    "tag_metrics",
    "tag_values",
    "validate_tags",
    "vocabulary",
]
