r"""A success detector from the annotator, scored against the simulator's own success check.

    python -m robodesc.success --annotated=data/rollouts_annotated [--outcomes=data/rollouts] \
        [--output=success.json]

Reads a dataset annotated by ``robodesc.annotate`` (its ``annotation.predicted_tags``) whose episodes'
``task`` is the instruction they were given (a recording with ``--language false``,
``dataset_builder.rollout``). Per episode the detector says **success** when the predicted tags name no
failure and agree with the intended task, read from the instruction by the inverse engine
(``dataset_builder.language.inverse.parse``), on every tag it names; anything else is **failed**. The
verdicts are compared with ``meta/robodesc_outcomes.json`` of ``--outcomes`` (default: the annotated
dataset, which holds the source's copy): agreement, precision and recall of "failed", the confusion
table and per-task agreement, each with the episodes behind it.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import draccus

from dataset_builder.cli import cli_main
from dataset_builder.language import is_failure
from dataset_builder.outcomes import OUTCOMES_FILE
from dataset_builder.rollout import read_instruction
from robodesc import annotate_write as W

OUTCOMES = ("success", "failed")


class SuccessError(ValueError):
    """Bad detector input: the message names it."""


@dataclass
class SuccessConfig:
    """Configuration of ``python -m robodesc.success`` (each field is documented by the comment above it)."""

    # The annotated dataset (the output of python -m robodesc.annotate)
    annotated: str | None = None
    # The dataset whose meta/robodesc_outcomes.json is the simulator's check (default: --annotated)
    outcomes: str | None = None
    # Write the report (and every episode's verdict) as JSON here (default: print only)
    output: str | None = None

    def __post_init__(self) -> None:
        if self.annotated is None:
            raise SuccessError("Give --annotated=DIR (a dataset annotated by python -m robodesc.annotate).")


def detect(intended: dict, predicted: dict) -> tuple[str, list[str]]:
    """("success" or "failed", the intended tags the prediction misses) of one episode.

    Success: the predicted tags name no failure and equal the intended ones on every tag those name.
    """
    wrong = [k for k, v in intended.items() if predicted.get(k) != v]
    return ("failed" if is_failure(predicted) or wrong else "success"), wrong


def intended_of(task: str, episode: int) -> dict:
    """The intended tags of an episode's instruction ``task`` (``rollout.read_instruction``).

    Raises:
        SuccessError: It does not read as a whole success tag set (not an instruction).
    """
    try:
        return read_instruction(task)
    except ValueError as e:
        raise SuccessError(
            f"episode {episode}'s task {task!r} is not an intended instruction ({e}); record the rollouts "
            "with --language false"
        ) from None


def _ratio(n: int, d: int) -> dict:
    return {"n": n, "of": d, "percent": round(100 * n / d, 1) if d else None}


def score(verdicts: dict[int, str], truth: dict[int, str], tasks: dict[int, str] | None = None) -> dict:
    """Agreement of the detector's ``verdicts`` with the simulator's ``truth`` (episode -> outcome).

    "failed" is the positive class: precision = episodes both call failed / episodes the detector calls
    failed, recall = the same / episodes the simulator calls failed.
    """
    pairs = Counter((truth[e], verdicts[e]) for e in truth)
    tp = pairs["failed", "failed"]
    by_task: dict[str, Counter] = {}
    for e in truth:
        c = by_task.setdefault((tasks or {}).get(e, "all"), Counter())
        c["n"] += 1
        c["agree"] += truth[e] == verdicts[e]
    return {
        "episodes": len(truth),
        "agreement": _ratio(sum(pairs[o, o] for o in OUTCOMES), len(truth)),
        "precision_failed": _ratio(tp, sum(pairs[o, "failed"] for o in OUTCOMES)),
        "recall_failed": _ratio(tp, sum(pairs["failed", o] for o in OUTCOMES)),
        "confusion": {t: {p: pairs[t, p] for p in OUTCOMES} for t in OUTCOMES},  # simulator -> detector
        "per_task": {t: _ratio(c["agree"], c["n"]) for t, c in sorted(by_task.items())},
    }


def read_annotated(root: Path) -> dict[int, dict]:
    """Episode -> {"task": its instruction, "predicted": its predicted tags}, from the data files.

    Raises:
        SuccessError: The folder is missing, or not a dataset annotated by ``robodesc.annotate``.
    """
    import pyarrow.parquet as pq
    from lerobot.datasets.io_utils import load_tasks

    if not root.is_dir():
        raise SuccessError(f"--annotated {root} does not exist")
    if not (root / "meta" / "info.json").is_file():
        raise SuccessError(f"--annotated {root} is not a LeRobotDataset (no meta/info.json)")
    info = json.loads((root / "meta" / "info.json").read_text())
    if W.PREDICTED_TAGS not in info.get("features", {}):
        raise SuccessError(
            f"--annotated {root} is not annotated (no {W.PREDICTED_TAGS}); run python -m robodesc.annotate"
        )
    tasks = load_tasks(root)
    names = {int(i): str(t) for t, i in zip(tasks.index, tasks["task_index"], strict=True)}
    out: dict[int, dict] = {}
    for path in sorted((root / "data").rglob("*.parquet")):
        t = pq.read_table(path, columns=["episode_index", "task_index", W.PREDICTED_TAGS])
        for e, k, tags in zip(*(t.column(c).to_pylist() for c in t.column_names), strict=True):
            if e not in out:
                out[e] = {"task": names.get(int(k), ""), "predicted": json.loads(tags) if tags else {}}
    return out


def read_truth(root: Path) -> dict[int, str]:
    """Episode -> the simulator's outcome, from ``meta/robodesc_outcomes.json`` of ``root``.

    Raises:
        SuccessError: No such file, or not the outcomes file's JSON.
    """
    path = root / "meta" / OUTCOMES_FILE
    try:
        listed = json.loads(path.read_text())
        return {int(e): o for o in OUTCOMES for e in listed[o]}
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise SuccessError(
            f"--outcomes {root}: no readable meta/{OUTCOMES_FILE} ({type(e).__name__}); record the rollouts "
            "with --language false (or name the source recording with --outcomes=DIR)"
        ) from None


def run(cfg: SuccessConfig) -> dict:
    """The report: the score and every episode's verdict (module docstring)."""
    annotated = Path(cfg.annotated)
    episodes = read_annotated(annotated)
    truth = read_truth(Path(cfg.outcomes) if cfg.outcomes else annotated)
    if set(truth) != set(episodes):
        raise SuccessError(
            f"--outcomes lists episodes {sorted(truth)[:8]}..., --annotated holds {sorted(episodes)[:8]}...: "
            "not the same recording"
        )
    rows, verdicts, tasks = [], {}, {}
    for e, ep in sorted(episodes.items()):
        intended = intended_of(ep["task"], e)
        verdicts[e], wrong = detect(intended, ep["predicted"])
        tasks[e] = intended["task"]
        rows.append({"episode": e, "task": ep["task"], "detector": verdicts[e], "simulator": truth[e],
                     "predicted_failure": is_failure(ep["predicted"]), "tags_missed": wrong})  # fmt: skip
    return {"annotated": str(annotated), **score(verdicts, truth, tasks), "episodes_detail": rows}


def _pct(r: dict) -> str:
    return f"{r['n']}/{r['of']} ({r['percent']}%)" if r["of"] else f"n/a (0/{r['of']})"


def report_text(rep: dict) -> str:
    """The report for the terminal (every percentage with its episodes)."""
    c = rep["confusion"]
    lines = [
        f"success detector on {rep['annotated']}: {rep['episodes']} episodes",
        f"  agreement with the simulator: {_pct(rep['agreement'])}",
        f"  'failed': precision {_pct(rep['precision_failed'])}, recall {_pct(rep['recall_failed'])}",
        "  simulator \\ detector   success  failed",
        *(f"  {t:22s} {c[t]['success']:7d} {c[t]['failed']:7d}" for t in OUTCOMES),
        *(f"  {task}: agreement {_pct(r)}" for task, r in rep["per_task"].items()),
    ]
    return "\n".join(lines)


@cli_main(SuccessError, OSError)
def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``python -m robodesc.success --help``)."""
    cfg = draccus.parse(SuccessConfig, args=argv)
    rep = run(cfg)
    sys.stdout.write(report_text(rep) + "\n")
    if cfg.output:
        Path(cfg.output).write_text(json.dumps(rep, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
