"""The captioner's tag classes and targets: which values each tag key of Table 4.1 takes, and their loss.

Targets are the episode's stored tags (``BATCH_TAGS``, JSON strings); a key the episode's task lacks (Pick
has no quantity) or a value unseen in training is ignored by the loss. The classes per key are read from
the training tags by ``tag_classes_of`` and saved in the model config.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

# Target of a tag an episode does not have.
IGNORE_TAG = -100
# Keys of the stored tags that are not predicted ("task" repeats "action").
SKIPPED_KEYS = frozenset({"task"})


def as_dict(tags: str | Mapping[str, str]) -> Mapping[str, str]:
    """One episode's tags from the stored JSON string (a mapping passes through)."""
    return json.loads(tags) if isinstance(tags, str) else tags


def tag_classes_of(tags: Sequence[str | Mapping[str, str]]) -> dict[str, list[str]]:
    """Every tag key of ``tags`` (task excluded) and its values seen, both sorted.

    Args:
        tags: Per-episode tags, as stored (JSON strings) or dicts.

    Returns:
        ``{key: [value, ...]}``.

    Raises:
        ValueError: If ``tags`` is empty.
    """
    if not tags:
        raise ValueError("Cannot build tag classes from no episodes.")
    values: dict[str, set[str]] = {}
    for t in tags:
        for key, value in as_dict(t).items():
            if key not in SKIPPED_KEYS:
                values.setdefault(key, set()).add(str(value))
    return {key: sorted(values[key]) for key in sorted(values)}


def tag_tasks_of(tags: Sequence[str | Mapping[str, str]]) -> dict[str, list[str]]:
    """Every tag key of ``tags`` (task excluded) and the actions (tasks) whose episodes have it, sorted."""
    tasks: dict[str, set[str]] = {}
    for t in tags:
        d = as_dict(t)
        for key in d:
            if key not in SKIPPED_KEYS:
                tasks.setdefault(key, set()).add(str(d.get("action", d.get("task"))))
    return {key: sorted(tasks[key]) for key in sorted(tasks)}


def encode_tag_targets(
    tags: Sequence[str | Mapping[str, str]], classes: Mapping[str, Sequence[str]], device: torch.device
) -> Tensor:
    """(B, K) class indices of each episode's tags, ``IGNORE_TAG`` where it has none or an unseen value."""
    index = {key: {v: i for i, v in enumerate(vals)} for key, vals in classes.items()}
    rows = []
    for t in tags:
        d = as_dict(t)
        rows.append([index[key].get(str(d[key]), IGNORE_TAG) if key in d else IGNORE_TAG for key in classes])
    return torch.tensor(rows, dtype=torch.long, device=device)


def tag_loss(logits: Sequence[Tensor], targets: Tensor) -> tuple[Tensor, dict[str, float]]:
    """Mean over keys of each key's cross entropy (episodes without the key ignored).

    Args:
        logits: Per key (B, n_k).
        targets: (B, K) from ``encode_tag_targets``.

    Returns:
        The loss and scalars ``tag_loss`` and ``tag_acc`` (share of present tags predicted right).
    """
    losses, correct, present = [], 0, 0
    for k, lg in enumerate(logits):
        target = targets[:, k]
        mask = target != IGNORE_TAG
        if not bool(mask.any()):
            continue
        losses.append(F.cross_entropy(lg.float(), target, ignore_index=IGNORE_TAG))
        with torch.no_grad():
            correct += int((lg.argmax(dim=-1)[mask] == target[mask]).sum())
            present += int(mask.sum())
    loss = torch.stack(losses).mean() if losses else logits[0].sum() * 0.0
    return loss, {"tag_loss": float(loss.detach()), "tag_acc": correct / max(present, 1)}


def predicted_tags(logits: Sequence[Tensor], classes: Mapping[str, Sequence[str]]) -> list[dict[str, str]]:
    """Argmax value of every key per example (every key, whether or not the task has it)."""
    keys = list(classes)
    best = [lg.argmax(dim=-1).tolist() for lg in logits]
    n = len(best[0]) if best else 0
    return [{key: classes[key][best[k][b]] for k, key in enumerate(keys)} for b in range(n)]
