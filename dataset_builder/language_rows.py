"""Writes each episode's paraphrases into lerobot's native `language_persistent` column.

LeRobot 0.6.1 has no API to write language rows at record time: its `language_persistent` column is filled
by its annotation pipeline, after `finalize()`. We drive that pipeline's staging and writer
without a VLM: one `style="task_aug"` row per paraphrase, which lerobot's recipe renderer rotates
through as `${task}`. The paraphrases come from the dataset's own `annotation.captions` feature, so this
step is idempotent and can be rerun on a resumed or merged dataset.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import pyarrow.parquet as pq

from dataset_builder import features as F


def _captions_by_episode(root: Path) -> dict[int, list[str]]:
    out: dict[int, list[str]] = {}
    for path in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(path, columns=["episode_index", F.CAPTIONS])
        eps = table.column("episode_index").to_pylist()
        caps = table.column(F.CAPTIONS).to_pylist()
        for e, c in zip(eps, caps, strict=True):
            if e not in out:
                out[e] = json.loads(c)
    return out


def write_task_aug_rows(root: str | Path) -> int:
    """Adds/refreshes `task_aug` rows for every episode of a finalized dataset. Returns the episode count."""
    from lerobot.annotations.steerable_pipeline.reader import iter_episodes
    from lerobot.annotations.steerable_pipeline.staging import EpisodeStaging
    from lerobot.annotations.steerable_pipeline.writer import LanguageColumnsWriter
    from lerobot.datasets.io_utils import load_info, write_info
    from lerobot.datasets.language import language_feature_info

    root = Path(root)
    captions = _captions_by_episode(root)
    records = list(iter_episodes(root))
    stage = Path(tempfile.mkdtemp(prefix="robodesc-lang-"))
    try:
        for rec in records:
            rows = [
                {
                    "role": "user",
                    "content": c,
                    "style": "task_aug",
                    "timestamp": 0.0,
                    "camera": None,
                    "tool_calls": None,
                }
                for c in captions.get(rec.episode_index, [])
            ]
            EpisodeStaging(stage, rec.episode_index).write("plan", rows)
        LanguageColumnsWriter().write_all(records, stage, root)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    info = load_info(root)
    info.features = {**info.features, **language_feature_info()}
    write_info(info, root)
    return len(records)
