"""Which episodes of a dataset are failures (`--failure_rate`), and selecting the successes.

A failed episode's tags carry `"outcome": "failed"` with the phase it failed in (`failure`) and what
became of the object (`result`); a success's tags have no outcome (they are exactly the tags of a
recording without failures). A dataset with failures also lists them in `meta/robodesc_outcomes.json`
(`OUTCOMES_FILE`: `{"success": [episode indices], "failed": [...], "failures": {index: {task, failure,
result}}}`), so that a policy can be trained on its successes alone while a captioner learns from all:

    import json
    from lerobot.datasets import LeRobotDataset
    ok = json.load(open(f"{root}/meta/robodesc_outcomes.json"))["success"]
    ds = LeRobotDataset(repo_id, root=root, episodes=ok)

or `LeRobotDataset(repo_id, root=root, episodes=success_episodes(root))`, which also works on datasets
without the file (every episode a success). The file is written from the data after every recording
and merge, so episode indices are the dataset's own. A recording without language (`--language false`,
`dataset_builder.rollout`) has no tags: its file is written from the outcome lines the recorder kept per
seed, always, failures or not.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from dataset_builder import features as F
from dataset_builder.language.schema import is_failure

OUTCOMES_FILE = "robodesc_outcomes.json"


def episode_tags(root: str | Path) -> dict[int, dict]:
    """Episode index -> its tags, read from the data files (the first frame of each episode)."""
    import pyarrow.parquet as pq

    out: dict[int, dict] = {}
    for path in sorted((Path(root) / "data").rglob("*.parquet")):
        t = pq.read_table(path, columns=["episode_index", F.TAGS])
        for e, tags in zip(t.column("episode_index").to_pylist(), t.column(F.TAGS).to_pylist(), strict=True):
            if e not in out:
                out[e] = json.loads(tags)
    return out


def outcomes(tags_of: dict[int, dict]) -> dict:
    """The `OUTCOMES_FILE` content of episodes with these tags."""
    failed = {e: t for e, t in sorted(tags_of.items()) if is_failure(t)}
    return {
        "success": [e for e in sorted(tags_of) if e not in failed],
        "failed": list(failed),
        "failures": {str(e): {k: t[k] for k in ("task", "failure", "result")} for e, t in failed.items()},
    }


def failure_counts(tags_of: dict[int, dict]) -> dict[str, dict[str, int]]:
    """Task -> {"phase/result": failure episodes}, over the failures among these tags."""
    counts: dict[str, Counter] = {}
    for t in tags_of.values():
        if is_failure(t):
            counts.setdefault(t["task"], Counter())[f"{t['failure']}/{t['result']}"] += 1
    return {task: dict(sorted(c.items())) for task, c in sorted(counts.items())}


def write_outcomes(root: str | Path) -> Path | None:
    """Writes `meta/OUTCOMES_FILE` where the dataset holds failures (removes a stale one otherwise).

    A dataset without language always gets it (its outcome lines, `rollout.rollout_outcomes`).

    Returns:
        Its path, or None for a dataset of successes only (whose meta is as before failures existed).
    """
    from dataset_builder.rollout import is_rollout, rollout_outcomes

    path = Path(root) / "meta" / OUTCOMES_FILE
    rollout = is_rollout(root)
    content = outcomes(rollout_outcomes(root) if rollout else episode_tags(root))
    if not content["failed"] and not rollout:
        path.unlink(missing_ok=True)
        return None
    path.write_text(json.dumps(content, indent=1))
    return path


def success_episodes(root: str | Path) -> list[int]:
    """The indices of the successful episodes, for `LeRobotDataset(..., episodes=...)`."""
    path = Path(root) / "meta" / OUTCOMES_FILE
    if path.is_file():
        return list(json.loads(path.read_text())["success"])
    return sorted(e for e, t in episode_tags(root).items() if not is_failure(t))
