"""``python -m robodesc.study failures``: does a captioner name failures, and does it still name successes?

A model trained on a recording with failures (``record --failure_rate``) and, beside it, a success-only
model (the comparison's best row) are scored on one failure set (a ``--split test`` recording with
failures): Outcome, Failure phase and All on its failed episodes, Outcome and All on its successful ones.
Each row is the mean ± sd over the seeds of its ``comparison.json``'s best row, checkpoints chosen there on
val; the failure set is read once per checkpoint. Writes ``failures.json`` and ``failures.md`` (which
``study readme`` adds to the results section).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from robodesc.data import DatasetConfig
from robodesc.metrics import FAILURE_METRIC_KEYS, TAG_METRIC_KEYS
from robodesc.run_options import RunOptions
from robodesc.study_config import command_line
from robodesc.study_report import best_checkpoints, failures_markdown, mean_sd

logger = logging.getLogger(__name__)


@dataclass
class FailureStudyConfig(RunOptions):
    """Configuration of ``python -m robodesc.study failures``.

    Attributes:
        checkpoint: A ``comparison.json`` of a study trained on a recording with failures (each seed of
            its best row), or one checkpoint.
        set: The failure set: a recording with failures on seeds no model was trained on.
        baseline: A ``comparison.json`` (or checkpoint) of success-only models, scored on the same set.
        output_dir: Study folder (``failures.json``, ``failures.md``, ``failures/<row>/model<k>/``).
        eval_episodes: Evaluate at most this many episodes (None: all).
        num_threads: torch CPU threads.
        device: "cpu" or "cuda".
        progress: Progress bars.
    """

    # comparison.json (its best row's seeds) or a checkpoint, trained with failures
    checkpoint: str
    # The failure set: --set.root=DIR
    set: DatasetConfig
    # comparison.json or checkpoint of success-only models (optional)
    baseline: str | None = None
    # Study folder
    output_dir: str = "outputs/study"
    # Evaluated episodes cap (None: all)
    eval_episodes: int | None = None
    # cpu | cuda
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.eval_episodes is not None and self.eval_episodes < 1:
            raise ValueError(f"`eval_episodes` must be >= 1 or None. Got {self.eval_episodes!r}.")


def _trained_on(path: str) -> str:
    """The training set a ``comparison.json`` names (its episodes), or "-" for a bare checkpoint."""
    if not path.endswith(".json"):
        return "-"
    table = json.loads(Path(path).read_text(encoding="utf-8"))
    return f"{table['train']} ({table['n_train_episodes']})"


def _row(label: str, path: str, runs: list[dict]) -> dict:
    """Mean ± sd over one model's seeds of the metrics on the failed and the successful episodes."""
    keys = TAG_METRIC_KEYS + FAILURE_METRIC_KEYS

    def over(group: str) -> dict:
        return {k: mean_sd([r["per_outcome"].get(group, {}).get(k) for r in runs]) for k in keys}

    phases = sorted({p for r in runs for p in r["per_outcome"]["failed"]["per_phase"]})
    return {
        "label": label,
        "train": _trained_on(path),
        "checkpoints": best_checkpoints(path),
        "failed": over("failed"),
        "success": over("success"),
        "overall": {k: mean_sd([r.get(k) for r in runs]) for k in keys},
        "per_phase": {
            p: mean_sd([r["per_outcome"]["failed"]["per_phase"].get(p) for r in runs]) for p in phases
        },
    }


def run_failures(cfg: FailureStudyConfig) -> dict:
    """Score each model on the failure set; write ``failures.json`` and ``failures.md``.

    Raises:
        ValueError: If the set holds no failed episode.
    """
    from robodesc.evaluate import EvalConfig, evaluate

    out = Path(cfg.output_dir)
    models = {"with_failures": ("Ours, trained with failures", cfg.checkpoint)}
    if cfg.baseline is not None:
        models["success_only"] = ("Ours, trained on successes", cfg.baseline)
    rows, first = {}, None
    for key, (label, path) in models.items():
        runs = []
        for k, checkpoint in enumerate(best_checkpoints(path)):
            eval_cfg = EvalConfig(
                checkpoint=checkpoint,
                dataset=cfg.set,
                output_dir=str(out / "failures" / key / f"model{k}"),
                batch_size=32,
                max_episodes=cfg.eval_episodes,
                caption_metrics=False,
                figures=False,
                num_threads=cfg.num_threads,
                device=cfg.device,
                progress=cfg.progress,
            )
            runs.append(evaluate(eval_cfg))
            if not runs[-1]["per_outcome"]:
                raise ValueError(f"{cfg.set.name} holds no failed episode: record it with --failure_rate.")
        first = first or runs[0]
        rows[key] = _row(label, path, runs)
    outcome = first["per_outcome"]
    table = {
        "set": cfg.set.name,
        "n_episodes": {"failed": outcome["failed"]["n"], "success": outcome.get("success", {}).get("n", 0)},
        "phase_counts": outcome["failed"]["phase_counts"],
        "command": command_line("failures", cfg),
        "rows": rows,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "failures.json").write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    (out / "failures.md").write_text(failures_markdown(table), encoding="utf-8")
    logger.info("Failure table written to %s", out / "failures.md")
    return table
