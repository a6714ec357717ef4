"""The step segmenter: the subtask sequence of an unlabeled episode, with times, from its joint trace."""

from robodesc.models.steps.configuration_steps import StepsConfig
from robodesc.models.steps.modeling_steps import StepSegmenter, Template, templates

__all__ = ["StepSegmenter", "StepsConfig", "Template", "templates"]
