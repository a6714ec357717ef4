"""The study commands: Table 4.2 (five trained rows) and Table 4.3 at tiny scale, and the README section."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import draccus
import pytest
import torch

from robodesc.metrics import TAG_METRIC_KEYS
from robodesc.study import ComparisonConfig, GeneralizationConfig, main, run_comparison
from robodesc.study_report import (
    GENERALIZATION_NAMES,
    README_END,
    README_START,
    ROWS,
    THESIS_TABLE_4_2,
    THESIS_TABLE_4_3,
    comparison_markdown,
    generalization_markdown,
    results_section,
)

torch.set_num_threads(1)


def _tiny(recorded, out: Path, *extra: str) -> list[str]:
    return [
        "comparison",
        f"--train.root={recorded.train}",
        f"--test.root={recorded.test}",
        f"--output_dir={out}",
        "--scale.size=tiny",
        "--scale.steps=2",
        "--scale.episodes=3",
        "--scale.batch_size=4",
        "--warmup_steps=1",
        "--caption_metrics=false",
        "--figures=false",
        "--progress=false",
        *extra,
    ]


@pytest.fixture(scope="module")
def comparison(recorded, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("study")
    assert main(_tiny(recorded, out)) == 0
    return out


def _row_results(out: Path, key: str) -> dict:
    return json.loads((out / "rows" / key / "eval" / "results.json").read_text())


def _thesis_cells(md: str) -> list[list[float]]:
    """The thesis numbers, "(93.20)", of each table row of rendered Markdown."""
    rows = [line for line in md.splitlines() if line.startswith("| ") and "(" in line]
    return [[float(x) for x in re.findall(r"\((\d+\.\d+)\)", line)] for line in rows]


def test_the_thesis_tables_render_beside_ours_in_column_order():
    assert list(THESIS_TABLE_4_2) == list(ROWS) and list(THESIS_TABLE_4_3) == list(GENERALIZATION_NAMES)
    for table in (THESIS_TABLE_4_2, THESIS_TABLE_4_3):
        for values in table.values():
            assert list(values) == list(TAG_METRIC_KEYS) and all(0.0 <= v <= 100.0 for v in values.values())
    unmeasured = dict.fromkeys(TAG_METRIC_KEYS)  # a row without our numbers still shows the thesis'
    comparison = {
        "test": "t",
        "n_test_episodes": 1,
        "best": "ours_both",
        "command": "c",
        "rows": {
            key: {
                "label": row.label,
                "ctrl": row.ctrl,
                "img": row.img,
                "caption": {},
                "thesis": THESIS_TABLE_4_2[key],
            }
            | {"ours": {**unmeasured, "all": 1.0}}
            for key, row in ROWS.items()
        },
    }
    generalization = {
        "model": "m",
        "command": "c",
        "sets": {
            key: {"label": label, "n_episodes": 3, "ours": unmeasured, "thesis": THESIS_TABLE_4_3[key]}
            for key, label in GENERALIZATION_NAMES.items()
        },
    }
    for md, table in (
        (comparison_markdown(comparison), THESIS_TABLE_4_2),
        (generalization_markdown(generalization), THESIS_TABLE_4_3),
    ):
        want = [[round(v, 2) for v in row.values()] for row in table.values()]
        assert _thesis_cells(md) == want
        assert md.count("– (") == len(table) * (len(TAG_METRIC_KEYS) - (table is THESIS_TABLE_4_2))


@pytest.mark.slow  # a training loop
def test_comparison_trains_five_rows_and_tabulates_them(comparison):
    table = json.loads((comparison / "comparison.json").read_text())
    assert list(table["rows"]) == list(ROWS) and table["scale"]["size"] == "tiny"
    md = (comparison / "comparison.md").read_text()
    lines = [
        line for line in md.splitlines() if line.startswith("| ") and re.search(r"\d \(\d", line)
    ]  # the rows of Table 4.2 (cells "ours (thesis)")
    assert len(lines) == 5
    for n, (key, row) in enumerate(table["rows"].items(), start=1):
        results = _row_results(comparison, key)
        assert row["ours"] == {k: results[k] for k in TAG_METRIC_KEYS}  # the numbers come from the evaluation
        assert row["thesis"] == THESIS_TABLE_4_2[key]
        assert results["n_episodes"] == 2 and results["beam_size"] == 5
        assert lines[n - 1].startswith(f"| {n} | {ROWS[key].label} |")
        assert f"{results['all']:.2f} ({THESIS_TABLE_4_2[key]['all']:.2f}) |" in lines[n - 1]
    assert table["rows"]["m2t_ctrl"]["model"] == "m2t (both, d=32)"
    assert table["rows"]["ours_control"]["model"] == "captioner (control, H=32)"
    assert table["best"] == max(table["rows"], key=lambda k: table["rows"][k]["ours"]["all"])
    # The scale reached training: 2 steps on the first 3 of the 4 training episodes.
    train_cfg = json.loads((comparison / "rows" / "ours_both" / "train" / "train_config.json").read_text())
    assert train_cfg["steps"] == 2 and train_cfg["dataset"]["episodes"] == [0, 1, 2]
    assert train_cfg["model"]["hidden"] == 32


@pytest.mark.slow  # a training loop
def test_recorded_command_reproduces_the_config(comparison, recorded):
    table = json.loads((comparison / "comparison.json").read_text())
    args = shlex.split(table["command"])
    assert args[:4] == ["python", "-m", "robodesc.study", "comparison"]
    cfg = draccus.parse(ComparisonConfig, args=args[4:])
    assert cfg.scale.steps == 2 and cfg.scale.size == "tiny" and cfg.test.root == str(recorded.test)
    assert cfg.train.episodes is None and cfg.scale.episodes == 3 and cfg.caption_metrics is False


@pytest.mark.slow  # a training loop
def test_finished_rows_are_reused_not_retrained(comparison, recorded):
    results = comparison / "rows" / "ours_image" / "eval" / "results.json"
    before = results.stat().st_mtime_ns
    assert main(_tiny(recorded, comparison, "--rows=[ours_image,ours_both]")) == 0
    assert results.stat().st_mtime_ns == before
    assert list(json.loads((comparison / "comparison.json").read_text())["rows"]) == [
        "ours_image",
        "ours_both",
    ]
    # Results of another scale are never mixed into a table.
    with pytest.raises(
        ValueError, match="Row ours_image .* other settings \\(scale differ\\); pass --rerun=true"
    ):
        run_comparison(
            draccus.parse(
                ComparisonConfig,
                args=_tiny(recorded, comparison, "--rows=[ours_image]", "--scale.steps=3")[1:],
            )
        )
    assert main(_tiny(recorded, comparison)) == 0  # restore the full table for the other tests


@pytest.mark.slow  # a training loop
def test_generalization_evaluates_the_best_row_on_given_sets(comparison, recorded, tmp_path):
    best = json.loads((comparison / "comparison.json").read_text())
    args = [
        "generalization",
        f"--checkpoint={comparison / 'comparison.json'}",
        f"--sets.lighting.root={recorded.test}",
        f"--sets.motion_variation.root={recorded.test}",
        f"--output_dir={tmp_path}",
        "--caption_metrics=false",
        "--progress=false",
    ]
    assert main(args) == 0
    table = json.loads((tmp_path / "generalization.json").read_text())
    assert table["checkpoint"] == best["rows"][best["best"]]["checkpoint"]
    assert list(table["sets"]) == ["lighting", "motion_variation"]
    # The command line carries only what applies to an evaluation (no training scale).
    assert "--scale." not in table["command"] and "--n_passes=100" in table["command"]
    md = (tmp_path / "generalization.md").read_text()
    for key, number, label in (("lighting", 2, "Lighting"), ("motion_variation", 4, "Motion Variation")):
        results = json.loads((tmp_path / "generalization" / key / "results.json").read_text())
        assert table["sets"][key]["ours"] == {k: results[k] for k in TAG_METRIC_KEYS}
        assert table["sets"][key]["thesis"] == THESIS_TABLE_4_3[key]
        assert f"| {number} | {label} | 2 | " in md
        assert f"{results['all']:.2f} ({THESIS_TABLE_4_3[key]['all']:.2f}) |" in md
    assert "Cogent Action" not in md and "Object Variation" not in md

    section = results_section(tmp_path)  # only generalization.json here
    assert section.startswith("## Results") and "Table 4.3" in section and "Table 4.2" not in section
    (tmp_path / "comparison.json").write_text((comparison / "comparison.json").read_text())
    assert main(["readme", f"--output_dir={tmp_path}"]) == 0
    section = (tmp_path / "results_section.md").read_text()
    assert "Table 4.2" in section and "Table 4.3" in section
    assert (
        "python -m robodesc.study comparison " in section
        and "python -m robodesc.study generalization " in section
    )
    assert "Scale: model size `tiny`, 2 steps of 4 samples" in section
    # per-task "all" of every row, from its results.json
    comparison_table = json.loads((comparison / "comparison.json").read_text())
    assert "All (%) per task" in section and "| # | Model | Ctrl. | Img. | exchange | pick |" in section
    for row in comparison_table["rows"].values():
        results = json.loads(Path(row["results"]).read_text())
        assert row["per_task"] == {t: m["all"] for t, m in results["per_task"].items()}

    # --readme: only the block between the markers changes
    readme = tmp_path / "README.md"
    readme.write_text(f"# Title\n\nbefore\n\n{README_START}\nold\n{README_END}\n\nafter\n")
    note = tmp_path / "note.md"
    note.write_text("Made here:\n\n- on one machine.\n")
    assert main(["readme", f"--output_dir={tmp_path}", f"--readme={readme}", f"--note_file={note}"]) == 0
    text = readme.read_text()
    assert text.startswith("# Title\n\nbefore\n\n" + README_START + "\n## Results")
    assert text.endswith("- on one machine.\n" + README_END + "\n\nafter\n") and "old" not in text
    readme.write_text("# no markers\n")
    assert main(["readme", f"--output_dir={tmp_path}", f"--readme={readme}"]) == 2
    assert readme.read_text() == "# no markers\n"


def test_caption_metric_table_when_present():
    rows = {
        key: {
            "label": row.label,
            "ctrl": row.ctrl,
            "img": row.img,
            "ours": dict.fromkeys(TAG_METRIC_KEYS, 50.0),
            "thesis": THESIS_TABLE_4_2[key],
            "caption": {
                "bleu1": 0.1234,
                "bleu2": 0.2,
                "bleu3": 0.3,
                "bleu4": 0.4,
                "meteor": 0.5,
                "rouge_l": 0.6,
            },
        }
        for key, row in ROWS.items()
    }
    rows["ours_both"]["ours"]["all"] = 60.0
    md = comparison_markdown(
        {"test": "t", "n_test_episodes": 1, "rows": rows, "best": "ours_both", "command": "c"}
    )
    assert "| # | Model | Ctrl. | Img. | BLEU-1 | BLEU-2 | BLEU-3 | BLEU-4 | METEOR | ROUGE-L |" in md
    assert "CIDEr-D |" not in md and md.count("| 0.1234 |") == 5
    assert "Best row: ours_both (All 60.00)" in md


def test_bad_arguments_are_refused(recorded, tmp_path, caplog):
    with pytest.raises(ValueError, match="`rows`"):
        ComparisonConfig(train=None, test=None, rows=["m2t_video"])
    with pytest.raises(ValueError, match="`sets` needs at least one"):
        GeneralizationConfig(checkpoint="x")
    args = [
        "comparison",
        f"--train.root={recorded.train}",
        f"--test.root={recorded.test}",
        "--scale.size=huge",
    ]
    assert main(args) == 2 and "`size` must be one of" in caplog.text
    assert main(["tables"]) == 2
    assert main(["readme", f"--output_dir={tmp_path}"]) == 2  # no study output there
