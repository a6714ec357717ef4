r"""Train and evaluate the step segmenter: an episode's subtask sequence and times from its joint trace.

    python -m robodesc.steps train --train.root=data/robodesc --val.root=data/robodesc_val \
        --output_dir=outputs/steps
    python -m robodesc.steps evaluate --checkpoint=outputs/steps --dataset.root=data/robodesc_test

The targets are the datasets' own `subtask` rows (`dataset_builder.language_rows`), read back into
steps through the inverse template engine (`language.step_sentences.read_steps`); the model sees only
the (T, 14) joint trace. Training keeps the checkpoint that does best on the validation split (exact
sequences first, then boundary error); evaluation reports, on the dataset it is given:

- exact-sequence accuracy: the share of episodes whose decoded steps (kind and robot, in order) are the
  recorded ones;
- mean boundary error (s): |decoded - recorded| start time of each step after the first, over the
  episodes decoded exactly.
"""

from __future__ import annotations

import json
import logging
import random
import sys
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
import torch
from draccus.utils import ParsingError
from torch.nn.utils.rnn import pad_sequence
from tqdm import tqdm

from dataset_builder.language.step_sentences import read_steps
from robodesc.data import DatasetConfig, EpisodeIndex
from robodesc.data.episodes import DatasetFormatError
from robodesc.models.steps import StepsConfig, StepSegmenter, Template
from robodesc.models.steps.modeling_steps import IGNORE, frame_labels, template_of

logger = logging.getLogger(__name__)


@dataclass
class StepsTrainConfig:
    """``python -m robodesc.steps train``.

    Attributes:
        train: The training dataset.
        val: The validation dataset that picks the checkpoint (None: the last epoch's).
        output_dir: Where the checkpoint (config.json, model.safetensors) and results.json go.
        model: The model's settings.
        epochs: Passes over the training episodes.
        batch_size: Episodes per step.
        lr: Adam learning rate.
        seed: Seed of the initialisation and the episode order.
        num_threads: torch CPU threads.
    """

    # Training dataset (--train.root=DIR)
    train: DatasetConfig
    # Validation dataset that picks the checkpoint (--val.root=DIR)
    val: DatasetConfig | None = None
    # Output folder of the checkpoint and results.json
    output_dir: str = "outputs/steps"
    # Model settings (--model.hidden=64 ...)
    model: StepsConfig = field(default_factory=StepsConfig)
    # Passes over the training episodes
    epochs: int = 40
    # Episodes per optimizer step
    batch_size: int = 16
    # Adam learning rate
    lr: float = 3e-3
    # Seed of the initialisation and the episode order
    seed: int = 0
    # torch CPU threads
    num_threads: int = 1

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0:
            got = f"{self.epochs}, {self.batch_size}, {self.lr}"
            raise ValueError(f"`epochs`, `batch_size` and `lr` must be positive. Got {got}.")


@dataclass
class StepsEvalConfig:
    """``python -m robodesc.steps evaluate``.

    Attributes:
        checkpoint: A folder written by ``robodesc.steps train``.
        dataset: The dataset to evaluate on.
        output: JSON file for the results (None: printed only).
        num_threads: torch CPU threads.
    """

    # Checkpoint folder written by `robodesc.steps train`
    checkpoint: str
    # Dataset to evaluate on (--dataset.root=DIR)
    dataset: DatasetConfig
    # JSON file for the results (default: printed only)
    output: str | None = None
    # torch CPU threads
    num_threads: int = 1


@dataclass
class Episode:
    """One episode as the segmenter sees it: the trace, and the recorded steps to learn or score."""

    joints: torch.Tensor
    template: Template
    starts: list[int]


def load_episodes(config: DatasetConfig) -> tuple[list[Episode], int]:
    """The episodes of a dataset whose subtask rows read back to its tags, and the dataset's fps.

    Raises:
        DatasetFormatError: The dataset has no subtask rows at all.
    """
    index = EpisodeIndex.load(config)
    out, skipped = [], 0
    for i in range(len(index)):
        rows = index.subtasks(i)
        tags = json.loads(index.tags[i])
        read, steps = read_steps([text for _, text in rows])
        if not rows or read != tags:
            skipped += 1
            continue
        template = template_of(tags["task"], tags.get("agent") or tags["agent1"])
        if tuple(steps) != template.steps:  # a step with no frame of its own (a low fps)
            skipped += 1
            continue
        out.append(Episode(index.joints(i), template, [round(t * index.fps) for t, _ in rows]))
    if not out:
        raise DatasetFormatError(f"Dataset {config.name} has no episodes with subtask rows to learn from.")
    if skipped:
        logger.warning(
            "%s: %d episodes without a full, readable step sequence were left out", config.name, skipped
        )
    return out, index.fps


def batch_of(episodes: list[Episode]) -> dict[str, torch.Tensor]:
    """Padded (B, T, 14) joints, (B,) lengths and (B, T) frame labels (IGNORE where padded)."""
    labels = [torch.from_numpy(frame_labels(e.template, e.starts, len(e.joints))) for e in episodes]
    return {
        "joints": pad_sequence([e.joints for e in episodes], batch_first=True),
        "lengths": torch.tensor([len(e.joints) for e in episodes]),
        "labels": pad_sequence(labels, batch_first=True, padding_value=IGNORE),
    }


def score(model: StepSegmenter, episodes: list[Episode]) -> dict:
    """Exact-sequence accuracy and mean boundary error (s), overall and per task (module docstring)."""
    model.eval()
    fps = model.config.fps
    exact, errors, per_task = [], [], {}
    for e in episodes:
        seg = model.segment(e.joints)
        ok = seg.template.steps == e.template.steps
        exact.append(ok)
        per_task.setdefault(e.template.task.value, []).append(ok)
        if ok:
            errors += [abs(a - b) / fps for a, b in zip(seg.starts[1:], e.starts[1:], strict=True)]
    return {
        "episodes": len(episodes),
        "exact_sequence_accuracy": float(np.mean(exact)),
        # None where no episode was decoded exactly
        "mean_boundary_error_s": float(np.mean(errors)) if errors else None,
        "boundaries_within_0.2_s": float(np.mean(np.asarray(errors) <= 0.2 + 1e-9)) if errors else None,
        "per_task_exact": {t: float(np.mean(v)) for t, v in sorted(per_task.items())},
    }


def _better(a: dict, b: dict | None) -> bool:
    def key(s: dict) -> tuple[float, float]:
        error = s["mean_boundary_error_s"]
        return s["exact_sequence_accuracy"], -(error if error is not None else float("inf"))

    return b is None or key(a) > key(b)


def train(cfg: StepsTrainConfig) -> dict:
    """Trains the segmenter; returns the chosen checkpoint's validation (or training) scores."""
    torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(cfg.seed)
    episodes, fps = load_episodes(cfg.train)
    val = load_episodes(cfg.val)[0] if cfg.val is not None else None
    cfg.model.fps = fps
    model = StepSegmenter(cfg.model)
    model.fit_normalization([e.joints for e in episodes])
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs)
    rng, best, out = random.Random(cfg.seed), None, Path(cfg.output_dir)
    for epoch in tqdm(range(cfg.epochs), desc="training steps", unit="epoch"):
        model.train()
        order = rng.sample(episodes, len(episodes))
        for k in range(0, len(order), cfg.batch_size):
            loss, _ = model(batch_of(order[k : k + cfg.batch_size]))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
        sched.step()
        if val is not None or epoch == cfg.epochs - 1:
            scores = score(model, val if val is not None else episodes) | {"epoch": epoch + 1}
            logger.info("epoch %d: %s", epoch + 1, scores)
            if _better(scores, best):
                best = scores
                model.save_pretrained(out)
    (out / "results.json").write_text(json.dumps({"split": "val" if val else "train", **best}, indent=2))
    return best


def evaluate(cfg: StepsEvalConfig) -> dict:
    """Scores a checkpoint on a dataset."""
    torch.set_num_threads(cfg.num_threads)
    if not (Path(cfg.checkpoint) / "config.json").is_file():
        raise ValueError(f"--checkpoint={cfg.checkpoint} is not a folder written by `robodesc.steps train`.")
    model = StepSegmenter.from_pretrained(cfg.checkpoint)
    episodes, fps = load_episodes(cfg.dataset)
    if fps != model.config.fps:
        raise ValueError(f"The model reads {model.config.fps} fps traces; {cfg.dataset.name} is {fps} fps.")
    scores = score(model, episodes)
    if cfg.output is not None:
        Path(cfg.output).write_text(json.dumps(scores, indent=2))
    return scores


COMMANDS = {"train": (StepsTrainConfig, train), "evaluate": (StepsEvalConfig, evaluate)}


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: ``python -m robodesc.steps train|evaluate ...``; prints the scores as JSON."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in COMMANDS:
        print(f"usage: python -m robodesc.steps {{{'|'.join(COMMANDS)}}} --help", file=sys.stderr)  # noqa: T201
        return 2
    config_cls, run = COMMANDS[argv[0]]
    try:
        scores = run(draccus.parse(config_cls, args=argv[1:]))
    except (ValueError, DatasetFormatError, FileNotFoundError, ParsingError) as e:
        print(f"error: {e}", file=sys.stderr)  # noqa: T201
        return 2
    print(json.dumps(scores, indent=2))  # noqa: T201
    return 0


if __name__ == "__main__":
    sys.exit(main())
