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
        D_hidden = GRUCell([embed(w_{t-1}), C_final], D_hidden)     eq. 3.9, D_hidden_0 = J_hidden
        logits_t = Linear(dropout(D_hidden))                         (B, V)
    image_dropout (ours, training only): all regions of an example zeroed with that probability
    grounded (ours): joints (B, T, 14 + 14 Cartesian); role heads (grounded.py) read [J_hidden, geometry]
        and the held/target crops: role logits per role (B, n_values), realised into the open slots

The key projections ``I_e W_k + b_k`` and ``J_e W_k + b_k`` do not depend on the decoder state, so they are
computed once per sequence (``Captioner.encode``) and reused at every step by training, greedy and beam
decoding alike, instead of once per step and token.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from robodesc.constants import BATCH_GEOMETRY, BATCH_HELD, BATCH_JOINTS, BATCH_TARGET, BATCH_WHITE
from robodesc.data.grounding import GEOMETRY_NAMES
from robodesc.data.vocab import PAD_ID
from robodesc.models.captioner.blocks import (
    AdditiveAttention,
    ContextSelfAttention,
    ImageEncoder,
    JointEncoder,
)
from robodesc.models.captioner.configuration_captioner import CaptionerConfig, Modality
from robodesc.models.captioner.grounded import RoleHeads, relight, white_balance
from robodesc.models.decoding import StepRows


@dataclass
class EncoderMemory:
    """Everything the decoder reads that stays fixed over one caption (encoded once per sequence).

    Attributes:
        init_hidden: (B, H) decoder start state: J_hidden, or a linear map of the mean I_e (image only).
        image_values: (B, R, H) I_e, or None without images.
        image_keys: (B, R, H) I_e W_ki + b_ki, or None.
        joint_values: (B, T, H) J_e, or None without joints.
        joint_keys: (B, T, H) J_e W_kj + b_kj, or None.
    """

    init_hidden: Tensor
    image_values: Tensor | None = None
    image_keys: Tensor | None = None
    joint_values: Tensor | None = None
    joint_keys: Tensor | None = None

    def repeat_interleave(self, repeats: int) -> EncoderMemory:
        """Repeat every example ``repeats`` times along the batch (for beams): B -> B * repeats."""

        def rep(value: Tensor | None) -> Tensor | None:
            return None if value is None else value.repeat_interleave(repeats, dim=0)

        return EncoderMemory(**{name: rep(value) for name, value in vars(self).items()})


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
        n_contexts = int(config.uses_images) + int(config.uses_joints)
        self.fusion = ContextSelfAttention(H) if n_contexts > 1 else None
        geometry_dim = len(GEOMETRY_NAMES) if config.cartesian_trace else 0
        self.roles = (
            RoleHeads(
                H + geometry_dim,
                config.crop_dim,
                crops=config.uses_crops,
                geometry_dim=geometry_dim,
                dropout=config.dropout,
                outcome=config.outcome_roles,
            )
            if config.grounded
            else None
        )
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
        return EncoderMemory(**memory)

    def role_logits(self, batch: dict[str, Tensor], memory: EncoderMemory) -> dict:
        """The role heads' logits ``{role: (B, n_values)}`` from the encoded trace, geometry and crops."""
        trunk = [memory.init_hidden]  # (B, H)
        if self.config.cartesian_trace:
            trunk.append(self.roles.standardise_geometry(batch[BATCH_GEOMETRY]))  # (B, G)
        held = target = None
        if self.config.uses_crops:
            held, target, white = batch[BATCH_HELD], batch[BATCH_TARGET], batch[BATCH_WHITE]
            if self.training and self.config.relight:
                (held, white_h), (target, white) = relight(held, white), relight(target, white)
            else:
                white_h = white
            held, target = white_balance(held, white_h), white_balance(target, white)
        return self.roles(torch.cat(trunk, dim=1), held, target)

    def decode_step(
        self, emb: Tensor, hidden: Tensor, memory: EncoderMemory, rows: StepRows | None = None
    ) -> tuple[Tensor, Tensor | None]:
        """One decoder step (eq. 3.4-3.9) from an embedded previous word.

        Args:
            emb: (N, E) embedded (and dropped-out) previous word.
            hidden: (N, H) previous decoder state D_hidden.
            memory: Encoder memory with batch N.
            rows: In a beam search, the rows that matter (``AdditiveAttention``).

        Returns:
            New state (N, H) and the image attention weights (N, R) (None without images).
        """
        contexts = []
        image_weights = None
        if self.image_attention is not None:
            c_i, image_weights = self.image_attention(
                hidden, memory.image_keys, memory.image_values, rows
            )  # (N, H)
            contexts.append(c_i)
        if self.joint_attention is not None:
            c_j, _ = self.joint_attention(hidden, memory.joint_keys, memory.joint_values, rows)  # (N, H)
            contexts.append(c_j)
        if self.fusion is not None:
            context, _ = self.fusion(torch.stack(contexts, dim=1))  # (N, M, H) -> (N, H)
        else:
            context = contexts[0]
        return self.cell(torch.cat([emb, context], dim=-1), hidden), image_weights  # (N, H)

    def logits(self, hidden: Tensor) -> Tensor:
        """Output layer: (N, H) or (N, L, H) decoder states -> (N, V) or (N, L, V) logits."""
        return self.out(self.dropout(hidden))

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
        return self.logits(torch.stack(states, dim=1))  # (B, L, H) -> (B, L, V)
