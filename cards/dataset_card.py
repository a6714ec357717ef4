"""The dataset card, rendered from the dataset itself (counts, tags, provenance).

    python -m cards.dataset_card data/robodesc      # writes data/robodesc/README.md

The recorder renders it after every run, so the card always describes the data beside it. The template
(`cards/templates/dataset_card.md`) is package data rendered with huggingface_hub's
`DatasetCard.from_template`, the way lerobot renders its own card.
"""

from __future__ import annotations

import json
import sys
from collections import Counter, defaultdict
from importlib import resources
from pathlib import Path

from cards.language_summary import EXAMPLE, draw_vqa_example, language_rows, style_counts
from dataset_builder import features as F
from dataset_builder.outcomes import OUTCOMES_FILE, episode_tags, failure_counts
from dataset_builder.provenance import integrator_of
from dataset_builder.rollout import is_rollout, rollout_outcomes

LICENSE = "apache-2.0"


INTEGRATOR_ABOUT = {
    "euler": "MuJoCo semi-implicit Euler",
    "implicitfast": "MuJoCo implicitfast",  # robosuite's; datasets recorded before the switch to Euler
}


def _physics_ms(timestep: dict | float | None) -> dict[str, float]:
    """MuJoCo step in ms per task (recordings before per-task steps stored one value for every task)."""
    if isinstance(timestep, dict):
        return {task: round(1000 * t, 3) for task, t in sorted(timestep.items())}
    return {"every task": round(1000 * timestep, 3)} if timestep else {}


def card_fields(root: Path) -> dict:
    """The template's fields, read from the dataset at `root` (meta + the tags column)."""
    import pyarrow.parquet as pq

    info = json.loads((root / "meta" / "info.json").read_text())
    prov = json.loads((root / "meta" / F.PROVENANCE_FILE).read_text())
    rc = prov["record_config"]
    per_task: Counter = Counter()
    per_tag: dict[str, Counter] = defaultdict(Counter)
    unlabeled = is_rollout(root)
    # without language: the outcome lines (task, and a failure's phase and result), no tags to count
    tags_of = rollout_outcomes(root) if unlabeled else episode_tags(root)
    example = None if unlabeled else next(iter(tags_of.values()), None)
    for tags in tags_of.values():
        per_task[tags["task"]] += 1
        for k, v in tags.items():
            if k not in ("task", "action") and not unlabeled:
                per_tag[k][v] += 1
    tasks_df = pq.read_table(root / "meta" / "tasks.parquet").to_pandas()
    example_task = str(tasks_df.index[0] if "task" not in tasks_df.columns else tasks_df["task"].iloc[0])
    from dataset_builder.conditions import ABOUT

    condition = rc.get("condition", "standard") or "standard"
    return {
        "pretty_name": f"robodesc: {', '.join(prov['record_config']['tasks_resolved'])} ({rc['split']})",
        "repo_id": rc["repo_id"],
        "local": rc["repo_id"].startswith("local/"),
        "tasks": rc["tasks_resolved"],
        "n_episodes": info["total_episodes"],
        "n_frames": info["total_frames"],
        "fps": info["fps"],
        "control_hz": prov["scene"]["control_hz"],
        "record_every": prov["scene"]["record_every"],
        "physics_ms": _physics_ms(prov["scene"].get("timestep")),
        "integrator": INTEGRATOR_ABOUT.get(integrator_of(prov), "MuJoCo"),
        "pour_particles": prov["scene"].get("pour_particles"),
        "split": rc["split"],
        "split_offset": prov["seeding"]["split_offset"],
        "condition": condition,
        "condition_about": ABOUT.get(condition, ""),
        "objects": rc["objects"].split(",") if rc["objects"] != "all" else ["all five"],
        "colors": rc["colors"].split(",") if rc["colors"] != "all" else ["all six"],
        "unlabeled": unlabeled,  # `--language false`: a policy rollout's dataset
        "per_task": dict(sorted(per_task.items())),
        "per_tag": {k: dict(sorted(v.items())) for k, v in sorted(per_tag.items())},
        "failures": failure_counts(tags_of),  # {} without failures: the card as before
        "n_failed": sum(sum(c.values()) for c in failure_counts(tags_of).values()),
        "outcomes_file": OUTCOMES_FILE,
        "codec": F.camera_codec(info) or "unknown codec",
        "camera_shape": tuple(info["features"][F.OBS_IMAGE]["shape"]),
        "example_task": example_task,
        "example_tags": json.dumps(example, sort_keys=True) if example else "{}",
        "versions": prov["versions"],
        "seeding": prov["seeding"],
        "styles": style_counts(language_rows(root)),
        "vqa_example": EXAMPLE if (root / EXAMPLE).is_file() else None,
        "command": "python -m dataset_builder.record "
        + " ".join(f"--{k} {v}" for k, v in rc.items() if k != "tasks_resolved" and v is not None),
        "license": LICENSE,
    }


def render_dataset_card(root: str | Path):
    """Renders the card of the dataset at `root` as a huggingface_hub `DatasetCard`."""
    from huggingface_hub import DatasetCard, DatasetCardData

    root = Path(root)
    fields = card_fields(root)
    data = DatasetCardData(
        license=LICENSE,
        pretty_name=fields["pretty_name"],
        tags=["LeRobot", "robotics", "robodesc", "language", "captioning", "bimanual", "robosuite"],
        task_categories=["robotics"],
        configs=[{"config_name": "default", "data_files": "data/*/*.parquet"}],
    )
    template = resources.files("cards") / "templates" / "dataset_card.md"
    return DatasetCard.from_template(data, template_str=template.read_text(), **fields)


def write_dataset_card(root: str | Path) -> Path:
    """Draws the example frame with its boxes, renders and writes `<root>/README.md`; returns its path."""
    draw_vqa_example(Path(root), language_rows(Path(root)))
    path = Path(root) / "README.md"
    render_dataset_card(root).save(path)
    return path


def main(argv: list[str] | None = None) -> int:
    """CLI: `python -m cards.dataset_card ROOT`."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m cards.dataset_card ROOT", file=sys.stderr)  # noqa: T201
        return 2
    root = Path(argv[0])
    if not (root / "meta" / F.PROVENANCE_FILE).is_file():
        print(f"error: {root} is not a robodesc dataset (no meta/{F.PROVENANCE_FILE})", file=sys.stderr)  # noqa: T201
        return 2
    print(write_dataset_card(root))  # noqa: T201
    return 0


if __name__ == "__main__":
    sys.exit(main())
