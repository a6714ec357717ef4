"""Configurations of the study commands: ``StudyScale``, ``ComparisonConfig``, ``GeneralizationConfig``."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import draccus

from robodesc.data import DatasetConfig
from robodesc.models.captioner import CaptionerConfig
from robodesc.models.m2t import M2TConfig
from robodesc.run_options import RunOptions
from robodesc.study_report import GENERALIZATION_NAMES, ROWS, TABLE_ROWS

# Model widths per `--scale.size`: (captioner fields, M2T fields). "thesis" is both models' thesis preset.
SIZES: dict[str, tuple[dict, dict]] = {
    "tiny": (
        {"hidden": 32, "embed_dim": 16, "n_joint_steps": 16},
        {"d_model": 32, "n_heads": 4, "d_ff": 64, "n_layers": 2, "n_memory": 8, "n_joint_steps": 16},
    ),
    "cpu": ({}, {}),
    "thesis": (
        dataclasses.asdict(CaptionerConfig.preset("thesis")),
        dataclasses.asdict(M2TConfig.preset("thesis")),
    ),
}


@dataclass
class StudyScale:
    """How big a study run is.

    Attributes:
        size: Model widths: "tiny" (test suite), "cpu" (the models' defaults) or "thesis" (thesis presets).
        steps: Optimizer steps per trained row.
        episodes: Use at most this many training episodes (None: all).
        eval_episodes: Evaluate at most this many episodes per dataset (None: all).
        batch_size: Training batch size (samples); evaluation decodes in batches of 32 episodes.
        n_passes: Passes of the stochastic forward pass behind the per-word variance figure.
        select_every: Steps between the checkpoints scored on the validation split (greedy, tag "All");
            the best one is the row's model for that seed.
    """

    # Model widths: tiny | cpu | thesis
    size: str = "cpu"
    # Optimizer steps per row
    steps: int = 5000
    # Training episodes cap (None: all)
    episodes: int | None = None
    # Evaluated episodes cap per dataset (None: all)
    eval_episodes: int | None = None
    # Training batch size
    batch_size: int = 32
    # Stochastic forward passes of the variance figure
    n_passes: int = 100
    # Steps between checkpoints scored on the validation split
    select_every: int = 500

    def __post_init__(self) -> None:
        if self.size not in SIZES:
            raise ValueError(f"`size` must be one of {sorted(SIZES)}. Got {self.size!r}.")
        for name in ("steps", "batch_size", "n_passes", "select_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1. Got {getattr(self, name)!r}.")
        for name in ("episodes", "eval_episodes"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1 or None. Got {getattr(self, name)!r}.")


@dataclass
class ComparisonConfig(RunOptions):
    """Configuration of ``python -m robodesc.study comparison`` (Table 4.2).

    Attributes:
        train: Training dataset (``--split train``).
        val: Validation dataset (``--split val``): chooses each row's checkpoint and the best row.
        test: Test dataset (``--split test``), read once per chosen checkpoint.
        output_dir: Study folder (see the module docstring).
        scale: Size of the run.
        rows: Rows to run, a subset of ``ROWS`` keys (default: the thesis' five; the ablation rows of the
            both row are scored on the validation split only).
        lr: Peak learning rate of the captioner rows (thesis Adam 1e-3).
        m2t_lr: Peak learning rate of the M2T rows (transformers want a smaller one).
        warmup_steps: Linear warm-up steps of every row (M2T relies on it).
        seeds: Training seeds of every row (cells are mean ± sd over them).
        caption_metrics: Also compute BLEU/METEOR/ROUGE-L/CIDEr-D (needs Java).
        figures: Draw the evaluation figures.
        rerun: Retrain rows that already have results.
        num_threads: torch CPU threads.
        device: "cpu" or "cuda".
        progress: Progress bars.
    """

    # Training dataset: --train.root=DIR or --train.repo_id=ID
    train: DatasetConfig
    # Validation dataset: --val.root=DIR (chooses checkpoints and the best row)
    val: DatasetConfig
    # Test dataset: --test.root=DIR
    test: DatasetConfig
    # Study folder
    output_dir: str = "outputs/study"
    # Size of the run (--scale.size, --scale.steps, --scale.episodes, ...)
    scale: StudyScale = field(default_factory=StudyScale)
    # Rows to run (default: all five)
    rows: list[str] | None = None
    # Peak learning rate of our captioner
    lr: float = 1e-3
    # Peak learning rate of M2T
    m2t_lr: float = 3e-4
    # Warm-up steps
    warmup_steps: int = 200
    # Training seeds of every row
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    # BLEU-1..4, METEOR, ROUGE-L, CIDEr-D
    caption_metrics: bool = True
    # Evaluation figures
    figures: bool = True
    # Retrain rows that already have results
    rerun: bool = False
    # cpu | cuda
    device: str = "cpu"

    def __post_init__(self) -> None:
        unknown = sorted(set(self.rows or ()) - set(ROWS))
        if unknown or self.rows == []:
            raise ValueError(f"`rows` must be a non-empty subset of {list(ROWS)}. Got {self.rows!r}.")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"`seeds` must be a non-empty list of distinct seeds. Got {self.seeds!r}.")

    @property
    def row_keys(self) -> list[str]:
        """The rows to run."""
        return list(self.rows or TABLE_ROWS)


@dataclass
class GeneralizationSets:
    """The four generalization sets of Table 4.3; give any subset (``--sets.lighting.root=DIR``)."""

    # Glass never exchanged and jar never poured in training
    cogent_action: DatasetConfig | None = None
    # Random light colour
    lighting: DatasetConfig | None = None
    # Geometric object variations
    object_variation: DatasetConfig | None = None
    # Object yaw +-40 degrees, hence different motions
    motion_variation: DatasetConfig | None = None


@dataclass
class GeneralizationConfig(RunOptions):
    """Configuration of ``python -m robodesc.study generalization`` (Table 4.3).

    Attributes:
        checkpoint: Checkpoint (folder, training output_dir or Hub id), or a ``comparison.json`` whose best
            row (highest validation "All") is used, with the checkpoint of each of its seeds.
        sets: Generalization datasets (at least one).
        output_dir: Study folder.
        eval_episodes: Evaluate at most this many episodes per set (None: all).
        n_passes: Stochastic forward passes of the variance figure (with ``figures``).
        caption_metrics: Also compute BLEU/METEOR/ROUGE-L/CIDEr-D.
        figures: Draw the evaluation figures.
        num_threads: torch CPU threads.
        device: "cpu" or "cuda".
        progress: Progress bars.
    """

    # Checkpoint, or comparison.json (its best row)
    checkpoint: str
    # --sets.cogent_action.root=DIR, --sets.lighting.root, --sets.object_variation.root, ...
    sets: GeneralizationSets = field(default_factory=GeneralizationSets)
    # Study folder
    output_dir: str = "outputs/study"
    # Evaluated episodes cap per set (None: all)
    eval_episodes: int | None = None
    # Stochastic forward passes of the variance figure
    n_passes: int = 100
    # BLEU-1..4, METEOR, ROUGE-L, CIDEr-D
    caption_metrics: bool = True
    # Evaluation figures
    figures: bool = False
    # cpu | cuda
    device: str = "cpu"

    def __post_init__(self) -> None:
        if not any(getattr(self.sets, f.name) for f in dataclasses.fields(GeneralizationSets)):
            raise ValueError(
                f"`sets` needs at least one of {list(GENERALIZATION_NAMES)} (e.g. --sets.lighting.root=DIR)."
            )
        if self.eval_episodes is not None and self.eval_episodes < 1:
            raise ValueError(f"`eval_episodes` must be >= 1 or None. Got {self.eval_episodes!r}.")
        if self.n_passes < 1:
            raise ValueError(f"`n_passes` must be >= 1. Got {self.n_passes!r}.")


def command_line(command: str, cfg: object) -> str:
    """The ``python -m robodesc.study`` command that reproduces ``cfg`` (defaults included)."""

    def flat(prefix: str, value: object) -> list[str]:
        if isinstance(value, dict):
            return [a for k, v in value.items() for a in flat(f"{prefix}.{k}" if prefix else k, v)]
        if value is None:
            return []
        if isinstance(value, list):
            return [f"--{prefix}=[{','.join(map(str, value))}]"]
        return [f"--{prefix}={json.dumps(value) if isinstance(value, bool) else value}"]

    return f"python -m robodesc.study {command} " + " ".join(flat("", draccus.encode(cfg)))
