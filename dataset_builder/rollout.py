"""Recordings without language (`--language false`): what a policy rollout's dataset looks like.

Such a dataset has no `annotation.tags` / `annotation.captions` features, no lerobot language columns
and no `meta/robodesc_language.jsonl`. Each episode's `task` is the instruction the robots were given:
the canonical sentence (`generate(tags).canonical`, a function of the tags alone) of its intended tags
(`intended_tags`):

- a success: its own tags (what the simulator measured: the expert's aims, met);
- a failure: the tags it would have had, i.e. its tags without `outcome`, `failure` and `result`, plus
  what only a success measures as the expert aimed it (Open's direction, Pour's quantity:
  `TaskBase.aimed_tags`).

The simulator's own success check is kept beside the data: one line per episode in
`meta/robodesc_outcomes.jsonl` (`OUTCOME_LINES`, keyed by seed, appended before the episode is saved, so
it survives resumes and shard merges like the language sidecar), from which
`meta/robodesc_outcomes.json` is written after every recording and merge, always (even when every
episode succeeded: a success detector can be scored on it, `robodesc.success`).
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq

from dataset_builder import features as F
from dataset_builder.language import MISSING, generate, is_failure, parse, validate_tags
from dataset_builder.language_rows import read_keyed_lines

OUTCOME_LINES = "robodesc_outcomes.jsonl"
OUTCOME_KEYS = ("outcome", "failure", "result")  # what a failure's tags add to the task's


def is_rollout(root: str | Path) -> bool:
    """Whether the dataset at `root` was recorded without language (its provenance says `language: false`)."""
    path = Path(root) / "meta" / F.PROVENANCE_FILE
    try:
        prov = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return prov.get("record_config", {}).get("language", True) is False


def intended_tags(ep) -> dict[str, str]:
    """The success tags of what episode `ep` was asked to do (module docstring)."""
    from dataset_builder.tasks import TASKS

    if not is_failure(ep.tags):
        return dict(ep.tags)
    asked = {k: v for k, v in ep.tags.items() if k not in OUTCOME_KEYS}
    return validate_tags(asked | TASKS[ep.task]().aimed_tags(ep.spec))


def instruction(tags: dict[str, str]) -> str:
    """The intended instruction of success tags `tags`: their canonical sentence."""
    return generate(tags, seed=0).canonical


def read_instruction(sentence: str | None) -> dict[str, str]:
    """The intended tags of an instruction (the inverse engine's reading of it).

    Raises:
        ValueError: It does not read as a whole success tag set (a failure, a tag missing, invalid).
    """
    tags = parse(sentence or "")
    if is_failure(tags) or MISSING in tags.values():
        raise ValueError(f"it reads as {tags}: a failure or a tag missing")
    return validate_tags(tags)


def outcome_line(ep) -> dict:
    """The `OUTCOME_LINES` line of episode `ep`: its seed, task and, for a failure, phase and result."""
    line = {"seed": int(ep.seed), "task": ep.task.value}
    return line | {k: ep.tags[k] for k in OUTCOME_KEYS} if is_failure(ep.tags) else line


def rollout_outcomes(root: str | Path) -> dict[int, dict]:
    """Episode index -> its outcome line (`outcome_line`), matched by the seed of its data rows.

    Raises:
        ValueError: An episode's seed has no line (the file was removed or cut).
    """
    root = Path(root)
    lines = read_keyed_lines(root / "meta" / OUTCOME_LINES, "seed")
    out: dict[int, dict] = {}
    for path in sorted((root / "data").rglob("*.parquet")):
        t = pq.read_table(path, columns=["episode_index", F.SEED])
        for e, s in zip(t.column("episode_index").to_pylist(), t.column(F.SEED).to_pylist(), strict=True):
            seed = int(s[0] if isinstance(s, list) else s)
            if e in out:
                continue
            if seed not in lines:
                raise ValueError(f"{root}: episode {e} (seed {seed}) has no line in meta/{OUTCOME_LINES}")
            out[e] = lines[seed]
    return out
