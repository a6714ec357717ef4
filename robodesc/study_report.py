"""How the study's tables look: the thesis' numbers, the rows, Markdown rendering, the README block.

``robodesc.study`` runs the rows and writes ``comparison.json`` / ``generalization.json``; this module turns
them into the Markdown of Tables 4.2 and 4.3 (each cell "ours (thesis)") and the README's results section
(``python -m robodesc.study readme``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from robodesc.metrics import METRIC_NAMES, TAG_METRIC_KEYS, TAG_METRIC_NAMES

# Kalirathinam, "Generating Natural Language Descriptions from Multimodal Data Traces of Robot Behavior",
# MS thesis, Arizona State University, 2021, Table 4.2 ("Results and Comparisons Against Baseline
# Methods"), copied as printed (percent; keys in the column order of TAG_METRIC_KEYS).
_TABLE_4_2 = {  # Action, Agent, Dir., Obj., Clr., Quant., Obj./Clr., All
    "m2t_image": (100.0, 100.0, 86.42, 95.94, 98.83, 99.33, 92.75, 87.00),
    "m2t_ctrl": (100.0, 100.0, 87.55, 95.89, 98.08, 99.66, 92.00, 87.14),
    "ours_control": (100.0, 99.80, 92.13, 50.08, 19.42, 100.0, 7.320, 47.10),
    "ours_image": (98.60, 96.20, 76.87, 99.94, 97.80, 98.66, 97.71, 83.41),
    "ours_both": (100.0, 98.60, 95.87, 99.88, 96.20, 98.00, 96.11, 93.20),
}
# Same thesis, Table 4.3 ("Generalization Results"), as printed. (Its text gives 81.00% "All" for lighting
# and 100 test cases; the table gives 81.00 to cogent action and 83.16 to lighting. We copy the table.)
_TABLE_4_3 = {
    "cogent_action": (100.0, 100.0, 96.00, 93.33, 92.56, 92.00, 87.16, 81.00),
    "lighting": (100.0, 100.0, 96.72, 100.0, 78.46, 95.00, 78.46, 83.16),
    "object_variation": (100.0, 99.00, 88.23, 81.74, 86.84, 96.00, 67.10, 67.32),
    "motion_variation": (98.66, 100.0, 72.85, 98.99, 68.08, 87.75, 66.66, 52.66),
}
THESIS_TABLE_4_2 = {k: dict(zip(TAG_METRIC_KEYS, v, strict=True)) for k, v in _TABLE_4_2.items()}
THESIS_TABLE_4_3 = {k: dict(zip(TAG_METRIC_KEYS, v, strict=True)) for k, v in _TABLE_4_3.items()}
GENERALIZATION_NAMES = {
    "cogent_action": "Cogent Action",
    "lighting": "Lighting",
    "object_variation": "Object Variation",
    "motion_variation": "Motion Variation",
}


@dataclass(frozen=True)
class Row:
    """One row of the study: a model type, the inputs it reads and config fields beside its defaults.

    An ablation row is scored on the validation split only: it measures what one of our additions pays.
    """

    label: str
    model_type: str
    modality: str
    ctrl: bool
    img: bool
    overrides: tuple[tuple[str, object], ...] = ()
    ablation: bool = False


ROWS: dict[str, Row] = {
    "m2t_image": Row("M²T (Cornia et al. 2020)", "m2t", "image", ctrl=False, img=True),
    "m2t_ctrl": Row("M²T + ctrl (Cornia et al. 2020)", "m2t", "both", ctrl=True, img=True),
    "ours_control": Row("Ours", "captioner", "control", ctrl=True, img=False),
    "ours_image": Row("Ours", "captioner", "image", ctrl=False, img=True),
    "ours_both": Row("Ours", "captioner", "both", ctrl=True, img=True),
    # Ablations of the both row, each without one of our additions (validation split only).
    "ours_both_no_grounding": Row(
        "Ours − grounding", "captioner", "both", True, True, (("grounded", False),), True
    ),
    "ours_both_no_relight": Row(
        "Ours − relight", "captioner", "both", True, True, (("relight", False),), True
    ),
    "ours_both_no_pooling": Row(
        "Ours − trace pooling", "captioner", "both", True, True,
        (("joint_max_pool", False), ("trace_summary", False)), True,
    ),
    "ours_both_no_image_dropout": Row(
        "Ours − image dropout", "captioner", "both", True, True, (("image_dropout", 0.0),), True
    ),
}  # fmt: skip
TABLE_ROWS = tuple(k for k, r in ROWS.items() if not r.ablation)  # the thesis' five rows, by default


def mean_sd(values: list[float | None]) -> tuple[float, float] | None:
    """(mean, population sd) of the values that are not None; None if there are none."""
    xs = [v for v in values if v is not None]
    if not xs:
        return None
    m = sum(xs) / len(xs)
    return m, (sum((x - m) ** 2 for x in xs) / len(xs)) ** 0.5


# ---------------------------------------------------------------------------------------------- markdown
def _number(value) -> str:
    """A number, or a [mean, sd] pair as "mean ± sd"; "–" for none."""
    if value is None:
        return "–"
    if isinstance(value, list | tuple):
        return f"{value[0]:.2f} ± {value[1]:.2f}"
    return f"{value:.2f}"


def _cell(ours, thesis: float | None) -> str:
    a = _number(ours)
    return a if thesis is None else f"{a} ({thesis:.2f})"


def _checks(row: dict) -> str:
    return f"{'✓' if row['ctrl'] else ''} | {'✓' if row['img'] else ''}"


def _row_lines(table: dict, cells: Callable[[dict], str], keys=None) -> list[str]:
    """One Markdown line per study row: number, label, modality checks, then ``cells(row)``."""
    keys = [k for k in table["rows"] if not table["rows"][k].get("ablation")] if keys is None else keys
    return [
        f"| {list(ROWS).index(k) + 1} | {table['rows'][k]['label']} | {_checks(table['rows'][k])} | "
        f"{cells(table['rows'][k])} |"
        for k in keys
    ]


def _seeds_line(table: dict) -> str:
    return (
        f"{len(table['seeds'])} training seeds ({', '.join(map(str, table['seeds']))}); each cell the mean ± "
        f"standard deviation over them; checkpoints chosen on {table['val']} ({table['n_val_episodes']} "
        f"episodes); test: {table['test']} ({table['n_test_episodes']} episodes); trained on "
        f"{table['train']} ({table['n_train_episodes']} episodes)."
    )


def comparison_markdown(table: dict) -> str:
    """Table 4.2 (test, each cell "mean ± sd (thesis)"), validation All, ablations, caption metrics."""
    head = " | ".join(TAG_METRIC_NAMES[k] for k in TAG_METRIC_KEYS)
    lines = [
        "Table 4.2, re-run: tag metrics (%) on the test split (beam 5). Each cell: ours (thesis).",
        "",
        _seeds_line(table),
        "",
        f"| # | Model | Ctrl. | Img. | {head} | Val All |",
        "|---" * (len(TAG_METRIC_KEYS) + 5) + "|",
    ]
    lines += _row_lines(
        table,
        lambda r: (
            " | ".join(_cell(r["test"][k], r["thesis"][k]) for k in TAG_METRIC_KEYS)
            + f" | {_number(r['val']['all'])}"
        ),
    )
    ablations = [k for k, r in table["rows"].items() if r.get("ablation")]
    if ablations:
        lines += [
            "",
            "Ablations of the both row, validation split only (All %, and its per-key metrics):",
            "",
        ]
        lines += [f"| # | Row | Ctrl. | Img. | {head} |", "|---" * (len(TAG_METRIC_KEYS) + 4) + "|"]
        lines += _row_lines(
            table, lambda r: " | ".join(_number(r["val"][k]) for k in TAG_METRIC_KEYS), ablations
        )
    rows = [r for r in table["rows"].values() if not r.get("ablation")]
    caption = [k for k in METRIC_NAMES if all(k in r["caption"] for r in rows)]
    if caption:
        lines += [
            "",
            "Caption metrics on the test split (pycocoevalcap, CIDEr-D on its x10 scale; the thesis gives "
            "them only as bars, Fig. 4.4)",
            "",
            "| # | Model | Ctrl. | Img. | " + " | ".join(METRIC_NAMES[k] for k in caption) + " |",
            "|---" * (len(caption) + 4) + "|",
        ]
        lines += _row_lines(table, lambda r: " | ".join(_number(r["caption"][k]) for k in caption))
    tasks = sorted({t for r in rows for t in r.get("per_task", {})})
    if tasks:
        lines += ["", "All (%) per task on the test split: where the errors are", ""]
        lines += ["| # | Model | Ctrl. | Img. | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 4) + "|"]
        lines += _row_lines(table, lambda r: " | ".join(_number(r.get("per_task", {}).get(t)) for t in tasks))
    best = table["best"]
    lines += [
        "",
        f"Best row on the validation split: {best} (val All {_number(table['rows'][best]['val']['all'])}).",
        "",
    ]
    lines += ["```bash", table["command"], "```"]
    return "\n".join(lines) + "\n"


def generalization_markdown(table: dict) -> str:
    """Table 4.3 with each cell "mean ± sd (thesis)" over the best row's seeds."""
    head = " | ".join(TAG_METRIC_NAMES[k] for k in TAG_METRIC_KEYS)
    lines = [
        f"Table 4.3, re-run: tag metrics (%) of {table['model']} on the generalization sets (beam 5), "
        f"mean ± sd over {len(table['checkpoints'])} training seeds. Each cell: ours (thesis).",
        "",
        f"| # | Set | Episodes | {head} |",
        "|---" * (len(TAG_METRIC_KEYS) + 3) + "|",
    ]
    for key, row in table["sets"].items():
        cells = " | ".join(_cell(row["ours"][k], row["thesis"][k]) for k in TAG_METRIC_KEYS)
        number = list(GENERALIZATION_NAMES).index(key) + 1
        lines.append(f"| {number} | {row['label']} | {row['n_episodes']} | {cells} |")
    lines += ["", "```bash", table["command"], "```"]
    return "\n".join(lines) + "\n"


def failures_markdown(table: dict) -> str:
    """The failure table: each model on the failed and on the successful episodes of a failure set."""
    cols = [("failed", "outcome"), ("failed", "failure"), ("failed", "all"), ("success", "outcome"),
            ("success", "all"), ("overall", "all")]  # fmt: skip
    head = ["Outcome (failed)", "Failure phase", "All (failed)", "Outcome (successful)", "All (successful)",
            "All"]  # fmt: skip
    n = table["n_episodes"]
    lines = [
        f"Failures named: tag metrics (%) on {table['set']} ({n['failed']} failed and {n['success']} "
        "successful episodes; beam 5), mean ± sd over each model's training seeds. Outcome: the sentence "
        "says it failed exactly when it did; Failure phase: the phase and what became of the object.",
        "",
        f"| Model | Trained on | Seeds | {' | '.join(head)} |",
        "|---" * (len(head) + 3) + "|",
    ]
    for row in table["rows"].values():
        cells = " | ".join(_number(row[group].get(key)) for group, key in cols)
        lines.append(f"| {row['label']} | {row['train']} | {len(row['checkpoints'])} | {cells} |")
    phases = sorted({p for r in table["rows"].values() for p in r["per_phase"]})
    if phases:
        counts = table["phase_counts"]
        lines += ["", "All (%) on the failed episodes per failure phase (episodes)", ""]
        lines += ["| Model | " + " | ".join(f"{p} ({counts.get(p, 0)})" for p in phases) + " |"]
        lines += ["|---" * (len(phases) + 1) + "|"]
        lines += [
            f"| {r['label']} | " + " | ".join(_number(r["per_phase"].get(p)) for p in phases) + " |"
            for r in table["rows"].values()
        ]
    lines += ["", "```bash", table["command"], "```"]
    return "\n".join(lines) + "\n"


@dataclass
class ReadmeConfig:
    """Configuration of ``python -m robodesc.study readme``.

    Attributes:
        output_dir: Study folder holding ``comparison.json`` and/or ``generalization.json``.
        readme: A Markdown file whose block between ``README_START`` and ``README_END`` is replaced by the
            section (nothing else in the file changes); None only writes ``results_section.md``.
        note_file: A Markdown file whose text goes under the generated tables, inside the block (e.g. how
            the data was made and how to read the numbers).
    """

    # Study folder
    output_dir: str = "outputs/study"
    # README to update between the results markers (optional)
    readme: str | None = None
    # Markdown file with text for under the tables, inside the generated block
    note_file: str | None = None


README_START = "<!-- results:start (generated: python -m robodesc.study readme) -->"
README_END = "<!-- results:end -->"


def insert_section(readme: str | Path, section: str) -> None:
    """Replace the block between the results markers of ``readme`` with ``section``.

    Raises:
        FileNotFoundError: If ``readme`` does not exist.
        ValueError: If it lacks the markers (the message shows them), so nothing is written.
    """
    path = Path(readme)
    if not path.is_file():
        raise FileNotFoundError(f"README {path} does not exist.")
    text = path.read_text(encoding="utf-8")
    start, end = text.find(README_START), text.find(README_END)
    if start < 0 or end < start:
        raise ValueError(f"{path} has no results block: put {README_START!r} and {README_END!r} lines in it.")
    block = f"{README_START}\n{section.strip()}\n{README_END}"
    path.write_text(text[:start] + block + text[end + len(README_END) :], encoding="utf-8")


def results_section(output_dir: str | Path) -> str:
    """The README's results section (Markdown), generated from a study folder's JSON outputs.

    Raises:
        FileNotFoundError: If the folder holds neither ``comparison.json`` nor ``generalization.json``.
    """
    out = Path(output_dir)
    parts = ["## Results", ""]
    files = [
        (out / "comparison.json", comparison_markdown),
        (out / "generalization.json", generalization_markdown),
        (out / "failures.json", failures_markdown),
    ]
    if not any(path.is_file() for path, _ in files):
        raise FileNotFoundError(
            f"{out} holds no study output (comparison.json, generalization.json or failures.json)."
        )
    for path, render in files:
        if path.is_file():
            table = json.loads(path.read_text(encoding="utf-8"))
            if "scale" in table:
                s = table["scale"]
                parts += [
                    f"Scale: model size `{s['size']}`, {s['steps']} steps of {s['batch_size']} samples "
                    f"(checkpoints every {s['select_every']} steps, the best on the validation split kept).",
                    "",
                ]
            parts += [render(table)]
    return "\n".join(parts)


def write_results_section(cfg: ReadmeConfig) -> str:
    """Write ``results_section.md`` into the study folder and return its text."""
    text = results_section(cfg.output_dir)
    if cfg.note_file is not None:
        note = Path(cfg.note_file)
        if not note.is_file():
            raise FileNotFoundError(f"Note file {note} does not exist.")
        text = f"{text.rstrip()}\n\n{note.read_text(encoding='utf-8').strip()}\n"
    (Path(cfg.output_dir) / "results_section.md").write_text(text, encoding="utf-8")
    if cfg.readme is not None:
        insert_section(cfg.readme, text)
    return text


def best_checkpoints(path: str) -> list[str]:
    """``[path]``, or each seed's checkpoint of the best row when ``path`` is a ``comparison.json``."""
    if not path.endswith(".json"):
        return [path]
    table = json.loads(Path(path).read_text(encoding="utf-8"))
    return [s["checkpoint"] for s in table["rows"][table["best"]]["seeds"].values()]


def error_figure(table: dict, path: Path) -> Path:
    """The error of every tag metric and of All per task on each generalization set, mean over the models."""
    from robodesc.figures import error_heatmap

    def mean(cell) -> float | None:  # a mean ± sd pair, None where no episode has the metric
        return None if cell is None else cell[0]

    tasks = sorted({t for entry in table["sets"].values() for t in entry["per_task"]})
    rows = {}
    for entry in table["sets"].values():
        cells = {TAG_METRIC_NAMES[m]: mean(entry["ours"][m]) for m in TAG_METRIC_KEYS}
        cells |= {f"All: {t}": mean(entry["per_task"].get(t)) for t in tasks}
        rows[f"{entry['label']} ({entry['n_episodes']})"] = cells
    return error_heatmap(rows, path, "Generalization sets: error (%) per tag and per task (episodes)")
