"""Tag metrics of the thesis (section 4.2): parse each predicted sentence, compare with the true tags.

Per-tag metrics pool the comparisons of every task that has the tag: Agent counts agent, agent1 and agent2;
Color counts color, color1 and color2; Object counts object, object1 and object2. A tag a task does not
have is not counted (no Color for Twist/Open, Quantity only for Pour). Object & Color is over the
sentences of tasks with both object and color tags (Pick, Exchange, Pour) and needs all of them right; All
needs every tag of the sentence's task right. The ground-truth task decides which tags apply, and the
prediction is parsed for that task.

Failed episodes (`schema.FAILURE_TAGS`): Outcome is whether the sentence says the episode failed exactly
when it did (a success's outcome is implicit), over every sentence, and Failure counts the failure phase
and result of the failed ones. Both are reported only where the evaluation holds a failure (in the truth
or a prediction): without one the result is exactly the eight metrics of Table 4.2. All needs the outcome
right too, and for a failure its phase and result.

`TagAccuracy` wraps All in the project-wide caption-metric interface (`compute_score(gts, res)` and
`__str__`, as in meshed-memory-transformer `evaluation/`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from enum import StrEnum

from .inverse import parse
from .schema import MISSING, Tag, is_failure, task_tags, validate_tags


class TagMetric(StrEnum):
    """Names of the tag metrics (Table 4.2 columns), the keys of `tag_metrics`' result."""

    ACTION = "action"
    AGENT = "agent"
    DIRECTION = "direction"
    OBJECT = "object"
    COLOR = "color"
    QUANTITY = "quantity"
    OBJECT_COLOR = "object_color"
    ALL = "all"
    OUTCOME = "outcome"  # only where the evaluation holds a failure
    FAILURE = "failure"


OUTCOME_METRICS = (TagMetric.OUTCOME, TagMetric.FAILURE)


TAG_METRIC: dict[Tag, TagMetric] = {
    Tag.ACTION: TagMetric.ACTION,
    Tag.AGENT: TagMetric.AGENT,
    Tag.AGENT1: TagMetric.AGENT,
    Tag.AGENT2: TagMetric.AGENT,
    Tag.DIRECTION: TagMetric.DIRECTION,
    Tag.OBJECT: TagMetric.OBJECT,
    Tag.OBJECT1: TagMetric.OBJECT,
    Tag.OBJECT2: TagMetric.OBJECT,
    Tag.COLOR: TagMetric.COLOR,
    Tag.COLOR1: TagMetric.COLOR,
    Tag.COLOR2: TagMetric.COLOR,
    Tag.QUANTITY: TagMetric.QUANTITY,
    Tag.OUTCOME: TagMetric.OUTCOME,
    Tag.FAILURE: TagMetric.FAILURE,
    Tag.RESULT: TagMetric.FAILURE,
}
"""Which per-tag metric counts each tag."""


def tag_correctness(prediction: str, ground_truth: Mapping[str, str]) -> dict[str, bool]:
    """Compares the tags of one predicted sentence with the true tags.

    Args:
        prediction: The predicted sentence (any text).
        ground_truth: The true tag set; its task decides which tags are compared.

    Returns:
        Tag name -> whether the parsed value equals the true one, for the tags of the true task (those
        of a failure where the truth is one: outcome, phase and result included).

    Raises:
        ValueError: If `ground_truth` is not a valid tag set.
    """
    return _compare(prediction, ground_truth)[0]


def _compare(prediction: str, ground_truth: Mapping[str, str]) -> tuple[dict[str, bool], bool, bool]:
    """(tag_correctness, whether the truth is a failure, whether the prediction says one)."""
    truth = validate_tags(dict(ground_truth))
    predicted = parse(prediction, truth["task"])
    failed = is_failure(truth)
    tags = task_tags(truth["task"], failed)
    by_tag = {tag.value: predicted.get(tag.value, MISSING) == truth[tag.value] for tag in tags}
    return by_tag, failed, is_failure(predicted)


def tag_metrics(predictions: Sequence[str], ground_truth: Sequence[Mapping[str, str]]) -> dict:
    """Computes the tag metrics of section 4.2 over paired predictions and true tag sets.

    Args:
        predictions: Predicted sentences.
        ground_truth: True tag sets, one per prediction.

    Returns:
        `{metric: percentage (0-100) or None, ..., "n": number of sentences, "counts": {metric: number of
        comparisons}, "correct": {metric: number correct}}` for every `TagMetric` (Outcome and Failure
        only where a truth or a prediction is a failure); a metric with no applicable comparison is None.

    Raises:
        ValueError: If the lengths differ or a ground-truth tag set is invalid.
    """
    if len(predictions) != len(ground_truth):
        raise ValueError(f"{len(predictions)} predictions but {len(ground_truth)} ground-truth tag sets")
    counts: Counter[TagMetric] = Counter()
    correct: Counter[TagMetric] = Counter()
    any_failure = False
    for prediction, truth in zip(predictions, ground_truth, strict=True):
        by_tag, failed, said_failed = _compare(prediction, truth)
        any_failure = any_failure or failed or said_failed
        if not failed:  # a success's outcome is implicit: right unless the sentence says it failed
            by_tag = by_tag | {Tag.OUTCOME.value: not said_failed}
        for tag, ok in by_tag.items():
            metric = TAG_METRIC[Tag(tag)]
            counts[metric] += 1
            correct[metric] += ok
        object_color = [
            ok for tag, ok in by_tag.items() if TAG_METRIC[Tag(tag)] in (TagMetric.OBJECT, TagMetric.COLOR)
        ]
        metrics_here = {TAG_METRIC[Tag(tag)] for tag in by_tag}
        if TagMetric.OBJECT in metrics_here and TagMetric.COLOR in metrics_here:
            counts[TagMetric.OBJECT_COLOR] += 1
            correct[TagMetric.OBJECT_COLOR] += all(object_color)
        counts[TagMetric.ALL] += 1
        correct[TagMetric.ALL] += all(by_tag.values())
    metrics = [m for m in TagMetric if any_failure or m not in OUTCOME_METRICS]
    result: dict = {m.value: (100.0 * correct[m] / counts[m] if counts[m] else None) for m in metrics}
    result["n"] = len(predictions)
    result["counts"] = {m.value: counts[m] for m in metrics}
    result["correct"] = {m.value: correct[m] for m in metrics}
    return result


def _all_right(prediction: str, truth: Mapping[str, str]) -> bool:
    """The All metric of one sentence: every tag right, the outcome too."""
    by_tag, failed, said_failed = _compare(prediction, truth)
    return all(by_tag.values()) and (failed or not said_failed)


class TagAccuracy:
    """The All tag metric behind the caption-metric interface (`compute_score`, `__str__`)."""

    def compute_score(
        self, gts_tags: Mapping[str, Mapping[str, str]], res: Mapping[str, Sequence[str]]
    ) -> tuple[float, list[float]]:
        """Scores predicted captions against true tag sets.

        Args:
            gts_tags: Item id -> true tag set (in place of the reference captions of caption metrics).
            res: Item id -> predicted captions; the first one is scored, an empty list scores 0.

        Returns:
            `(score, per_item)`: per_item is 1.0 where every tag of the item is right, else 0.0, in the
            order of `gts_tags`; score is their mean, a fraction in [0, 1] like the other caption metrics
            (`tag_metrics` reports the same quantity as a percentage).

        Raises:
            ValueError: If the ids differ, there are no items, or a tag set is invalid.
        """
        if set(gts_tags) != set(res):
            missing, extra = sorted(set(gts_tags) - set(res)), sorted(set(res) - set(gts_tags))
            raise ValueError(f"ids differ: missing predictions for {missing[:5]}, unknown ids {extra[:5]}")
        if not gts_tags:
            raise ValueError("no items to score")
        per_item = [
            float(_all_right(res[key][0] if res[key] else "", truth)) for key, truth in gts_tags.items()
        ]
        return sum(per_item) / len(per_item), per_item

    def __str__(self) -> str:
        return "TagAll"
