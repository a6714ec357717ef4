"""The whole product on a small embedded default, in one run (what `make demo` calls).

    python -m robodesc.demo --output_dir demo_output

Records a few episodes of every implemented task into `<output_dir>/dataset` (a LeRobotDataset) and
says where it is and how to load it. Each stage is skipped when its output is already complete, so an
interrupted demo continues where it stopped.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path

import draccus

logger = logging.getLogger(__name__)


@dataclass
class DemoConfig:
    """Configuration of the demo.

    Attributes:
        output_dir: Where everything goes.
        episodes_per_task: Episodes recorded per implemented task.
        seed: Base seed of the recording.
    """

    # Where the dataset (and later the model and cards) go
    output_dir: str = "demo_output"
    # Episodes recorded per implemented task
    episodes_per_task: int = 2
    # Base seed of the recording
    seed: int = 0

    def __post_init__(self):
        if self.episodes_per_task <= 0:
            raise ValueError(f"episodes_per_task must be positive; got {self.episodes_per_task}")


def run(cfg: DemoConfig) -> dict:
    """Runs the demo stages; returns what each produced."""
    from dataset_builder.record import RecordConfig, record
    from dataset_builder.tasks import TASKS

    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_tasks = len(TASKS)
    rec = RecordConfig(
        tasks="all",
        episodes=cfg.episodes_per_task * n_tasks,
        root=str(out / "dataset"),
        repo_id="local/robodesc_demo",
        seed=cfg.seed,
    )
    summary = record(rec)
    print(summary.report())  # noqa: T201
    print(  # noqa: T201
        "\nLoad the dataset with:\n"
        "  from lerobot.datasets import LeRobotDataset\n"
        f"  ds = LeRobotDataset({rec.repo_id!r}, root={str(rec.dataset_root())!r})\n"
        "  ds[0]['task'], ds[0]['observation.state'], ds[0]['observation.images.front']"
    )
    return {"dataset": rec.dataset_root(), "record": summary}


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg = draccus.parse(DemoConfig, args=argv)
    run(cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
