"""Tag metrics of thesis section 4.2 for the captioner: predicted sentences against the dataset's tags.

A thin adapter over ``dataset_builder.language.tag_metrics`` (the inverse template engine parses each
prediction back into tags): it takes the tags as the JSON strings stored in the dataset's
``annotation.tags`` feature and names the eight metrics in the column order of Table 4.2.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from dataset_builder.language import TagAccuracy, TagMetric, tag_correctness, tag_metrics
from dataset_builder.language.metrics import OUTCOME_METRICS
from dataset_builder.language.schema import is_failure

TAG_METRIC_KEYS: tuple[str, ...] = tuple(m.value for m in TagMetric if m not in OUTCOME_METRICS)
"""action, agent, direction, object, color, quantity, object_color, all (Table 4.2 order)."""

FAILURE_METRIC_KEYS: tuple[str, ...] = tuple(m.value for m in OUTCOME_METRICS)
"""outcome, failure: in a result only where the evaluation holds failure episodes (or sentences)."""

TAG_METRIC_NAMES: dict[str, str] = {
    "action": "Action",
    "agent": "Agent",
    "direction": "Direction",
    "object": "Object",
    "color": "Color",
    "quantity": "Quantity",
    "object_color": "Object & Color",
    "all": "All",
}
"""Column headers of Table 4.2."""


def parse_tags(tags: str | dict) -> dict[str, str]:
    """Tags of one episode from the dataset's JSON string (a dict passes through)."""
    if isinstance(tags, dict):
        return tags
    data = json.loads(tags)
    if not isinstance(data, dict):
        raise ValueError(f"Tags must be a JSON object. Got {tags!r}.")
    return data


def compute_tag_metrics(predictions: Sequence[str], tags: Sequence[str | dict]) -> dict:
    """The eight tag metrics (percentages) plus counts.

    Args:
        predictions: Predicted sentences.
        tags: True tags of each prediction (JSON strings as stored in the dataset, or dicts).

    Returns:
        ``{action, agent, direction, object, color, quantity, object_color, all}`` as percentages (None
        where no prediction has that tag, e.g. quantity without Pour), and ``n``, ``counts``, ``correct``.
    """
    return tag_metrics(list(predictions), [parse_tags(t) for t in tags])


def per_task_metrics(predictions: Sequence[str], tags: Sequence[str | dict]) -> dict[str, dict]:
    """The tag metrics of each task's episodes on their own: ``{task: {metric: percentage or None}}``.

    Shows where the errors are (e.g. quantity exists only in Pour, so a low "all" may be one task's doing).
    """
    groups: dict[str, tuple[list[str], list[dict]]] = {}
    for p, t in zip(predictions, tags, strict=True):
        t = parse_tags(t)
        preds, group_tags = groups.setdefault(str(t.get("task", "")), ([], []))
        preds.append(p)
        group_tags.append(t)
    return {
        task: {k: v for k, v in tag_metrics(preds, group_tags).items() if k in TAG_METRIC_KEYS}
        for task, (preds, group_tags) in sorted(groups.items())
    }


def per_outcome_metrics(predictions: Sequence[str], tags: Sequence[str | dict]) -> dict[str, dict]:
    """The tag metrics of the successful and of the failed episodes apart; ``{}`` without a failure.

    A failure-aware captioner must name failures without naming successes worse, so the two are scored
    on their own: ``{"success": {metric: %, "n": k}, "failed": {..., "per_phase": {phase: All %}}}``.
    """
    groups: dict[str, tuple[list[str], list[dict]]] = {"success": ([], []), "failed": ([], [])}
    for p, t in zip(predictions, tags, strict=True):
        t = parse_tags(t)
        preds, group_tags = groups["failed" if is_failure(t) else "success"]
        preds.append(p)
        group_tags.append(t)
    if not groups["failed"][0]:
        return {}
    keys = TAG_METRIC_KEYS + FAILURE_METRIC_KEYS
    result = {}
    for outcome, (preds, group_tags) in groups.items():
        if preds:
            scores = tag_metrics(preds, group_tags)
            result[outcome] = {k: scores.get(k) for k in keys} | {"n": len(preds)}
    if "success" in result and result["success"]["outcome"] is None:  # no sentence of them said "failed"
        result["success"]["outcome"] = 100.0
    phases: dict[str, list[bool]] = {}
    for p, t in zip(*groups["failed"], strict=True):  # a failure's tags include outcome, phase and result
        phases.setdefault(str(t["failure"]), []).append(all(tag_correctness(p, t).values()))
    result["failed"]["per_phase"] = {f: 100.0 * sum(v) / len(v) for f, v in sorted(phases.items())}
    result["failed"]["phase_counts"] = {f: len(v) for f, v in sorted(phases.items())}
    return result


def per_item_correctness(predictions: Sequence[str], tags: Sequence[str | dict]) -> list[dict[str, bool]]:
    """Per prediction, which of its task's tags are right (for predictions.jsonl)."""
    return [tag_correctness(p, parse_tags(t)) for p, t in zip(predictions, tags, strict=True)]


def predicted_tag_accuracy(
    predicted: Sequence[dict[str, str]], truth: Sequence[str | dict]
) -> dict[str, float]:
    """Percent of episodes whose tag a model answered right, per key, over the episodes that have the key.

    Args:
        predicted: A model's own answer per episode, ``{key: value}`` (``RobodescModel.predict_tags``).
        truth: The episodes' stored tags.
    """
    right: dict[str, int] = {}
    seen: dict[str, int] = {}
    for pred, t in zip(predicted, truth, strict=True):
        for key, value in parse_tags(t).items():
            if key == "task" or key not in pred:
                continue
            seen[key] = seen.get(key, 0) + 1
            right[key] = right.get(key, 0) + int(pred[key] == str(value))
    return {key: 100.0 * right[key] / seen[key] for key in sorted(seen)}


def predicted_tag_all(
    predicted: Sequence[dict[str, str]], truth: Sequence[str | dict]
) -> tuple[float, dict[str, float]]:
    """The thesis' "all" metric of tag answers: percent of episodes with every tag of their task right.

    Returns:
        The percent over all episodes and per task (by the episodes' ``task`` tag).
    """
    right: dict[str, list[bool]] = {}
    for pred, t in zip(predicted, truth, strict=True):
        tags = parse_tags(t)
        ok = all(pred.get(k) == str(v) for k, v in tags.items() if k != "task")
        right.setdefault(str(tags.get("task", "-")), []).append(ok)
    n = sum(len(v) for v in right.values())
    per_task = {task: 100.0 * sum(v) / len(v) for task, v in sorted(right.items())}
    return 100.0 * sum(sum(v) for v in right.values()) / max(n, 1), per_task


__all__ = [
    "TAG_METRIC_KEYS",
    "TAG_METRIC_NAMES",
    "TagAccuracy",
    "compute_tag_metrics",
    "parse_tags",
    "per_item_correctness",
    "per_outcome_metrics",
    "per_task_metrics",
    "predicted_tag_accuracy",
    "predicted_tag_all",
]
