"""Checks of a dataset's language columns, by lerobot's own rules and by what the simulator recorded.

Used by `dataset_builder.validate`. Per episode:

- lerobot: every row in the column its style routes to (`column_for_style`), `camera` set exactly on
  view-dependent rows (`validate_camera_field`), and the rows staged back as lerobot's annotation
  pipeline stages them pass its `StagingValidator` (event timestamps on frames, VQA answers in one of
  its JSON shapes, one question per frame and camera, memory at subtask boundaries, a plan);
- steps: subtask timestamps strictly increasing, the first on the first frame, all on frames of the
  episode; the plan lists the subtasks; the subtask sentences read back to the episode's tags through
  the inverse template engine (`step_sentences.read_steps`);
- boxes: every bbox inside the frame and holding its object's projected centre (the centre the recorder
  kept in `meta/robodesc_language.jsonl`, projected again here through the front camera).
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq

from dataset_builder import features as F
from dataset_builder.language.step_sentences import plan_text, read_steps
from dataset_builder.language_rows import read_language

Report = Callable[[int, str], None]


def episode_rows(root: Path) -> dict[int, dict]:
    """Episode -> {"timestamps", "persistent" (its rows), "events" (rows with their frame's timestamp)}."""
    out: dict[int, dict] = {}
    columns = ["episode_index", "timestamp", F.LANGUAGE_PERSISTENT, F.LANGUAGE_EVENTS]
    for path in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(path, columns=columns)
        eps = table.column("episode_index").to_pylist()
        ts = table.column("timestamp").to_pylist()
        events = table.column(F.LANGUAGE_EVENTS).to_pylist()
        persistent = table.column(F.LANGUAGE_PERSISTENT)
        for i, (e, t, ev) in enumerate(zip(eps, ts, events, strict=True)):
            if e not in out:
                out[e] = {"timestamps": [], "persistent": persistent[i].as_py() or [], "events": []}
            out[e]["timestamps"].append(float(t))
            out[e]["events"] += [{**row, "timestamp": float(t)} for row in ev or []]
    return out


def check_lerobot(rows: dict[int, dict], add: Report) -> None:
    """The routing and camera rules of lerobot, then its `StagingValidator` on the rows staged back.

    Its warnings count as problems too where an episode has step rows (a plan, memory at subtask
    changes); an episode recorded with paraphrases only is held to its errors.
    """
    from lerobot.annotations.steerable_pipeline.reader import EpisodeRecord
    from lerobot.annotations.steerable_pipeline.staging import EpisodeStaging
    from lerobot.annotations.steerable_pipeline.validator import StagingValidator
    from lerobot.datasets.language import column_for_style, validate_camera_field

    records: dict[bool, list] = {True: [], False: []}  # by whether the episode has subtask rows
    stage = Path(tempfile.mkdtemp(prefix="robodesc-check-"))
    try:
        for e, ep in sorted(rows.items()):
            for column, key in ((F.LANGUAGE_PERSISTENT, "persistent"), (F.LANGUAGE_EVENTS, "events")):
                for row in ep[key]:
                    try:
                        if column_for_style(row["style"]) != column:
                            add(e, f"{row['style']!r} row stored in {column}")
                        validate_camera_field(row["style"], row["camera"])
                    except ValueError as err:
                        add(e, f"{column}: {err}")
            staging = EpisodeStaging(stage, e)
            staging.write("plan", ep["persistent"])
            staging.write("vqa", ep["events"])
            n = len(ep["timestamps"])
            steps = any(r["style"] == "subtask" for r in ep["persistent"])
            records[steps].append(
                EpisodeRecord(e, "", tuple(ep["timestamps"]), tuple(range(n)), Path(), 0, n)
            )
        validator = StagingValidator(dataset_camera_keys=(F.OBS_IMAGE,))
        reports = {steps: validator.validate(recs, stage) for steps, recs in records.items()}
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    messages = reports[True].errors + reports[True].warnings + reports[False].errors
    for message in messages:
        add(-1, f"lerobot's StagingValidator: {message}")


def check_steps(e: int, ep: dict, tags: dict, add: Report) -> None:
    """Subtask timing and plan, and the subtask sentences read back to the episode's tags."""
    subtasks = sorted((r for r in ep["persistent"] if r["style"] == "subtask"), key=lambda r: r["timestamp"])
    if not subtasks:
        return
    times = [float(r["timestamp"]) for r in subtasks]
    frames = set(ep["timestamps"])
    if times[0] != ep["timestamps"][0]:
        add(e, f"the first subtask starts at {times[0]} s, not at the first frame ({ep['timestamps'][0]} s)")
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        add(e, f"subtask timestamps are not strictly increasing: {times}")
    if not frames.issuperset(times):
        add(e, f"subtask timestamps {sorted(set(times) - frames)} are not frames of the episode")
    sentences = [r["content"] for r in subtasks]
    plans = [r["content"] for r in ep["persistent"] if r["style"] == "plan"]
    if plans != [plan_text(sentences)]:
        add(e, f"the plan rows {plans} do not list the {len(sentences)} subtasks")
    read, _ = read_steps(sentences)
    if read != tags:
        add(e, f"the subtasks {sentences} read as {read}, the tags say {tags}")


def check_boxes(e: int, ep: dict, centres: dict | None, size: int, add: Report) -> None:
    """Every bbox inside the frame and holding its object's projected centre."""
    from dataset_builder.world.sim import scene_geometry

    frame_of = {t: i for i, t in enumerate(ep["timestamps"])}
    for row in ep["events"]:
        if row["style"] != "vqa" or row["role"] != "assistant":
            continue
        answer = json.loads(row["content"])
        for det in answer.get("detections", []):
            x1, y1, x2, y2 = det["bbox"]
            where = f"bbox of {det['label']!r} at {row['timestamp']} s"
            if not (0 <= x1 < x2 <= size and 0 <= y1 < y2 <= size):
                add(e, f"{where} {det['bbox']} is not inside the {size}x{size} frame")
            centre = (centres or {}).get(str(frame_of.get(row["timestamp"])), {}).get(det["label"])
            if centre is None:
                add(e, f"{where}: no recorded centre in meta/robodesc_language.jsonl")
                continue
            (u, v), _ = scene_geometry(size).project(centre)
            if not (x1 <= u <= x2 and y1 <= v <= y2):
                add(e, f"{where} {det['bbox']} does not hold its projected centre ({u:.1f}, {v:.1f})")


def check_language(
    root: Path, tags_of: dict[int, dict], seed_of: dict[int, int], size: int, add: Report
) -> None:
    """All of the above for every episode of the dataset at `root`.

    Args:
        root: The dataset.
        tags_of: Episode -> its (validated) tags.
        seed_of: Episode -> its seed (the key of its line in the recorder's language file); an episode
            left out (its seed is another's too, reported already) has its boxes left unchecked.
        size: The camera frames' side (pixels).
        add: Called with (episode, problem) for each problem found (-1: the dataset).
    """
    info = json.loads((root / "meta" / "info.json").read_text())
    from lerobot.datasets.language import language_feature_info

    for key, feature in language_feature_info().items():
        if info["features"].get(key, {}).get("dtype") != feature["dtype"]:
            add(-1, f"meta/info.json does not declare {key} as a {feature['dtype']!r} feature")
            return
    rows = episode_rows(root)
    check_lerobot(rows, add)
    lines = read_language(root)
    for e, ep in sorted(rows.items()):
        if e in tags_of:
            check_steps(e, ep, tags_of[e], add)
        if e in seed_of:
            line = lines.get(seed_of[e])
            check_boxes(e, ep, line.get("centres") if line else None, size, add)
