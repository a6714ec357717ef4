"""The tasks of the thesis, one file each, registered in an explicit dict."""

from dataset_builder.language.schema import Task
from dataset_builder.tasks.base import Choices, EpisodeSpec, TaskBase
from dataset_builder.tasks.exchange import ExchangeTask
from dataset_builder.tasks.open import OpenTask
from dataset_builder.tasks.pick import PickTask
from dataset_builder.tasks.pour import PourTask
from dataset_builder.tasks.twist import TwistTask

TASKS: dict[Task, type[TaskBase]] = {
    Task.PICK: PickTask,
    Task.EXCHANGE: ExchangeTask,
    Task.TWIST: TwistTask,
    Task.OPEN: OpenTask,
    Task.POUR: PourTask,
}

__all__ = ["TASKS", "Choices", "EpisodeSpec", "TaskBase"]
