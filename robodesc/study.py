r"""The thesis' result tables, re-run: Table 4.2 (comparison) and Table 4.3 (generalization).

    # Table 4.2: train and evaluate the five rows (M2T, M2T+ctrl, ours control/image/both)
    python -m robodesc.study comparison --train.root=data/robodesc --test.root=data/robodesc_test \
        --output_dir=outputs/study --scale.size=cpu --scale.steps=20000

    # Table 4.3: evaluate the best row of the comparison on the generalization sets (any subset)
    python -m robodesc.study generalization --checkpoint=outputs/study/comparison.json \
        --sets.cogent_action.root=data/gen_cogent --sets.lighting.root=data/gen_lighting \
        --sets.object_variation.root=data/gen_objects --sets.motion_variation.root=data/gen_motion \
        --output_dir=outputs/study

    # the README's results section, from the two outputs above
    python -m robodesc.study readme --output_dir=outputs/study

``--scale`` sets the size of a run: model widths (``tiny`` for tests, ``cpu``, ``thesis``), optimizer steps,
and caps on the training and evaluation episodes, so the same commands run in the test suite and, at full
size, on a bigger machine. Layout of ``output_dir``::

    rows/<row>/train/     training output (checkpoints/last is the evaluated model)
    rows/<row>/eval/      robodesc.evaluate output (results.json, results.md, predictions.jsonl, figures/)
    comparison.md/.json   Table 4.2: our numbers beside the thesis'
    generalization/<set>/ robodesc.evaluate output per generalization set
    generalization.md/.json  Table 4.3 likewise

Every row is trained with the same loader, data, steps, seed and decoding (beam 5), and evaluated on the
last checkpoint (no model selection on the test set). A row whose ``eval/results.json`` exists is reused
when it was run with the same settings (``rows/<row>/study_row.json``; other settings are refused) unless
``--rerun=true``, and an interrupted row resumes its training, so a long study can be continued.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import draccus
from draccus.utils import ParsingError

from dataset_builder.cli import cli_main
from robodesc.data import DatasetConfig, EpisodeIndex
from robodesc.metrics import TAG_METRIC_KEYS
from robodesc.models import ModelConfig
from robodesc.models.captioner import CaptionerConfig
from robodesc.models.m2t import M2TConfig
from robodesc.study_report import (
    GENERALIZATION_NAMES,
    ROWS,
    THESIS_TABLE_4_2,
    THESIS_TABLE_4_3,
    ReadmeConfig,
    Row,
    comparison_markdown,
    generalization_markdown,
    write_results_section,
)

logger = logging.getLogger(__name__)

# Written beside a row's train/ and eval/ folders: the settings it was run with.
ROW_SETTINGS_FILE = "study_row.json"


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

    def __post_init__(self) -> None:
        if self.size not in SIZES:
            raise ValueError(f"`size` must be one of {sorted(SIZES)}. Got {self.size!r}.")
        for name in ("steps", "batch_size", "n_passes"):
            if getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1. Got {getattr(self, name)!r}.")
        for name in ("episodes", "eval_episodes"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1 or None. Got {getattr(self, name)!r}.")


@dataclass
class ComparisonConfig:
    """Configuration of ``python -m robodesc.study comparison`` (Table 4.2).

    Attributes:
        train: Training dataset.
        test: Test dataset (disjoint seeds).
        output_dir: Study folder (see the module docstring).
        scale: Size of the run.
        rows: Rows to run, a subset of ``ROWS`` keys (default: all five).
        lr: Peak learning rate of the captioner rows (thesis Adam 1e-3).
        m2t_lr: Peak learning rate of the M2T rows (transformers want a smaller one).
        warmup_steps: Linear warm-up steps of every row (M2T relies on it).
        seed: Seed of every row.
        caption_metrics: Also compute BLEU/METEOR/ROUGE-L/CIDEr-D (needs Java).
        figures: Draw the evaluation figures.
        rerun: Retrain rows that already have results.
        num_threads: torch CPU threads.
        device: "cpu" or "cuda".
        progress: Progress bars.
    """

    # Training dataset: --train.root=DIR or --train.repo_id=ID
    train: DatasetConfig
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
    # Seed of every row
    seed: int = 0
    # BLEU-1..4, METEOR, ROUGE-L, CIDEr-D
    caption_metrics: bool = True
    # Evaluation figures
    figures: bool = True
    # Retrain rows that already have results
    rerun: bool = False
    # torch CPU threads
    num_threads: int = 1
    # cpu | cuda
    device: str = "cpu"
    # Progress bars
    progress: bool = True

    def __post_init__(self) -> None:
        unknown = sorted(set(self.rows or ()) - set(ROWS))
        if unknown or self.rows == []:
            raise ValueError(f"`rows` must be a non-empty subset of {list(ROWS)}. Got {self.rows!r}.")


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
class GeneralizationConfig:
    """Configuration of ``python -m robodesc.study generalization`` (Table 4.3).

    Attributes:
        checkpoint: Checkpoint (folder, training output_dir or Hub id), or a ``comparison.json`` whose best
            row (highest "All") is used.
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
    # torch CPU threads
    num_threads: int = 1
    # cpu | cuda
    device: str = "cpu"
    # Progress bars
    progress: bool = True

    def __post_init__(self) -> None:
        if not any(getattr(self.sets, f.name) for f in dataclasses.fields(GeneralizationSets)):
            raise ValueError(
                f"`sets` needs at least one of {list(GENERALIZATION_NAMES)} (e.g. --sets.lighting.root=DIR)."
            )
        if self.eval_episodes is not None and self.eval_episodes < 1:
            raise ValueError(f"`eval_episodes` must be >= 1 or None. Got {self.eval_episodes!r}.")
        if self.n_passes < 1:
            raise ValueError(f"`n_passes` must be >= 1. Got {self.n_passes!r}.")


# ---------------------------------------------------------------------------------------------- helpers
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


def model_config(row: Row, size: str) -> ModelConfig:
    """The model config of ``row`` at width ``size``."""
    captioner, m2t = SIZES[size]
    if row.model_type == "m2t":
        return M2TConfig(**{**m2t, "modality": row.modality})
    return CaptionerConfig(**{**captioner, "modality": row.modality})


def capped(dataset: DatasetConfig, n: int | None) -> DatasetConfig:
    """``dataset`` restricted to its first ``n`` episodes (unchanged when ``n`` is None or not smaller)."""
    if n is None:
        return dataset
    index = EpisodeIndex.load(dataset)
    if len(index) <= n:
        return dataset
    return dataclasses.replace(dataset, episodes=[int(e) for e in index.episode_ids[:n]])


def tag_scores(results: dict) -> dict[str, float | None]:
    """The eight tag metrics of a ``results.json``."""
    return {k: results.get(k) for k in TAG_METRIC_KEYS}


# ------------------------------------------------------------------------------------------- commands
def run_row(key: str, cfg: ComparisonConfig, train_set: DatasetConfig) -> dict:
    """Train row ``key`` (or reuse its results) and evaluate it on the test set; returns results.json."""
    from robodesc.evaluate import EvalConfig, evaluate
    from robodesc.train import TrainConfig, train

    row, base = ROWS[key], Path(cfg.output_dir) / "rows" / key
    results_file, settings_file = base / "eval" / "results.json", base / ROW_SETTINGS_FILE
    settings = row_settings(cfg)
    if results_file.is_file() and not cfg.rerun:
        saved = json.loads(settings_file.read_text(encoding="utf-8")) if settings_file.is_file() else {}
        changed = sorted(k for k in settings.keys() | saved.keys() if settings.get(k) != saved.get(k))
        if changed:
            raise ValueError(
                f"Row {key} in {base} was run with other settings ({', '.join(changed)} differ); "
                "pass --rerun=true or choose another --output_dir."
            )
        logger.info("Row %s: reusing %s", key, results_file)
        return json.loads(results_file.read_text(encoding="utf-8"))
    if cfg.rerun and base.exists():
        shutil.rmtree(base)
    resume = (base / "train" / "checkpoints" / "last").is_dir()  # an interrupted run of this row
    logger.info("Row %s (%s, %s): training %d steps", key, row.label, row.modality, cfg.scale.steps)
    result = train(
        TrainConfig(
            dataset=train_set,
            val_fraction=0.0,
            model=model_config(row, cfg.scale.size),
            output_dir=str(base / "train"),
            steps=cfg.scale.steps,
            batch_size=cfg.scale.batch_size,
            lr=cfg.m2t_lr if row.model_type == "m2t" else cfg.lr,
            warmup_steps=cfg.warmup_steps,
            min_lr=min(1e-5, cfg.lr, cfg.m2t_lr),
            seed=cfg.seed,
            eval_every=0,
            save_every=min(cfg.scale.steps, 500),  # an interrupted row resumes from its last save
            log_every=max(1, cfg.scale.steps // 20),
            num_threads=cfg.num_threads,
            device=cfg.device,
            resume=resume,
            progress=cfg.progress,
        )
    )
    results = evaluate(
        EvalConfig(
            checkpoint=str(result.checkpoint),
            dataset=cfg.test,
            output_dir=str(base / "eval"),
            batch_size=32,
            max_episodes=cfg.scale.eval_episodes,
            caption_metrics=cfg.caption_metrics,
            figures=cfg.figures,
            n_passes=cfg.scale.n_passes,
            seed=cfg.seed,
            num_threads=cfg.num_threads,
            device=cfg.device,
            progress=cfg.progress,
        )
    )
    settings_file.write_text(json.dumps(settings, indent=2) + "\n", encoding="utf-8")
    return results


def row_settings(cfg: ComparisonConfig) -> dict:
    """The settings a row's results depend on (a finished row is reused only under the same ones)."""
    settings = json.loads(json.dumps(draccus.encode(cfg)))
    for name in ("rows", "rerun", "num_threads", "device", "progress", "output_dir"):
        settings.pop(name, None)
    return settings


def caption_scores(results: dict) -> dict[str, float]:
    """The caption metrics of a ``results.json`` (empty without them)."""
    from robodesc.metrics import METRIC_KEYS

    return {k: results[k] for k in METRIC_KEYS if k in results}


def run_comparison(cfg: ComparisonConfig) -> dict:
    """Table 4.2: every row of ``cfg.rows``; writes ``comparison.json`` and ``comparison.md``."""
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    train_set = capped(cfg.train, cfg.scale.episodes)
    rows, n_test = {}, 0
    for key in cfg.rows or list(ROWS):
        results = run_row(key, cfg, train_set)
        row = ROWS[key]
        n_test = results["n_episodes"]
        rows[key] = {
            "label": row.label,
            "ctrl": row.ctrl,
            "img": row.img,
            "model": results["model"],
            "ours": tag_scores(results),
            "thesis": THESIS_TABLE_4_2[key],
            "caption": caption_scores(results),
            "checkpoint": results["checkpoint"],
            "per_task": {t: m.get("all") for t, m in results.get("per_task", {}).items()},
            "results": str(out / "rows" / key / "eval" / "results.json"),
        }
    table = {
        "test": cfg.test.name,
        "n_test_episodes": n_test,
        "train": cfg.train.name,
        "scale": dataclasses.asdict(cfg.scale),
        "command": command_line("comparison", cfg),
        "rows": rows,
        "best": max(rows, key=lambda k: rows[k]["ours"]["all"]),
    }
    (out / "comparison.json").write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    (out / "comparison.md").write_text(comparison_markdown(table), encoding="utf-8")
    logger.info("Table 4.2 written to %s", out / "comparison.md")
    return table


def best_checkpoint(path: str) -> str:
    """``path`` itself, or the checkpoint of the best row when ``path`` is a ``comparison.json``."""
    if not path.endswith(".json"):
        return path
    table = json.loads(Path(path).read_text(encoding="utf-8"))
    return table["rows"][table["best"]]["checkpoint"]


def run_generalization(cfg: GeneralizationConfig) -> dict:
    """Table 4.3: evaluate one checkpoint on each given set; writes ``generalization.json`` and ``.md``."""
    from robodesc.evaluate import EvalConfig, evaluate

    out = Path(cfg.output_dir)
    checkpoint = best_checkpoint(cfg.checkpoint)
    sets, model = {}, ""
    for key, label in GENERALIZATION_NAMES.items():
        dataset = getattr(cfg.sets, key)
        if dataset is None:
            continue
        results = evaluate(
            EvalConfig(
                checkpoint=checkpoint,
                dataset=dataset,
                output_dir=str(out / "generalization" / key),
                batch_size=32,
                max_episodes=cfg.eval_episodes,
                caption_metrics=cfg.caption_metrics,
                figures=cfg.figures,
                n_passes=cfg.n_passes,
                num_threads=cfg.num_threads,
                device=cfg.device,
                progress=cfg.progress,
            )
        )
        model = results["model"]
        sets[key] = {
            "label": label,
            "dataset": dataset.name,
            "n_episodes": results["n_episodes"],
            "ours": tag_scores(results),
            "thesis": THESIS_TABLE_4_3[key],
            "caption": caption_scores(results),
        }
    table = {
        "model": model,
        "checkpoint": checkpoint,
        "command": command_line("generalization", cfg),
        "sets": sets,
    }
    (out / "generalization.json").write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    (out / "generalization.md").write_text(generalization_markdown(table), encoding="utf-8")
    logger.info("Table 4.3 written to %s", out / "generalization.md")
    return table


COMMANDS = {
    "comparison": (ComparisonConfig, run_comparison),
    "generalization": (GeneralizationConfig, run_generalization),
    "readme": (ReadmeConfig, write_results_section),
}


@cli_main(ValueError, OSError)
def main(argv: list[str] | None = None) -> int:
    """CLI entry point: ``python -m robodesc.study {comparison,generalization,readme} --help``."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in COMMANDS:
        logger.error("usage: python -m robodesc.study {%s} [--help] [options]", ",".join(COMMANDS))
        return 2
    config_cls, run = COMMANDS[argv[0]]
    try:
        cfg = draccus.parse(config_cls, args=argv[1:])
    except ParsingError as e:  # draccus wraps the config's own ValueError
        logger.error("%s %s", e, e.__cause__ or "")
        return 2
    try:
        result = run(cfg)
    except (ValueError, FileNotFoundError) as e:
        logger.error("%s", e)
        return 2
    if isinstance(result, str):
        sys.stdout.write(result)
    else:
        render = comparison_markdown if argv[0] == "comparison" else generalization_markdown
        sys.stdout.write(render(result))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
