"""Recording conditions: the standard splits and the generalization sets of the thesis' Table 4.3.

- ``standard``: the train and test splits. The cogent-action pairs (`COGENT_ACTION`) are held out.
- ``cogent_action``: only the held-out pairs (the glass in Exchange, the jar in Pour), never seen in training.
- ``lighting``, ``object_variation``, ``motion_variation``: the standard episodes under a changed light,
  object geometry, or object yaw (see `apply_condition`); the held-out pairs stay held out, so each set
  changes one factor.
"""

from __future__ import annotations

from dataclasses import replace

from dataset_builder.language.schema import GraspObject, Task
from dataset_builder.tasks.base import Choices

STANDARD = "standard"
COGENT = "cogent_action"
CONDITIONS = (STANDARD, COGENT, "lighting", "object_variation", "motion_variation")
# (task, object) pairs that never appear in the standard splits and are the whole cogent-action set.
COGENT_ACTION: tuple[tuple[Task, GraspObject], ...] = (
    (Task.EXCHANGE, GraspObject.GLASS),
    (Task.POUR, GraspObject.JAR),
)


def check_condition(condition: str) -> str:
    """`condition` if known, else ValueError naming the valid ones."""
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; valid: {list(CONDITIONS)}")
    return condition


def condition_tasks(condition: str, tasks: list[Task]) -> list[Task]:
    """The tasks a condition records out of `tasks` (the cogent-action set only has Exchange and Pour)."""
    if check_condition(condition) != COGENT:
        return tasks
    kept = [t for t in tasks if any(t is pt for pt, _ in COGENT_ACTION)]
    if not kept:
        raise ValueError(
            f"condition {COGENT!r} records only {sorted({t.value for t, _ in COGENT_ACTION})}; "
            f"none of them is in the tasks {[t.value for t in tasks]}"
        )
    return kept


def condition_choices(condition: str, choices: Choices) -> Choices:
    """`choices` with the held-out pairs excluded (every condition) or made the only ones (cogent action)."""
    if check_condition(condition) == COGENT:
        return replace(choices, only=COGENT_ACTION)
    return replace(choices, exclude=COGENT_ACTION)
