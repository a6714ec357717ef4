"""The thesis captioner as a plain ``nn.Module``: encoders, attention and the GRU decoder (Chapter 3).

Data flow (B batch, R regions, T joint steps, H hidden, E word embedding, L tokens, V vocabulary)::

    regions (B, R, F) --Linear+ReLU (3.2)--> I_e (B, R, H) --W_ki (once)--> image keys (B, R, H)
    joints (B, T, 14) --standardise--Linear+ReLU--> GRU (3.3) --> J_e (B, T, H), J_hidden (B, H)
        joint_max_pool (ours): P = max_t J_e (B, H); J_e <- [J_e; P], J_hidden += P
        trace_summary (ours): S = tanh(W vec(J)) (B, H); J_e <- [J_e; S], J_hidden += S
    J_e --W_kj (once)--> joint keys (B, T, H)
    decoder, per token t:
        C_i = attn(D_hidden, image keys, I_e)       additive attention, eq. 3.4-3.5
        C_j = attn(D_hidden, joint keys, J_e)       eq. 3.6-3.7
        C_final = self-attention pooling over the set {C_i, C_j}   eq. 3.8
        (tag heads, ours: C_t = attn(D_hidden, tag keys, T_e) joins the set; see tag_head.py)
        D_hidden = GRUCell([embed(w_{t-1}), C_final], D_hidden)     eq. 3.9, D_hidden_0 = J_hidden
        logits_t = Linear(dropout(D_hidden))                         (B, V)
        (tag_copy, ours: logits_t += sum_k sigmoid(W_g D_hidden)_k W_k log p_k, the heads' answers)
    image_dropout (ours, training only): all regions of an example zeroed with that probability

The key projections ``I_e W_k + b_k`` and ``J_e W_k + b_k`` do not depend on the decoder state, so they are
computed once per sequence (``Captioner.encode``) and reused at every step by training, greedy and beam
decoding alike, instead of once per step and token.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from robodesc.constants import BATCH_JOINTS
from robodesc.data.vocab import PAD_ID
from robodesc.models.captioner.blocks import (
    AdditiveAttention,
    ContextSelfAttention,
    ImageEncoder,
    JointEncoder,
)
from robodesc.models.captioner.configuration_captioner import CaptionerConfig, Modality
from robodesc.models.captioner.tag_head import TagHead
from robodesc.models.captioner.trace_probe import TraceProbe

# Log-probabilities of the heads' answers are clamped here before ``tag_copy`` maps them to word logits.
LOG_PROB_FLOOR = 10.0


@dataclass
class EncoderMemory:
    """Everything the decoder reads that stays fixed over one caption (encoded once per sequence).

    Attributes:
        init_hidden: (B, H) decoder start state: J_hidden, or a linear map of the mean I_e (image only).
        image_values: (B, R, H) I_e, or None without images.
        image_keys: (B, R, H) I_e W_ki + b_ki, or None.
        joint_values: (B, T, H) J_e, or None without joints.
        joint_keys: (B, T, H) J_e W_kj + b_kj, or None.
        tag_values: (B, K, H) soft embeddings of the tag heads' predictions, or None without tag heads.
        tag_keys: (B, K, H) their attention keys, or None.
        tag_logits: Per tag key (B, n_k) logits of the tag heads (for their loss), or None.
        tag_words: (B, K, V) word logits of each key's answer (``tag_copy``), or None.
        probe_logits: Per tag key (B, n_k) logits of the heads' trace probe alone (``tag_probe_loss``).
        trace_logits: Per tag key (B, n_k) logits of the fitted trace probe (zeros for keys it never
            answers), or None when it does not decide (training, no probe, or switched off).
        probe_decides: (B, K) True where the trace probe answers for the key, or None.
        banned: (B, V) True for the words decoding must not write (the trace probe's other values), or None.
    """

    init_hidden: Tensor
    image_values: Tensor | None = None
    image_keys: Tensor | None = None
    joint_values: Tensor | None = None
    joint_keys: Tensor | None = None
    tag_values: Tensor | None = None
    tag_keys: Tensor | None = None
    tag_logits: list[Tensor] | None = None
    tag_words: Tensor | None = None
    probe_logits: list[Tensor] | None = None
    trace_logits: list[Tensor] | None = None
    probe_decides: Tensor | None = None
    banned: Tensor | None = None

    def repeat_interleave(self, repeats: int) -> EncoderMemory:
        """Repeat every example ``repeats`` times along the batch (for beams): B -> B * repeats."""

        def rep(value: Tensor | list[Tensor] | None) -> Tensor | list[Tensor] | None:
            if isinstance(value, list):
                return [v.repeat_interleave(repeats, dim=0) for v in value]
            return None if value is None else value.repeat_interleave(repeats, dim=0)

        return EncoderMemory(**{name: rep(value) for name, value in vars(self).items()})

    def answer_logits(self) -> list[Tensor] | None:
        """Per tag key (B, n_k) logits of the answer: the trace probe's where it answers, else the heads'."""
        if self.probe_decides is None or self.tag_logits is None:
            return self.tag_logits
        return [
            torch.where(self.probe_decides[:, k, None], probe.to(heads.dtype), heads)
            for k, (heads, probe) in enumerate(zip(self.tag_logits, self.trace_logits, strict=True))
        ]


class Captioner(nn.Module):
    """Encoders, attention and GRU decoder of the thesis model, with our additions (plain ``nn.Module``).

    Args:
        config: The captioner config.
    """

    def __init__(self, config: CaptionerConfig) -> None:
        super().__init__()
        self.config = config
        H = config.hidden
        self.image_encoder = ImageEncoder(config) if config.uses_images else None
        self.image_attention = AdditiveAttention(H) if config.uses_images else None
        self.joint_encoder = JointEncoder(config) if config.uses_joints else None
        self.joint_attention = AdditiveAttention(H) if config.uses_joints else None
        self.tag_head = (
            TagHead(
                H,
                config.tag_classes,
                joint_dim=config.joint_dim if config.uses_joints else 0,
                trace_width=config.tag_trace_width,
                trace_steps=config.n_joint_steps if config.tag_trace_probe else 0,
            )
            if config.uses_tag_head
            else None
        )
        self.tag_attention = AdditiveAttention(H) if config.uses_tag_head else None
        self.trace_probe = (
            TraceProbe(config.tag_classes, config.n_joint_steps, config.joint_dim)
            if config.uses_trace_probe
            else None
        )
        self.tag_copy = (
            nn.ModuleDict(
                {
                    "gate": nn.Linear(H, len(config.tag_classes)),
                    "words": nn.ModuleList(
                        nn.Linear(len(values), config.vocab_size, bias=False)
                        for values in config.tag_classes.values()
                    ),
                }
            )
            if config.uses_tag_head and config.tag_copy
            else None
        )
        n_contexts = int(config.uses_images) + int(config.uses_joints) + int(config.uses_tag_head)
        self.fusion = ContextSelfAttention(H) if n_contexts > 1 else None
        # Image-only has no J_hidden to start the decoder from (see CaptionerConfig.modality).
        self.init_from_image = nn.Linear(H, H) if config.modality == Modality.IMAGE else None
        self.embedding = nn.Embedding(config.vocab_size, config.embed_dim, padding_idx=PAD_ID)
        self.cell = nn.GRUCell(config.embed_dim + H, H)
        self.dropout = nn.Dropout(config.dropout)
        self.out = nn.Linear(H, config.vocab_size)

    def encode(self, batch: dict[str, Tensor]) -> EncoderMemory:
        """Run the encoders and the tag heads, and project the attention keys once."""
        memory = {}
        if self.image_encoder is not None:
            image_values = self.image_encoder(batch)  # (B, R, H)
            if self.training and self.config.image_dropout > 0 and self.joint_encoder is not None:
                keep = torch.rand(image_values.shape[0], 1, 1, device=image_values.device)
                image_values = image_values * (keep >= self.config.image_dropout)  # whole examples zeroed
            memory["image_values"] = image_values
            memory["image_keys"] = self.image_attention.project_keys(image_values)  # (B, R, H)
        if self.joint_encoder is not None:
            joint_values, joint_hidden = self.joint_encoder(batch[BATCH_JOINTS])  # (B, T, H), (B, H)
            memory["joint_values"] = joint_values
            memory["joint_keys"] = self.joint_attention.project_keys(joint_values)  # (B, T, H)
            memory["init_hidden"] = joint_hidden
        else:
            memory["init_hidden"] = self.init_from_image(memory["image_values"].mean(dim=1))  # (B, H)
        if self.tag_head is not None:
            memory.update(self._tag_memory(batch, memory))
        return EncoderMemory(**memory)

    def _tag_memory(self, batch: dict[str, Tensor], memory: dict[str, Tensor]) -> dict[str, object]:
        """The tag heads' part of the memory, and their embedding added to the decoder's start state."""
        values = torch.cat(
            [memory[k] for k in ("image_values", "joint_values") if k in memory], dim=1
        )  # (B, R + T, H)
        trace = self.joint_encoder.norm(batch[BATCH_JOINTS]) if self.joint_encoder is not None else None
        logits, tag_values, probe = self.tag_head(values, memory["init_hidden"], trace)
        out: dict[str, object] = {
            "tag_logits": logits,  # [(B, n_k)]
            "probe_logits": probe if self.config.tag_probe_loss else None,
            "tag_values": tag_values,  # (B, K, H)
            "tag_keys": self.tag_attention.project_keys(tag_values),  # (B, K, H)
            "init_hidden": memory["init_hidden"] + tag_values.mean(dim=1),
        }
        if self.tag_copy is not None:
            out["tag_words"] = torch.stack(
                [
                    words(lg.float().log_softmax(dim=-1).clamp(min=-LOG_PROB_FLOOR))
                    for lg, words in zip(logits, self.tag_copy["words"], strict=True)
                ],
                dim=1,
            )  # (B, K, V)
        return out

    def probe_answers(self, logits: list[Tensor], raw_trace: Tensor) -> tuple[list[Tensor], Tensor]:
        """The trace probe's logits per tag key under the heads' action, and where it answers.

        Args:
            logits: The tag heads' logits per key [(B, n_k)] (their action picks the probe).
            raw_trace: (B, T, D) joint trace before standardisation.

        Returns:
            Logits per tag key [(B, n_k)] (zeros for keys it never answers) and (B, K) True where the
            probe answers (its cross-validated accuracy reaches ``config.trace_probe_min_accuracy``).
        """
        keys = list(self.config.tag_classes)
        action = logits[keys.index("action")].argmax(dim=-1)  # (B,)
        probe_logits, accuracy = self.trace_probe(raw_trace.float(), action)  # [(B, n_k)], (B, K_probe)
        answers = accuracy >= self.config.trace_probe_min_accuracy  # (B, K_probe)
        trace = [torch.zeros_like(lg) for lg in logits]
        decides = torch.zeros(len(action), len(keys), dtype=torch.bool, device=action.device)
        for j, key in enumerate(self.trace_probe.keys):
            k = keys.index(key)
            trace[k], decides[:, k] = probe_logits[j].to(logits[k].dtype), answers[:, j]
        return trace, decides

    def decode_step(self, emb: Tensor, hidden: Tensor, memory: EncoderMemory) -> tuple[Tensor, Tensor | None]:
        """One decoder step (eq. 3.4-3.9) from an embedded previous word.

        Args:
            emb: (N, E) embedded (and dropped-out) previous word.
            hidden: (N, H) previous decoder state D_hidden.
            memory: Encoder memory with batch N.

        Returns:
            New state (N, H) and the image attention weights (N, R) (None without images).
        """
        contexts = []
        image_weights = None
        if self.image_attention is not None:
            c_i, image_weights = self.image_attention(
                hidden, memory.image_keys, memory.image_values
            )  # (N, H)
            contexts.append(c_i)
        if self.joint_attention is not None:
            c_j, _ = self.joint_attention(hidden, memory.joint_keys, memory.joint_values)  # (N, H)
            contexts.append(c_j)
        if self.tag_attention is not None:
            c_t, _ = self.tag_attention(hidden, memory.tag_keys, memory.tag_values)  # (N, H)
            contexts.append(c_t)
        if self.fusion is not None:
            context, _ = self.fusion(torch.stack(contexts, dim=1))  # (N, M, H) -> (N, H)
        else:
            context = contexts[0]
        return self.cell(torch.cat([emb, context], dim=-1), hidden), image_weights  # (N, H)

    def logits(self, hidden: Tensor, memory: EncoderMemory) -> Tensor:
        """Output layer: (N, H) or (N, L, H) decoder states -> (N, V) or (N, L, V) logits.

        With ``tag_copy`` the gated word logits of the heads' answers are added:
        ``sum_k sigmoid(W_g D_hidden)_k W_k log p_k``.
        """
        logits = self.out(self.dropout(hidden))
        if memory.tag_words is None:
            return logits
        gate = torch.sigmoid(self.tag_copy["gate"](hidden))  # (N, K) or (N, L, K)
        if hidden.dim() == 2:
            return logits + torch.einsum("nk,nkv->nv", gate, memory.tag_words)
        return logits + torch.einsum("nlk,nkv->nlv", gate, memory.tag_words)

    def teacher_forced_logits(self, inputs: Tensor, memory: EncoderMemory) -> Tensor:
        """Run the decoder over given input tokens (teacher forcing).

        Args:
            inputs: (B, L) tokens starting with ``<sos>``.
            memory: Encoder memory with batch B.

        Returns:
            (B, L, V) logits of the next token at each position.
        """
        emb = self.dropout(self.embedding(inputs))  # (B, L, E)
        hidden = memory.init_hidden
        states = []
        for t in range(inputs.shape[1]):
            hidden, _ = self.decode_step(emb[:, t], hidden, memory)
            states.append(hidden)
        return self.logits(torch.stack(states, dim=1), memory)  # (B, L, H) -> (B, L, V)
