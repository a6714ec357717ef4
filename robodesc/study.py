r"""The thesis' result tables, re-run: Table 4.2 (comparison) and Table 4.3 (generalization).

    # Table 4.2: train the five rows (M2T, M2T+ctrl, ours control/image/both) with 3 seeds each, choose
    # each checkpoint on val, score it on test
    python -m robodesc.study comparison --train.root=data/robodesc --val.root=data/robodesc_val \
        --test.root=data/robodesc_test --output_dir=outputs/study --scale.size=cpu --scale.steps=20000

    # Table 4.3: evaluate the best row of the comparison on the generalization sets (any subset)
    python -m robodesc.study generalization --checkpoint=outputs/study/comparison.json \
        --sets.cogent_action.root=data/gen_cogent --sets.lighting.root=data/gen_lighting \
        --sets.object_variation.root=data/gen_objects --sets.motion_variation.root=data/gen_motion \
        --output_dir=outputs/study

    # failures named: models trained with failures (and, beside them, success-only ones) on a failure set
    python -m robodesc.study failures --checkpoint=outputs/study_failures/comparison.json \
        --baseline=outputs/study/comparison.json --set.root=data/robodesc_test_failures \
        --output_dir=outputs/study

    # the README's results section, from the outputs above
    python -m robodesc.study readme --output_dir=outputs/study

``--scale`` sets the size of a run: model widths (``tiny`` for tests, ``cpu``, ``thesis``), optimizer steps,
and caps on the training and evaluation episodes, so the same commands run in the test suite and, at full
size, on a bigger machine. Layout of ``output_dir``::

    rows/<row>/seed<k>/train/      training output (a checkpoint every --scale.select_every steps)
    rows/<row>/seed<k>/eval_val/   robodesc.evaluate of the checkpoint chosen on val (beam 5), on val
    rows/<row>/seed<k>/eval_test/  the same checkpoint on test (not for the ablation rows)
    comparison.md/.json   Table 4.2: our numbers beside the thesis'
    generalization/<set>/ robodesc.evaluate output per generalization set
    generalization.md/.json  Table 4.3 likewise

Every row is trained with the same loader, data, steps, seeds and decoding (beam 5). Each seed's model is
the checkpoint whose greedy validation "All" is highest (ties: the later); it is scored once on val and
once on test; the best row is the one with the highest mean validation "All". The test split never
chooses anything. A seed whose results exist is reused when it was run with the same settings
(``study_row.json``; other settings are refused) unless ``--rerun=true``, and an interrupted seed resumes
its training, so a long study can be continued.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import sys
from pathlib import Path

import draccus
from draccus.utils import ParsingError

from dataset_builder.cli import cli_main
from robodesc.data import DatasetConfig, EpisodeIndex
from robodesc.metrics import METRIC_KEYS, TAG_METRIC_KEYS
from robodesc.models import ModelConfig
from robodesc.models.captioner import CaptionerConfig
from robodesc.models.m2t import M2TConfig
from robodesc.study_config import (
    SIZES,
    ComparisonConfig,
    GeneralizationConfig,
    GeneralizationSets,
    StudyScale,
    command_line,
)
from robodesc.study_failures import FailureStudyConfig, run_failures
from robodesc.study_report import (
    GENERALIZATION_NAMES,
    ROWS,
    THESIS_TABLE_4_2,
    THESIS_TABLE_4_3,
    ReadmeConfig,
    Row,
    best_checkpoints,
    comparison_markdown,
    error_figure,
    failures_markdown,
    generalization_markdown,
    mean_sd,
    write_results_section,
)

logger = logging.getLogger(__name__)

# Written beside a row's train/ and eval/ folders: the settings it was run with.
ROW_SETTINGS_FILE = "study_row.json"
# Comparison settings a seed's results do not depend on (see `row_settings`)
NOT_ROW_SETTINGS = ("rows", "rerun", "num_threads", "device", "progress", "output_dir", "seeds", "figures")

__all__ = ["ComparisonConfig", "GeneralizationConfig", "GeneralizationSets", "StudyScale", "main"]


# ---------------------------------------------------------------------------------------------- helpers
def model_config(row: Row, size: str) -> ModelConfig:
    """The model config of ``row`` at width ``size``."""
    captioner, m2t = SIZES[size]
    if row.model_type == "m2t":
        return M2TConfig(**{**m2t, "modality": row.modality, **dict(row.overrides)})
    return CaptionerConfig(**{**captioner, "modality": row.modality, **dict(row.overrides)})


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
def run_seed(key: str, seed: int, cfg: ComparisonConfig, train_set: DatasetConfig) -> dict:
    """Train row ``key`` with ``seed`` (or reuse it), choose its checkpoint on val, score it.

    Returns:
        ``{"step": chosen step, "val": results.json on val, "test": results.json on test (or None)}``.
    """
    from robodesc.train import TrainConfig, train

    row, base = ROWS[key], Path(cfg.output_dir) / "rows" / key / f"seed{seed}"
    done, settings_file = base / "chosen.json", base / ROW_SETTINGS_FILE
    settings = row_settings(cfg) | {"seed": seed}
    if done.is_file() and not cfg.rerun:
        saved = json.loads(settings_file.read_text(encoding="utf-8")) if settings_file.is_file() else {}
        saved = {k: v for k, v in saved.items() if k not in NOT_ROW_SETTINGS}
        changed = sorted(k for k in settings.keys() | saved.keys() if settings.get(k) != saved.get(k))
        if changed:
            raise ValueError(
                f"Row {key} seed {seed} in {base} was run with other settings ({', '.join(changed)} differ); "
                "pass --rerun=true or choose another --output_dir."
            )
        logger.info("Row %s seed %d: reusing %s", key, seed, done)
        return json.loads(done.read_text(encoding="utf-8"))
    if cfg.rerun and base.exists():
        shutil.rmtree(base)
    resume = (base / "train" / "checkpoints" / "last").is_dir()  # an interrupted run of this row
    every = min(cfg.scale.select_every, cfg.scale.steps)
    logger.info("Row %s (%s) seed %d: training %d steps", key, row.modality, seed, cfg.scale.steps)
    result = train(
        TrainConfig(
            dataset=train_set,
            val_dataset=cfg.val,
            model=model_config(row, cfg.scale.size),
            output_dir=str(base / "train"),
            steps=cfg.scale.steps,
            batch_size=cfg.scale.batch_size,
            lr=cfg.m2t_lr if row.model_type == "m2t" else cfg.lr,
            warmup_steps=cfg.warmup_steps,
            min_lr=min(1e-5, cfg.lr, cfg.m2t_lr),
            seed=seed,
            eval_every=every,
            save_every=every,
            log_every=max(1, cfg.scale.steps // 20),
            num_threads=cfg.num_threads,
            device=cfg.device,
            resume=resume,
            progress=cfg.progress,
        )
    )
    step = chosen_step(result.history, result.step)
    checkpoint = result.checkpoint.parent / f"{step:06d}"
    scored = {
        "step": step,
        "checkpoint": str(checkpoint),
        "val": evaluate_on(checkpoint, cfg.val, base / "eval_val", cfg, seed),
        "test": None if row.ablation else evaluate_on(checkpoint, cfg.test, base / "eval_test", cfg, seed),
    }
    done.write_text(json.dumps(scored, indent=1) + "\n", encoding="utf-8")
    settings_file.write_text(json.dumps(settings, indent=2) + "\n", encoding="utf-8")
    return scored


def chosen_step(history: list[dict], last: int) -> int:
    """The step whose validation "All" is highest (ties: the later one); the last without a history."""
    if not history:
        return last
    return max(history, key=lambda h: (h["all"], h["step"]))["step"]


def evaluate_on(
    checkpoint: Path, dataset: DatasetConfig, out: Path, cfg: ComparisonConfig, seed: int
) -> dict:
    """``robodesc.evaluate`` of ``checkpoint`` on ``dataset`` into ``out`` (beam 5); its results.json."""
    from robodesc.evaluate import EvalConfig, evaluate

    return evaluate(
        EvalConfig(
            checkpoint=str(checkpoint),
            dataset=dataset,
            output_dir=str(out),
            batch_size=32,
            max_episodes=cfg.scale.eval_episodes,
            caption_metrics=cfg.caption_metrics,
            figures=cfg.figures,
            n_passes=cfg.scale.n_passes,
            seed=seed,
            num_threads=cfg.num_threads,
            device=cfg.device,
            progress=cfg.progress,
        )
    )


def row_settings(cfg: ComparisonConfig) -> dict:
    """The settings a row's results depend on (a finished row is reused only under the same ones).

    The list of seeds is not one of them (each seed's run records its own seed), so seeds run as separate
    processes on one ``output_dir`` are gathered by a later run with all of them; nor are the figures.
    """
    settings = json.loads(json.dumps(draccus.encode(cfg)))
    for name in NOT_ROW_SETTINGS:
        settings.pop(name, None)
    return settings


def caption_scores(results: dict) -> dict[str, float]:
    """The caption metrics of a ``results.json`` (empty without them)."""
    return {k: results[k] for k in METRIC_KEYS if k in results}


def summarise(key: str, scored: dict[int, dict]) -> dict:
    """A row of ``comparison.json``: per seed what was chosen, and [mean, sd] over the seeds."""
    row = ROWS[key]

    def over(split: str, pick) -> dict:
        runs = [r[split] for r in scored.values() if r[split] is not None]
        if not runs:
            return {}
        keys = {k for r in runs for k in pick(r)}
        return {k: mean_sd([pick(r).get(k) for r in runs]) for k in sorted(keys)}

    return {
        "label": row.label,
        "ctrl": row.ctrl,
        "img": row.img,
        "ablation": row.ablation,
        "model": next(iter(scored.values()))["val"]["model"],
        "thesis": THESIS_TABLE_4_2.get(key, dict.fromkeys(TAG_METRIC_KEYS)),
        "val": over("val", tag_scores),
        "test": over("test", tag_scores),
        "caption": over("test", caption_scores),
        "per_task": over("test", lambda r: {t: m.get("all") for t, m in r.get("per_task", {}).items()}),
        "seeds": {str(s): {"step": r["step"], "checkpoint": r["checkpoint"]} for s, r in scored.items()},
    }


def run_comparison(cfg: ComparisonConfig) -> dict:
    """Table 4.2: every row of ``cfg.rows`` x every seed; writes ``comparison.json`` and ``comparison.md``."""
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    train_set = capped(cfg.train, cfg.scale.episodes)
    rows, n_val, n_test = {}, None, None
    for key in cfg.row_keys:
        scored = {seed: run_seed(key, seed, cfg, train_set) for seed in cfg.seeds}
        rows[key] = summarise(key, scored)
        first = next(iter(scored.values()))
        n_val = first["val"]["n_episodes"]
        n_test = first["test"]["n_episodes"] if first["test"] is not None else n_test
    candidates = [k for k in rows if not rows[k]["ablation"]] or list(rows)
    table = {
        "train": cfg.train.name,
        "val": cfg.val.name,
        "test": cfg.test.name,
        "n_train_episodes": len(EpisodeIndex.load(train_set)),
        "n_val_episodes": n_val,
        "n_test_episodes": n_test,
        "seeds": list(cfg.seeds),
        "scale": dataclasses.asdict(cfg.scale),
        "command": command_line("comparison", cfg),
        "rows": rows,
        "best": max(candidates, key=lambda k: rows[k]["val"]["all"][0]),
    }
    (out / "comparison.json").write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    (out / "comparison.md").write_text(comparison_markdown(table), encoding="utf-8")
    logger.info("Table 4.2 written to %s", out / "comparison.md")
    return table


def run_generalization(cfg: GeneralizationConfig) -> dict:
    """Table 4.3: each checkpoint on each given set, mean ± sd; writes ``generalization.json`` and ``.md``."""
    from robodesc.evaluate import EvalConfig, evaluate

    out = Path(cfg.output_dir)
    checkpoints = best_checkpoints(cfg.checkpoint)
    sets, model = {}, ""
    for key, label in GENERALIZATION_NAMES.items():
        dataset = getattr(cfg.sets, key)
        if dataset is None:
            continue
        runs = []
        for k, checkpoint in enumerate(checkpoints):
            runs.append(
                evaluate(
                    EvalConfig(
                        checkpoint=checkpoint,
                        dataset=dataset,
                        output_dir=str(out / "generalization" / key / f"model{k}"),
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
            )
        model = runs[0]["model"]
        sets[key] = {
            "label": label,
            "dataset": dataset.name,
            "n_episodes": runs[0]["n_episodes"],
            "ours": {m: mean_sd([tag_scores(r)[m] for r in runs]) for m in TAG_METRIC_KEYS},
            "thesis": THESIS_TABLE_4_3[key],
            "per_task": {
                t: mean_sd([r.get("per_task", {}).get(t, {}).get("all") for r in runs])
                for t in sorted({t for r in runs for t in r.get("per_task", {})})
            },
        }
    table = {
        "model": model,
        "checkpoints": checkpoints,
        "command": command_line("generalization", cfg),
        "sets": sets,
    }
    (out / "generalization.json").write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    (out / "generalization.md").write_text(generalization_markdown(table), encoding="utf-8")
    if sets:
        error_figure(table, out / "generalization_errors.png")
    logger.info("Table 4.3 written to %s", out / "generalization.md")
    return table


COMMANDS = {
    "comparison": (ComparisonConfig, run_comparison),
    "generalization": (GeneralizationConfig, run_generalization),
    "failures": (FailureStudyConfig, run_failures),
    "readme": (ReadmeConfig, write_results_section),
}


@cli_main(ValueError, OSError)
def main(argv: list[str] | None = None) -> int:
    """CLI entry point: ``python -m robodesc.study {comparison,generalization,failures,readme} --help``."""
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
        render = {"comparison": comparison_markdown, "failures": failures_markdown}.get(
            argv[0], generalization_markdown
        )
        sys.stdout.write(render(result))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
