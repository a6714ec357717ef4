"""Auxiliary tag heads (ours, not in the thesis): name each tag of Table 4.1 from the encoder memory.

The thesis captioner learns the tags only through the words of its sentences, so a tag decided by one word
of one task (Pour's "partially"/"fully") gets little of the caption loss. The heads give every tag its own
loss and hand their predictions to the decoder:

    memory values M = [I_e; J_e] (B, N, H)
    trace reader (its own small GRU over the standardised trace J, max over time):
        r = W_r max_t GRU_w(ReLU(J W_in))                                             (B, H)
    per tag key k (agent, object, quantity, ...): a query attends over M (scaled dot product); it is a
    learnt q_k moved by the decoder's start state (which knows from the joints where the robot reached):
        a_k = q_k + W_q D_hidden_0                                                    (B, H)
        p_k = softmax(M a_k / sqrt(H)) . M + W_init D_hidden_0 + r                    (B, H)
        logits_k = W_k tanh(p_k) + U_k [vec(J); max_t J; min_t J]                    (B, n_k)
        t_k = softmax(logits_k) E_k         a soft tag embedding                     (B, H)
    the decoder attends to {t_k} as a third context beside C_i and C_j

The ``U_k`` term (the heads' trace probe) is a softmax regression on the whole standardised trace added
straight to the logits, outside the tanh: what separates Pour's partial from its full pour and one grasped
object from another is a linear function of that vector. The trace reader has its own GRU because the
captioner's joint GRU serves every word; how long and how far the pouring wrist stays tilted, somewhere
mid-trace, is what a max-pooled GRU trained on the tag alone reads.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn


class TagHead(nn.Module):
    """One classifier per tag key over the encoder memory, and soft embeddings of what it predicts.

    Args:
        hidden: Width H of the memory and of the tag embeddings.
        classes: ``{key: values}`` (``tag_classes_of``).
        joint_dim: Values per step of the standardised trace the reader reads (0: no trace reader).
        trace_width: Width of the trace reader's GRU.
        trace_steps: Steps T of the standardised trace for the trace probe (0: no trace probe); needs
            ``joint_dim``.
    """

    def __init__(
        self,
        hidden: int,
        classes: Mapping[str, Sequence[str]],
        joint_dim: int = 0,
        trace_width: int = 64,
        trace_steps: int = 0,
    ) -> None:
        super().__init__()
        self.keys = list(classes)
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
        self.sizes = [len(classes[k]) for k in self.keys]
        # one linear map to every key's logits at once, split per key in forward
        self.probe = (
            nn.Linear((trace_steps + 2) * joint_dim, sum(self.sizes)) if joint_dim and trace_steps else None
        )
        self.queries = nn.Parameter(torch.randn(len(self.sizes), hidden) / math.sqrt(hidden))  # (K, H)
        self.query_proj = nn.Linear(hidden, hidden, bias=False)
        self.init_proj = nn.Linear(hidden, hidden)
        self.classifiers = nn.ModuleList(nn.Linear(hidden, n) for n in self.sizes)
        self.embeddings = nn.ModuleList(nn.Linear(n, hidden, bias=False) for n in self.sizes)

    def forward(
        self, values: Tensor, init_hidden: Tensor, trace: Tensor | None = None
    ) -> tuple[list[Tensor], Tensor, list[Tensor] | None]:
        """Classify.

        Args:
            values: (B, N, H) encoder memory (image regions and joint steps).
            init_hidden: (B, H) decoder start state.
            trace: (B, T, D) standardised joint trace, read by the trace reader and the trace probe
                (required with either).

        Returns:
            Logits per key [(B, n_k)], the soft tag embeddings (B, K, H) and the trace probe's own logits
            per key (None without a probe), for its own loss (``CaptionerConfig.tag_probe_loss``).

        Raises:
            ValueError: If the head reads the trace and ``trace`` is None.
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
            direct = list(self.probe(features).split(self.sizes, dim=-1))  # [(B, n_k)]
            logits = [lg + d for lg, d in zip(logits, direct, strict=True)]
        embedded = torch.stack(
            [emb(lg.softmax(dim=-1)) for lg, emb in zip(logits, self.embeddings, strict=True)], dim=1
        )  # (B, K, H)
        return logits, embedded, direct
