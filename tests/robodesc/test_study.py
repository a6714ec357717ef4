"""The study commands: Table 4.2 (rows x seeds, checkpoints chosen on val) and Table 4.3, tiny scale."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import draccus
import pytest
import torch

from robodesc import study
from robodesc.metrics import TAG_METRIC_KEYS
from robodesc.study import ComparisonConfig, GeneralizationConfig, chosen_step, main, run_comparison
from robodesc.study_report import (
    GENERALIZATION_NAMES,
    README_END,
    README_START,
    ROWS,
    TABLE_ROWS,
    THESIS_TABLE_4_2,
    THESIS_TABLE_4_3,
    comparison_markdown,
    generalization_markdown,
    mean_sd,
    results_section,
)

torch.set_num_threads(1)
SEEDS = "--seeds=[0,1]"


def _tiny(recorded, out: Path, *extra: str) -> list[str]:
    return [
        "comparison",
        f"--train.root={recorded.train}",
        f"--val.root={recorded.val}",
        f"--test.root={recorded.test}",
        f"--output_dir={out}",
        "--scale.size=tiny",
        "--scale.steps=2",
        "--scale.select_every=1",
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
    assert (
        main(_tiny(recorded, out, SEEDS, "--rows=[m2t_image,ours_control,ours_both,ours_both_no_relight]"))
        == 0
    )
    return out


def _thesis_cells(md: str) -> list[list[float]]:
    """The thesis numbers, "(93.20)", of each table row of rendered Markdown."""
    rows = [line for line in md.splitlines() if line.startswith("| ") and "(" in line]
    return [[float(x) for x in re.findall(r"\((\d+\.\d+)\)", line)] for line in rows]


def _table(rows: dict, best: str = "ours_both") -> dict:
    return {
        "train": "tr", "val": "v", "test": "t", "n_train_episodes": 9, "n_val_episodes": 3,
        "n_test_episodes": 4, "seeds": [0, 1, 2], "best": best, "command": "c", "rows": rows,
    }  # fmt: skip


def _row(key: str, val_all: float, test_all: float) -> dict:
    row = ROWS[key]
    return {
        "label": row.label, "ctrl": row.ctrl, "img": row.img, "ablation": row.ablation, "caption": {},
        "thesis": THESIS_TABLE_4_2.get(key, dict.fromkeys(TAG_METRIC_KEYS)),
        "val": dict.fromkeys(TAG_METRIC_KEYS, [val_all, 1.0]),
        "test": {} if row.ablation else dict.fromkeys(TAG_METRIC_KEYS, [test_all, 2.0]),
    }  # fmt: skip


def test_the_thesis_tables_render_beside_ours_in_column_order():
    assert list(THESIS_TABLE_4_2) == list(TABLE_ROWS) and list(THESIS_TABLE_4_3) == list(GENERALIZATION_NAMES)
    for table in (THESIS_TABLE_4_2, THESIS_TABLE_4_3):
        for values in table.values():
            assert list(values) == list(TAG_METRIC_KEYS) and all(0.0 <= v <= 100.0 for v in values.values())
    md = comparison_markdown(_table({k: _row(k, 50.0, 40.0) for k in TABLE_ROWS}))
    assert _thesis_cells(md) == [[round(v, 2) for v in row.values()] for row in THESIS_TABLE_4_2.values()]
    assert md.count("40.00 ± 2.00 (") == len(TABLE_ROWS) * len(TAG_METRIC_KEYS)  # test cells: mean ± sd
    assert "3 training seeds (0, 1, 2)" in md and "chosen on v (3 episodes)" in md and "t (4 episodes)" in md
    unmeasured = dict.fromkeys(TAG_METRIC_KEYS)
    generalization = {
        "model": "m", "command": "c", "checkpoints": ["a", "b"],
        "sets": {
            key: {"label": label, "n_episodes": 3, "ours": unmeasured, "thesis": THESIS_TABLE_4_3[key]}
            for key, label in GENERALIZATION_NAMES.items()
        },
    }  # fmt: skip
    md = generalization_markdown(generalization)
    assert _thesis_cells(md) == [[round(v, 2) for v in row.values()] for row in THESIS_TABLE_4_3.values()]
    assert "over 2 training seeds" in md


def test_mean_sd_and_the_chosen_step():
    assert mean_sd([1.0, 3.0, None]) == (2.0, 1.0) and mean_sd([None]) is None
    history = [
        {"step": 1, "all": 10.0},
        {"step": 2, "all": 30.0},
        {"step": 3, "all": 30.0},
        {"step": 4, "all": 5.0},
    ]
    assert chosen_step(history, 4) == 3 and chosen_step([], 7) == 7


def test_the_best_row_is_chosen_on_val_where_val_and_test_disagree(monkeypatch, tmp_path, recorded):
    # val ranks ours_control first, test ranks m2t_image first: the study must follow val
    val = {"m2t_image": 40.0, "ours_control": 70.0, "ours_both": 60.0}
    test = {"m2t_image": 90.0, "ours_control": 50.0, "ours_both": 80.0}

    def fake_seed(key, seed, cfg, train_set):
        scores = dict.fromkeys(TAG_METRIC_KEYS)
        return {
            "step": 1, "checkpoint": f"{key}/{seed}",
            "val": {**scores, "all": val[key] + seed, "model": key, "n_episodes": 2, "per_task": {}},
            "test": {**scores, "all": test[key] - seed, "model": key, "n_episodes": 2, "per_task": {}},
        }  # fmt: skip

    monkeypatch.setattr(study, "run_seed", fake_seed)
    rows = "--rows=[m2t_image,ours_control,ours_both]"
    cfg = draccus.parse(ComparisonConfig, args=_tiny(recorded, tmp_path, rows, "--seeds=[0,2]")[1:])
    table = run_comparison(cfg)
    assert table["best"] == "ours_control"
    assert table["rows"]["ours_control"]["val"]["all"] == (71.0, 1.0)
    assert table["rows"]["m2t_image"]["test"]["all"] == (89.0, 1.0)
    assert "Best row on the validation split: ours_control" in (tmp_path / "comparison.md").read_text()


@pytest.mark.slow  # a training loop
def test_comparison_trains_rows_times_seeds_and_tabulates_them(comparison):
    table = json.loads((comparison / "comparison.json").read_text())
    assert list(table["rows"]) == ["m2t_image", "ours_control", "ours_both", "ours_both_no_relight"]
    assert table["seeds"] == [0, 1] and table["n_val_episodes"] == 2 and table["n_test_episodes"] == 2
    for key, row in table["rows"].items():
        assert set(row["seeds"]) == {"0", "1"}
        for seed, chosen in row["seeds"].items():
            base = comparison / "rows" / key / f"seed{seed}"
            history = json.loads((base / "chosen.json").read_text())
            assert chosen["step"] in (1, 2) and Path(chosen["checkpoint"]).name == f"{chosen['step']:06d}"
            val = json.loads((base / "eval_val" / "results.json").read_text())
            assert val["n_episodes"] == 2 and history["val"]["all"] == val["all"]
            assert (base / "eval_test" / "results.json").is_file() != ROWS[
                key
            ].ablation  # test never for ablations
        files = [comparison / "rows" / key / f"seed{s}" / "eval_val" / "results.json" for s in (0, 1)]
        vals = [json.loads(f.read_text())["all"] for f in files]
        assert row["val"]["all"] == pytest.approx(mean_sd(vals))
    assert table["rows"]["ours_both_no_relight"]["test"] == {}
    assert table["best"] != "ours_both_no_relight"  # ablations never become the table's best row
    train_cfg = json.loads(
        (comparison / "rows" / "ours_both" / "seed1" / "train" / "train_config.json").read_text()
    )
    assert (
        train_cfg["steps"] == 2 and train_cfg["dataset"]["episodes"] == [0, 1, 2] and train_cfg["seed"] == 1
    )
    assert train_cfg["model"]["hidden"] == 32 and train_cfg["val_dataset"]["root"].endswith("val")
    md = (comparison / "comparison.md").read_text()
    assert "Ablations of the both row, validation split only" in md and "Ours − relight" in md


@pytest.mark.slow  # a training loop
def test_recorded_command_reproduces_the_config(comparison, recorded):
    table = json.loads((comparison / "comparison.json").read_text())
    args = shlex.split(table["command"])
    assert args[:4] == ["python", "-m", "robodesc.study", "comparison"]
    cfg = draccus.parse(ComparisonConfig, args=args[4:])
    assert cfg.scale.steps == 2 and cfg.scale.size == "tiny" and cfg.test.root == str(recorded.test)
    assert cfg.val.root == str(recorded.val) and cfg.seeds == [0, 1] and cfg.scale.episodes == 3


@pytest.mark.slow  # a training loop
def test_finished_seeds_are_reused_not_retrained(comparison, recorded):
    results = comparison / "rows" / "ours_control" / "seed0" / "eval_test" / "results.json"
    before = results.stat().st_mtime_ns
    assert main(_tiny(recorded, comparison, SEEDS, "--rows=[ours_control]")) == 0
    assert results.stat().st_mtime_ns == before
    # Seeds run as separate processes are gathered: another seed list reuses seed 0 as it is.
    assert main(_tiny(recorded, comparison, "--seeds=[0]", "--rows=[ours_control]")) == 0
    assert results.stat().st_mtime_ns == before
    with pytest.raises(ValueError, match="Row ours_control seed 0 .* other settings \\(scale differ\\)"):
        run_comparison(
            draccus.parse(
                ComparisonConfig,
                args=_tiny(recorded, comparison, SEEDS, "--rows=[ours_control]", "--scale.steps=3")[1:],
            )
        )
    assert (
        main(
            _tiny(
                recorded, comparison, SEEDS, "--rows=[m2t_image,ours_control,ours_both,ours_both_no_relight]"
            )
        )
        == 0
    )


@pytest.mark.slow  # a training loop
def test_generalization_scores_every_seed_of_the_best_row(comparison, recorded, tmp_path):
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
    assert table["checkpoints"] == [s["checkpoint"] for s in best["rows"][best["best"]]["seeds"].values()]
    assert list(table["sets"]) == ["lighting", "motion_variation"]
    assert "--scale." not in table["command"] and "--n_passes=100" in table["command"]
    for key in ("lighting", "motion_variation"):
        runs = [json.loads((tmp_path / "generalization" / key / f"model{k}" / "results.json").read_text())
                for k in range(2)]  # fmt: skip
        assert table["sets"][key]["ours"]["all"] == pytest.approx(mean_sd([r["all"] for r in runs]))
    md = (tmp_path / "generalization.md").read_text()
    assert "| 2 | Lighting | 2 | " in md and "Cogent Action" not in md
    assert (tmp_path / "generalization_errors.png").stat().st_size > 1000  # the error analysis figure

    (tmp_path / "comparison.json").write_text((comparison / "comparison.json").read_text())
    assert main(["readme", f"--output_dir={tmp_path}"]) == 0
    section = (tmp_path / "results_section.md").read_text()
    assert section.startswith("## Results") and "Table 4.2" in section and "Table 4.3" in section
    assert "checkpoints every 1 steps, the best on the validation split kept" in section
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
    assert "Table 4.3" in results_section(tmp_path)


def test_bad_arguments_are_refused(recorded, tmp_path, caplog):
    with pytest.raises(ValueError, match="`rows`"):
        ComparisonConfig(train=None, val=None, test=None, rows=["m2t_video"])
    with pytest.raises(ValueError, match="`seeds`"):
        ComparisonConfig(train=None, val=None, test=None, seeds=[1, 1])
    with pytest.raises(ValueError, match="`sets` needs at least one"):
        GeneralizationConfig(checkpoint="x")
    args = ["comparison", f"--train.root={recorded.train}", f"--val.root={recorded.val}",
            f"--test.root={recorded.test}", "--scale.size=huge"]  # fmt: skip
    assert main(args) == 2 and "`size` must be one of" in caplog.text
    assert main(["tables"]) == 2
    assert main(["readme", f"--output_dir={tmp_path}"]) == 2  # no study output there
