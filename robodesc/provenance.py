"""Where a checkpoint's training episodes came from, and the guards that keep the numbers honest.

Every checkpoint folder holds ``training_data.json``: the training dataset's root (or repo id), split,
condition, episode count, its seeds as sorted ranges and the sha256 of the seed list. Two guards read it:

- ``check_no_leakage``: evaluation refuses a dataset that shares an episode seed with the training data
  (the same scene would be scored as if unseen), naming both datasets;
- ``check_trainable``: training refuses a generalization set (a dataset recorded under a condition other
  than ``standard``): those sets are for testing what the model was never shown.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from robodesc.data.episodes import EpisodeIndex

TRAINING_DATA_FILE = "training_data.json"
TRAINABLE_CONDITION = "standard"


class LeakageError(ValueError):
    """An evaluation dataset shares episodes (seeds) with the checkpoint's training data."""


def _ranges(seeds: list[int]) -> list[list[int]]:
    """Sorted seeds as ``[[first, last], ...]`` runs of consecutive integers."""
    out: list[list[int]] = []
    for s in sorted(set(seeds)):
        if out and s == out[-1][1] + 1:
            out[-1][1] = s
        else:
            out.append([s, s])
    return out


def recording_of(index: EpisodeIndex) -> dict:
    """The split and condition a dataset was recorded with (its ``meta/robodesc.json``; {} if none)."""
    path = index.meta_dir / "robodesc.json"
    if not path.is_file():
        return {}
    rc = json.loads(path.read_text(encoding="utf-8")).get("record_config", {})
    return {"split": rc.get("split"), "condition": rc.get("condition") or TRAINABLE_CONDITION}


def training_data(index: EpisodeIndex) -> dict:
    """The provenance of a training index (module docstring)."""
    seeds = sorted(index.seeds)
    return {
        "dataset": index.config.name,
        **recording_of(index),
        "n_episodes": len(index),
        "seed_ranges": _ranges(seeds),
        "seeds_sha256": hashlib.sha256(json.dumps(seeds).encode()).hexdigest(),
    }


def write_training_data(folder: Path, info: dict) -> None:
    """Write ``info`` as the checkpoint folder's ``training_data.json``."""
    (Path(folder) / TRAINING_DATA_FILE).write_text(json.dumps(info, indent=1) + "\n", encoding="utf-8")


def read_training_data(folder: str | Path) -> dict | None:
    """The checkpoint's training provenance, or None for a checkpoint without it."""
    path = Path(folder) / TRAINING_DATA_FILE
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def overlap(info: dict, seeds: list[int]) -> list[int]:
    """The seeds of ``seeds`` that lie in the training data's seed ranges."""
    import bisect

    starts = [a for a, _ in info["seed_ranges"]]
    out = []
    for s in seeds:
        k = bisect.bisect_right(starts, s) - 1
        if k >= 0 and s <= info["seed_ranges"][k][1]:
            out.append(s)
    return out


def check_no_leakage(checkpoint: str | Path, index: EpisodeIndex) -> None:
    """Refuse to score ``index`` with a checkpoint trained on any of its episodes.

    Raises:
        LeakageError: Naming both datasets and how many episodes they share.
    """
    info = read_training_data(checkpoint)
    if info is None:
        return
    shared = overlap(info, index.seeds)
    if shared:
        raise LeakageError(
            f"{index.config.name} shares {len(shared)} of its {len(index)} episodes (seeds such as "
            f"{shared[0]}) with the training data of {checkpoint} ({info['dataset']}): scoring it would "
            "count seen scenes as unseen. Evaluate on a split recorded with other seeds (--split val, test)."
        )


def check_trainable(index: EpisodeIndex) -> None:
    """Refuse to train on a generalization set.

    Raises:
        ValueError: The dataset was recorded under a condition other than ``standard``.
    """
    condition = recording_of(index).get("condition", TRAINABLE_CONDITION)
    if condition != TRAINABLE_CONDITION:
        raise ValueError(
            f"{index.config.name} is a generalization set (recorded with --condition={condition}); "
            "generalization sets are for testing only. Train on a standard recording."
        )
