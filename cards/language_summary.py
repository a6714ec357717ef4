"""What the dataset card says about the language columns: the styles present and a frame with its boxes.

`style_counts` counts the rows of each lerobot language style (a persistent row once per episode, as
it is broadcast to every frame of it; an event row once); `draw_vqa_example` draws the first frame of
the dataset whose bounding-box answer has the most boxes, with its boxes and labels, into
`meta/vqa_example.png`.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from dataset_builder import features as F

EXAMPLE = "meta/vqa_example.png"
SCALE = 3  # the 128 px frame is drawn 3x larger (nearest neighbour) so the boxes are readable


def language_rows(root: Path) -> dict[int, dict]:
    """Every episode's rows (`language_check.episode_rows`); {} for a dataset without language columns."""
    from dataset_builder.language_check import episode_rows

    info = json.loads((root / "meta" / "info.json").read_text())
    return episode_rows(root) if F.LANGUAGE_EVENTS in info["features"] else {}


def style_counts(rows: dict[int, dict]) -> dict[str, dict[str, int]]:
    """Style -> {"rows": how many, "episodes": how many episodes have one}, persistent styles first."""
    rows_of, episodes_of = Counter(), Counter()
    for ep in rows.values():
        styles = [r["style"] for r in ep["persistent"]] + [r["style"] or "tool call" for r in ep["events"]]
        rows_of.update(styles)
        episodes_of.update(set(styles))
    order = ["task_aug", "plan", "subtask", "memory", "motion", "vqa"]
    styles = sorted(rows_of, key=lambda s: (order.index(s) if s in order else len(order), s))
    return {s: {"rows": rows_of[s], "episodes": episodes_of[s]} for s in styles}


def _most_boxes(rows: dict[int, dict]) -> tuple[int, float, list[dict]] | None:
    """(episode, timestamp, detections) of the first bbox answer with the most boxes."""
    best = None
    for e, ep in sorted(rows.items()):
        for row in ep["events"]:
            if row["style"] == "vqa" and row["role"] == "assistant":
                detections = json.loads(row["content"]).get("detections") or []
                if detections and (best is None or len(detections) > len(best[2])):
                    best = (e, row["timestamp"], detections)
    return best


def draw_vqa_example(root: Path, rows: dict[int, dict]) -> str | None:
    """Draws a bbox answer (the most boxes) on its frame into `root / EXAMPLE`; returns that path or None."""
    from lerobot.datasets import LeRobotDataset
    from PIL import Image, ImageDraw

    found = _most_boxes(rows)
    if found is None:
        return None
    e, t, detections = found
    ds = LeRobotDataset("local/robodesc", root=root, episodes=[e], video_backend="pyav")
    frame = ds[rows[e]["timestamps"].index(t)]  # positions count within the episodes loaded
    pixels = (frame[F.OBS_IMAGE].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    image = Image.fromarray(pixels).resize((pixels.shape[1] * SCALE, pixels.shape[0] * SCALE), Image.NEAREST)
    draw = ImageDraw.Draw(image)
    for i, det in enumerate(detections):
        x1, y1, x2, y2 = (SCALE * v for v in det["bbox"])
        draw.rectangle([x1, y1, x2 - 1, y2 - 1], outline=(255, 255, 0), width=2)
        draw.text((x2 + 3, y1 + 12 * i), det["label"], fill=(255, 255, 0))  # beside it: boxes may overlap
    path = root / EXAMPLE
    image.save(path)
    return EXAMPLE
