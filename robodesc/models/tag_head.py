"""Auxiliary tag heads (ours, not in the thesis): name each tag of Table 4.1 from the encoder memory.

The thesis captioner learns the tags only through the words of its sentences. A tag decided by one word in
twenty of one task in five (Pour's "partially"/"fully") gets so little of the caption loss that the model
stayed at chance on it, although a linear probe reads it off the trace (``bench/joint_probe.py``). The heads
give every tag its own loss and hand their predictions to the decoder:

    memory values M = [I_e; J_e] (B, N, H)
    trace reader (its own small GRU over the standardised trace J, max over time):
        r = W_r max_t GRU_w(ReLU(J W_in))                                             (B, H)
    per tag key k (agent, object, quantity, ...): a query attends over M (scaled dot product); it is a
    learnt q_k moved by the decoder's start state (which knows from the joints where the robot reached):
        a_k = q_k + W_q D_hidden_0                                                    (B, H)
        p_k = softmax(M a_k / sqrt(H)) . M + W_init D_hidden_0 + r                    (B, H)
        logits_k = W_k tanh(p_k) + U_k [vec(J); max_t J; min_t J]                    (B, n_k)
        optional per-task probe (J^a: the raw trace standardised with task a's statistics):
        logits_k += sum_a P(a) (U_k^a [vec(J^a); max_t J^a; min_t J^a] + c_k^a)     (B, n_k)
        optional grasp-width probe (g: each gripper's min over time of the raw trace, on Gaussian bins):
        logits_k += sum_a P(a) G_k^a bins(g)                                          (B, n_k)
        t_k = softmax(logits_k) E_k         a soft tag embedding                     (B, H)
    the decoder attends to {t_k} as a third context beside C_i and C_j

The ``U_k`` term (the trace probe) is a softmax regression on the whole standardised trace added straight
to the logits: the linear probe of ``bench/joint_probe.py`` reads Pour's partial vs full pour and the
grasped object off exactly that vector, but summed into ``p_k`` under the tanh (beside the attention and
the start state) the same signal stayed at chance for quantity after 900 training steps.

Targets are the episode's stored tags (``BATCH_TAGS``); a key the episode's task lacks (Pick has no
quantity) or a value unseen in training is ignored by the loss. The classes per key are read from the
training tags by ``tag_classes_of`` and saved in the model config.

Why a reader of its own: the captioner's joint GRU serves every word, and in 1,800 steps it did not learn
Pour's partial vs full pour (the heads on its memory stayed at chance). The difference is how long and how
far the pouring wrist stays tilted, somewhere mid-trace; a 64-wide GRU max-pooled over time and trained on
that tag alone reads it at 100% of the test split after ~900 minibatches (``bench/joint_probe.py --gru``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from robodesc.models.normalize import TaskJointNormalizer

# Target of a tag an episode does not have.
IGNORE_TAG = -100
# Gripper openings in the 14-D trace (left arm first: 6 joints + gripper per arm), and their range
# (1 = open; the Robotiq fingers overshoot to ~1.034) that the grasp-width bins cover.
GRIPPER_CHANNELS = (6, 13)
GRASP_RANGE = (-0.05, 1.1)
# Tag keys the grasp-width probe answers for: the object Pick and Exchange hold (not Pour's container,
# whose side grasp closes less consistently; see CaptionerConfig.tag_grasp_bins).
GRASP_KEYS = ("object",)
# Keys of the stored tags that are not predicted ("task" repeats "action").
SKIPPED_KEYS = frozenset({"task"})


def _as_dict(tags: str | Mapping[str, str]) -> Mapping[str, str]:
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
        for key, value in _as_dict(t).items():
            if key not in SKIPPED_KEYS:
                values.setdefault(key, set()).add(str(value))
    return {key: sorted(values[key]) for key in sorted(values)}


def tag_tasks_of(tags: Sequence[str | Mapping[str, str]]) -> dict[str, list[str]]:
    """Every tag key of ``tags`` (task excluded) and the actions (tasks) whose episodes have it, sorted."""
    tasks: dict[str, set[str]] = {}
    for t in tags:
        d = _as_dict(t)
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
        d = _as_dict(t)
        rows.append([index[key].get(str(d[key]), IGNORE_TAG) if key in d else IGNORE_TAG for key in classes])
    return torch.tensor(rows, dtype=torch.long, device=device)


class TagHead(nn.Module):
    """One classifier per tag key over the encoder memory, and soft embeddings of what it predicts.

    Args:
        hidden: Width H of the memory and of the tag embeddings.
        classes: ``{key: values}`` (``tag_classes_of``).
        joint_dim: Values per step of the standardised trace the reader reads (0: no trace reader).
        trace_width: Width of the trace reader's GRU.
        trace_steps: Steps T of the standardised trace for the trace probe (0: no trace probe); needs
            ``joint_dim``.
        task_probe: Also add a trace probe per task: the raw trace standardised with each task's own
            statistics (``TaskJointNormalizer``), one softmax regression per task, mixed by the heads'
            probability of each action (detached). Needs ``trace_steps`` and an "action" key.
        grasp_bins: Also add a grasp-width probe per task (0: none): each gripper's most-closed value over
            the raw trace (how far it closed on what it held), encoded on this many Gaussian bins over
            the gripper's range, one linear map per task, mixed like the per-task probe. Needs
            ``joint_dim`` and an "action" key.
        grasp_keys: The keys the grasp-width probe answers for (what is held; keys absent from
            ``classes`` are ignored). On every key, its bins learnt Pour's quantity per training episode.
    """

    def __init__(
        self,
        hidden: int,
        classes: Mapping[str, Sequence[str]],
        joint_dim: int = 0,
        trace_width: int = 64,
        trace_steps: int = 0,
        task_probe: bool = False,
        grasp_bins: int = 0,
        grasp_keys: Sequence[str] = GRASP_KEYS,
    ) -> None:
        super().__init__()
        self.keys = list(classes)
        if grasp_bins and not joint_dim:
            raise ValueError("A grasp-width probe needs the joint trace (`joint_dim`).")
        if task_probe and not (joint_dim and trace_steps):
            raise ValueError("A per-task trace probe needs the joint trace (`joint_dim` and `trace_steps`).")
        if (task_probe or grasp_bins) and "action" not in self.keys:
            keys = self.keys
            raise ValueError(f"Per-task probes mix by the 'action' tag key; the tag keys are {keys}.")
        self.reader = (
            nn.ModuleDict(
                {
                    "proj": nn.Linear(joint_dim, trace_width),
                    "gru": nn.GRU(trace_width, trace_width, batch_first=True),
                    "out": nn.Linear(trace_width, hidden),
                }
            )
            if joint_dim and trace_width
            else None
        )
        sizes = [len(classes[k]) for k in self.keys]
        self.sizes = sizes
        # one linear map to every key's logits at once, split per key in forward
        self.probe = (
            nn.Linear((trace_steps + 2) * joint_dim, sum(sizes)) if joint_dim and trace_steps else None
        )
        self.action_key = self.keys.index("action") if task_probe or grasp_bins else None
        n_tasks = len(classes["action"]) if task_probe or grasp_bins else 0
        self.register_buffer(
            "grasp_centers",
            torch.linspace(*GRASP_RANGE, grasp_bins) if grasp_bins else None,
            persistent=False,
        )
        self.grasp_weight = (
            nn.Parameter(torch.zeros(n_tasks, len(GRIPPER_CHANNELS) * grasp_bins, sum(sizes)))
            if grasp_bins
            else None
        )
        answers = [k in grasp_keys for k, n in zip(self.keys, sizes, strict=True) for _ in range(n)]
        self.register_buffer(
            "grasp_columns", torch.tensor(answers, dtype=torch.bool) if grasp_bins else None, persistent=False
        )
        n_features = (trace_steps + 2) * joint_dim
        self.task_norm = TaskJointNormalizer(n_tasks, trace_steps, joint_dim) if task_probe else None
        # per task a: features (F,) -> every key's logits (S,), started at 0 like a fresh regression
        self.task_weight = nn.Parameter(torch.zeros(n_tasks, n_features, sum(sizes))) if task_probe else None
        self.task_bias = nn.Parameter(torch.zeros(n_tasks, sum(sizes))) if task_probe else None
        self.queries = nn.Parameter(torch.randn(len(sizes), hidden) / math.sqrt(hidden))  # (K, H)
        self.query_proj = nn.Linear(hidden, hidden, bias=False)
        self.init_proj = nn.Linear(hidden, hidden)
        self.classifiers = nn.ModuleList(nn.Linear(hidden, n) for n in sizes)
        self.embeddings = nn.ModuleList(nn.Linear(n, hidden, bias=False) for n in sizes)

    def forward(
        self,
        values: Tensor,
        init_hidden: Tensor,
        trace: Tensor | None = None,
        return_probe: bool = False,
        raw_trace: Tensor | None = None,
    ) -> tuple[list[Tensor], Tensor] | tuple[list[Tensor], Tensor, list[Tensor] | None]:
        """Classify.

        Args:
            values: (B, N, H) encoder memory (image regions and joint steps).
            init_hidden: (B, H) decoder start state.
            trace: (B, T, D) standardised joint trace, read by the trace reader and the trace probe
                (required with either).
            return_probe: Also return the trace probes' own logits per key (None without a probe), for
                their own loss (``CaptionerConfig.tag_probe_loss``).
            raw_trace: (B, T, D) joint trace before standardisation, for the per-task probe (required
                with it).

        Returns:
            Logits per key [(B, n_k)] and the soft tag embeddings (B, K, H) (and the probe's logits).

        Raises:
            ValueError: If the head has a trace reader and ``trace`` is None, or a per-task probe and
                ``raw_trace`` is None.
        """
        scale = 1.0 / math.sqrt(values.shape[-1])
        queries = self.queries[None] + self.query_proj(init_hidden)[:, None]  # (B, K, H)
        weights = (values @ queries.transpose(1, 2) * scale).softmax(dim=1)  # (B, N, K)
        pooled = weights.transpose(1, 2) @ values + self.init_proj(init_hidden)[:, None]  # (B, K, H)
        if (self.reader is not None or self.probe is not None) and trace is None:
            raise ValueError("This TagHead reads the joint trace: pass `trace` (B, T, D).")
        if self.reader is not None:
            states, _ = self.reader["gru"](F.relu(self.reader["proj"](trace)))  # (B, T, w)
            pooled = pooled + self.reader["out"](states.max(dim=1).values)[:, None]  # (B, K, H)
        pooled = torch.tanh(pooled)  # (B, K, H)
        logits = [clf(pooled[:, k]) for k, clf in enumerate(self.classifiers)]
        direct = None
        if self.probe is not None:
            features = torch.cat(
                [trace.flatten(1), trace.amax(dim=1), trace.amin(dim=1)], dim=1
            )  # (B, (T+2)D)
            direct = self.probe(features).split(self.sizes, dim=-1)  # [(B, n_k)]
            if self.task_norm is not None:
                if raw_trace is None:
                    raise ValueError("This TagHead has a per-task trace probe: pass `raw_trace` (B, T, D).")
                by_task = self.task_probe_logits(raw_trace, logits[self.action_key] + direct[self.action_key])
                direct = [d + t for d, t in zip(direct, by_task.split(self.sizes, dim=-1), strict=True)]
        if self.grasp_weight is not None:
            if raw_trace is None:
                raise ValueError("This TagHead has a grasp-width probe: pass `raw_trace` (B, T, D).")
            action = logits[self.action_key] + (direct[self.action_key] if direct is not None else 0.0)
            grasp = self.grasp_logits(raw_trace, action).split(self.sizes, dim=-1)
            direct = list(grasp) if direct is None else [d + g for d, g in zip(direct, grasp, strict=True)]
        if direct is not None:
            logits = [lg + d for lg, d in zip(logits, direct, strict=True)]
        embedded = torch.stack(
            [emb(lg.softmax(dim=-1)) for lg, emb in zip(logits, self.embeddings, strict=True)], dim=1
        )  # (B, K, H)
        if return_probe:
            return logits, embedded, None if direct is None else list(direct)
        return logits, embedded

    def task_probe_logits(self, raw_trace: Tensor, action_logits: Tensor) -> Tensor:
        """(B, S) every key's logits from the per-task probes, weighed by P(action) (no gradient to it)."""
        z = self.task_norm(raw_trace)  # (B, A, T, D)
        features = torch.cat([z.flatten(2), z.amax(dim=2), z.amin(dim=2)], dim=2)  # (B, A, F)
        per_task = torch.einsum("baf,afs->bas", features, self.task_weight) + self.task_bias  # (B, A, S)
        return _mix_by_action(per_task, action_logits)

    def grasp_features(self, raw_trace: Tensor) -> Tensor:
        """(B, 2 * bins): each gripper's most-closed value over the trace on Gaussian bins (sum ~1 each)."""
        return grasp_bins(raw_trace, self.grasp_centers)

    def grasp_logits(self, raw_trace: Tensor, action_logits: Tensor) -> Tensor:
        """(B, S) the grasp keys' logits of the per-task grasp probes (0 elsewhere), mixed by P(action)."""
        weight = self.grasp_weight * self.grasp_columns  # the other keys' columns stay 0 (no gradient)
        per_task = torch.einsum("bf,afs->bas", self.grasp_features(raw_trace), weight)  # (B, A, S)
        return _mix_by_action(per_task, action_logits)


def most_closed(raw_trace: Tensor) -> Tensor:
    """(B, 2): each gripper's most-closed value over the (B, T, D) trace (how wide what it held was)."""
    return raw_trace[..., list(GRIPPER_CHANNELS)].amin(dim=1).clamp(*GRASP_RANGE)


def grasp_bins(raw_trace: Tensor, centers: Tensor) -> Tensor:
    """(B, 2 * n): each gripper's most-closed value over the (B, T, D) trace on Gaussian bins at ``centers``.

    Each gripper's n bins sum to ~1 (the bin width is the spacing of ``centers``).
    """
    closed = most_closed(raw_trace)  # (B, 2)
    width = centers[1] - centers[0]
    bins = torch.exp(-0.5 * ((closed[..., None] - centers) / width) ** 2)  # (B, 2, n)
    return (bins / bins.sum(dim=-1, keepdim=True).clamp_min(1e-6)).flatten(1)


def _mix_by_action(per_task: Tensor, action_logits: Tensor) -> Tensor:
    """(B, A, S) per-task logits -> (B, S), weighed by the heads' P(action) (detached: it steers only)."""
    weights = action_logits.detach().float().softmax(dim=-1).to(per_task.dtype)  # (B, A)
    return (weights[:, :, None] * per_task).sum(dim=1)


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


def head_accuracy(
    predicted: Sequence[Mapping[str, str]], truth: Sequence[str | Mapping[str, str]]
) -> dict[str, float]:
    """Percent of episodes whose tag the heads named right, per key, over the episodes that have the key."""
    right: dict[str, int] = {}
    seen: dict[str, int] = {}
    for pred, t in zip(predicted, truth, strict=True):
        for key, value in _as_dict(t).items():
            if key in SKIPPED_KEYS or key not in pred:
                continue
            seen[key] = seen.get(key, 0) + 1
            right[key] = right.get(key, 0) + int(pred[key] == str(value))
    return {key: 100.0 * right[key] / seen[key] for key in sorted(seen)}


def head_all(
    predicted: Sequence[Mapping[str, str]], truth: Sequence[str | Mapping[str, str]]
) -> tuple[float, dict[str, float]]:
    """The thesis' "all" metric of the heads: percent of episodes with every tag of their task named right.

    Returns:
        The percent over all episodes and per task (by the episodes' ``task`` tag).
    """
    right: dict[str, list[bool]] = {}
    for pred, t in zip(predicted, truth, strict=True):
        tags = _as_dict(t)
        ok = all(pred.get(k) == str(v) for k, v in tags.items() if k not in SKIPPED_KEYS)
        right.setdefault(str(tags.get("task", "-")), []).append(ok)
    n = sum(len(v) for v in right.values())
    per_task = {task: 100.0 * sum(v) / len(v) for task, v in sorted(right.items())}
    return 100.0 * sum(sum(v) for v in right.values()) / max(n, 1), per_task
