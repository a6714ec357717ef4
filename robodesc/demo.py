"""The whole product on a small embedded default, in one run (what `make demo` calls).

    python -m robodesc.demo --output_dir demo_output

Records a few episodes of every implemented task into `<output_dir>/dataset` (a LeRobotDataset, with
its card) and a disjoint test split into `<output_dir>/dataset_test`, validates both, trains the
captioner for a few steps (`<output_dir>/model`) and evaluates it on the test split
(`<output_dir>/eval/results.json`, `results.md`, figures), and renders the model card
(`<output_dir>/model/README.md`, the metrics as model-index YAML). A few steps on a handful of episodes shows
the pipeline, not the quality: see the README for the full-size commands and numbers. Recording
resumes where an interrupted demo stopped.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path

import draccus

logger = logging.getLogger(__name__)

# The released captioner kept in the repository (`robodesc.release`; its card holds its results)
RELEASE = Path(__file__).resolve().parents[1] / "models" / "robodesc-captioner"


@dataclass
class DemoConfig:
    """Configuration of the demo.

    Attributes:
        output_dir: Where everything goes.
        episodes_per_task: Episodes recorded per implemented task.
        seed: Base seed of the recording.
        test_episodes_per_task: Test-split episodes per implemented task.
        train_steps: Training steps of the captioner (0: record only).
        release: The released checkpoint that annotates the test-split episodes ("": skip that stage).
    """

    # Where the dataset (and later the model and cards) go
    output_dir: str = "demo_output"
    # Episodes recorded per implemented task
    episodes_per_task: int = 2
    # Base seed of the recording
    seed: int = 0
    # Test-split episodes per implemented task
    test_episodes_per_task: int = 1
    # Training steps of the captioner (0: record only)
    train_steps: int = 60
    # Released checkpoint that annotates the fresh test-split episodes ("" skips it)
    release: str = str(RELEASE)

    def __post_init__(self):
        if self.episodes_per_task <= 0:
            raise ValueError(f"episodes_per_task must be positive; got {self.episodes_per_task}")


def run(cfg: DemoConfig) -> dict:
    """Runs the demo stages; returns what each produced."""
    from dataset_builder.record import RecordConfig, record
    from dataset_builder.tasks import TASKS
    from dataset_builder.validate import validate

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
    test = RecordConfig(
        tasks="all",
        episodes=cfg.test_episodes_per_task * n_tasks,
        split="test",
        root=str(out / "dataset_test"),
        repo_id="local/robodesc_demo_test",
        seed=cfg.seed,
    )
    results: dict = {"dataset": rec.dataset_root(), "test_dataset": test.dataset_root()}
    for c in (rec, test):
        summary = record(c)
        print(summary.report())  # noqa: T201
        report = validate(c.dataset_root())
        print(report.text().splitlines()[-1])  # noqa: T201
    print(  # noqa: T201
        "\nLoad the dataset with:\n"
        "  from lerobot.datasets import LeRobotDataset\n"
        f"  ds = LeRobotDataset({rec.repo_id!r}, root={str(rec.dataset_root())!r})\n"
        "  ds[0]['task'], ds[0]['observation.state'], ds[0]['observation.images.front']\n"
        f"Its card: {rec.dataset_root() / 'README.md'}"
    )
    if cfg.train_steps > 0:
        results.update(train_and_evaluate(cfg, rec, test, out))
    if cfg.release and not Path(cfg.release).is_dir():
        print(f"\nNo released captioner at {cfg.release}: the annotation stage is skipped.")  # noqa: T201
    elif cfg.release:
        annotated = out / "annotated"
        results["release_metrics"] = annotate_with_release(cfg.release, test.dataset_root(), annotated)
    return results


def annotate_with_release(release: str, root: Path, target: Path) -> dict:
    """Annotates the episodes at ``root`` with the released checkpoint; prints its sentences and metrics.

    The demo's test-split seeds are outside the release's training seeds: what a trained model does on
    episodes it never saw, beside the true sentences.
    """
    from robodesc.annotate import AnnotateConfig, annotate
    from robodesc.annotate_write import JOURNAL_FILE, read_journal
    from robodesc.data.episodes import DatasetConfig, EpisodeIndex
    from robodesc.metrics import compute_tag_metrics

    dataset = DatasetConfig(root=str(root))
    annotate(AnnotateConfig(checkpoint=release, dataset=dataset, output_root=str(target), workers=1))
    lines = read_journal(target / "meta" / JOURNAL_FILE)
    index = EpisodeIndex.load(dataset)
    predicted = [lines[e]["sentence"] for e in index.episode_ids]
    metrics = compute_tag_metrics(predicted, index.tags)
    print(f"\nThe released captioner ({release}) on these episodes:")  # noqa: T201
    for p, t in zip(predicted, index.tasks, strict=True):
        print(f"  predicted: {p}\n  true:      {t}")  # noqa: T201
    print(f"All {metrics['all']:.1f}% of {len(predicted)} episodes; annotated dataset: {target}")  # noqa: T201
    return metrics


def train_and_evaluate(cfg: DemoConfig, rec, test, out: Path) -> dict:
    """Trains the captioner briefly on the demo data and evaluates it on the test split."""
    from robodesc.data.episodes import DatasetConfig
    from robodesc.evaluate import EvalConfig, evaluate
    from robodesc.train import TrainConfig, train

    model_dir = out / "model"
    tcfg = TrainConfig(
        dataset=DatasetConfig(root=str(rec.dataset_root())),
        val_dataset=DatasetConfig(root=str(test.dataset_root())),
        output_dir=str(model_dir),
        steps=cfg.train_steps,
        batch_size=16,
        eval_every=cfg.train_steps,
        save_every=cfg.train_steps,
        resume=(model_dir / "checkpoints" / "last").exists(),
    )
    train(tcfg)
    ecfg = EvalConfig(
        checkpoint=str(model_dir),
        dataset=DatasetConfig(root=str(test.dataset_root())),
        output_dir=str(out / "eval"),
        n_passes=50,
    )
    metrics = evaluate(ecfg)
    print(f"\nTrained {cfg.train_steps} steps; test results in {out / 'eval'}:")  # noqa: T201
    table = out / "eval" / "results.md"
    if table.is_file():
        print(table.read_text())  # noqa: T201
    from cards.model_card import write_model_card

    card = write_model_card(
        model_dir / "checkpoints" / "last", out / "eval" / "results.json", model_dir / "README.md"
    )
    print(f"Model card: {card}  (publish: python -m robodesc.hub push --checkpoint ... --repo-id NAME/ID)")  # noqa: T201
    return {"model": model_dir, "eval": out / "eval", "metrics": metrics, "model_card": card}


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg = draccus.parse(DemoConfig, args=argv)
    run(cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
