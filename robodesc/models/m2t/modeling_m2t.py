"""Meshed-Memory Transformer baseline (Cornia et al., CVPR 2020) on ``F.scaled_dot_product_attention``.

Re-implemented from the paper ("Meshed-Memory Transformer for Image Captioning") and the structure of its
reference code (aimagelab/meshed-memory-transformer, BSD-3); no code is copied.

Data flow (B batch, R regions, T joint steps, N = R (+ T) encoder tokens, D width, h heads, d = D / h,
M memory slots, n layers, L tokens, V vocabulary)::

    regions (B, R, F) [+ joints (B, T, 14) --Linear--> (B, T, F), "both"] -> tokens (B, N, F)
    --Linear+ReLU+Dropout+LayerNorm--> X_0 (B, N, D)
    encoder layer i: X_i = FFN(LN(X + MemAttn(X)))  keys/values = [X W_k; sqrt(d) M_k], [X W_v; sqrt(M) M_v]
    -> levels X_1..X_n, each (B, N, D); padded regions (all-zero features) are masked out as keys

    decoder layer j, on words Y (B, L, D) = embedding + sinusoidal position:
        S   = LN(Y + SelfAttn(Y))                       causal
        C_i = LN(S + CrossAttn(S, X_i))                 one cross-attention shared by the n levels
        a_i = sigmoid(W_i [S; C_i] + b_i)               (B, L, D) gate per level ("meshed" connectivity)
        Y'  = FFN(sum_i a_i * C_i / sqrt(n))
    logits = Y_n W_out                                 (B, L, V), no bias

The cross-attention keys and values of every (decoder layer, encoder level) pair depend only on the
encoder, so ``M2T.encode`` projects them once per sequence (``M2TMemory``), and decoding is incremental:
the state carries each decoder layer's self-attention keys and values of the tokens so far, so a step
costs one position, not the whole prefix (the reference code re-projects the encoder K/V every step).
Greedy and beam search are ``RobodescModel``'s, driven by ``M2TModel.step``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from robodesc.constants import BATCH_JOINTS, BATCH_REGIONS, BATCH_TOKENS
from robodesc.data.vocab import PAD_ID, SOS_ID, Vocabulary
from robodesc.models.base import RobodescModel
from robodesc.models.generation import check_batch_keys
from robodesc.models.m2t.configuration_m2t import M2TConfig
from robodesc.models.normalize import JointNormalizer


# ----------------------------------------------------------------------------------------------- blocks
class MultiHeadAttention(nn.Module):
    """Multi-head scaled dot-product attention, optionally with learned memory slots (M2T eq. 2).

    With ``n_memory > 0`` the projected keys and values are extended by ``M`` learned slots, scaled by
    ``sqrt(d)`` and ``sqrt(M)`` (initialised N(0, 1/d) and N(0, 1/M) in std, as the paper's code does); a
    padding mask covers only the real keys, the slots are always attended.

    Args:
        d_model: D.
        n_heads: h.
        n_memory: M memory slots (0: plain attention).
    """

    def __init__(self, d_model: int, n_heads: int, n_memory: int = 0) -> None:
        super().__init__()
        self.n_heads, self.d_head, self.n_memory = n_heads, d_model // n_heads, n_memory
        self.q_proj = nn.Linear(d_model, d_model)
        self.k_proj = nn.Linear(d_model, d_model)
        self.v_proj = nn.Linear(d_model, d_model)
        self.out_proj = nn.Linear(d_model, d_model)
        for lin in (self.q_proj, self.k_proj, self.v_proj, self.out_proj):
            nn.init.xavier_uniform_(lin.weight)
            nn.init.zeros_(lin.bias)
        if n_memory:
            self.memory_keys = nn.Parameter(torch.randn(1, n_memory, d_model) / self.d_head)
            self.memory_values = nn.Parameter(torch.randn(1, n_memory, d_model) / n_memory)

    def heads(self, x: Tensor) -> Tensor:
        """(B, N, D) -> (B, h, N, d)."""
        return x.unflatten(-1, (self.n_heads, self.d_head)).transpose(1, 2)

    def query(self, x: Tensor) -> Tensor:
        """Projected queries (B, h, L, d)."""
        return self.heads(self.q_proj(x))

    def keys_values(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Projected keys and values (B, h, N (+ M), d), memory slots appended after the real keys."""
        k, v = self.k_proj(x), self.v_proj(x)  # (B, N, D)
        if self.n_memory:
            B = x.shape[0]
            k = torch.cat([k, math.sqrt(self.d_head) * self.memory_keys.expand(B, -1, -1)], 1)  # (B, N+M, D)
            v = torch.cat([v, math.sqrt(self.n_memory) * self.memory_values.expand(B, -1, -1)], 1)
        return self.heads(k), self.heads(v)

    def attend(self, q: Tensor, k: Tensor, v: Tensor, mask: Tensor | None, is_causal: bool = False) -> Tensor:
        """Attention output (B, L, D) from projected q (B, h, L, d), k and v (B, h, S, d).

        ``mask`` (B, 1, 1, S) is boolean, True = attend (memory columns included).
        """
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, is_causal=is_causal)  # (B, h, L, d)
        return self.out_proj(out.transpose(1, 2).flatten(2))  # (B, L, D)


class FeedForward(nn.Module):
    """Position-wise FFN with residual and post-LayerNorm: ``LN(x + drop(W2 drop(relu(W1 x))))``."""

    def __init__(self, d_model: int, d_ff: int, dropout: float) -> None:
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(d_model, d_ff), nn.Linear(d_ff, d_model)
        self.dropout = nn.Dropout(dropout)
        self.norm = nn.LayerNorm(d_model)

    def forward(self, x: Tensor) -> Tensor:
        """(..., D) -> (..., D)."""
        return self.norm(x + self.dropout(self.fc2(self.dropout(F.relu(self.fc1(x))))))


class MemoryEncoderLayer(nn.Module):
    """Memory-augmented self-attention then FFN, both with residual and post-LayerNorm."""

    def __init__(self, config: M2TConfig) -> None:
        super().__init__()
        self.attention = MultiHeadAttention(config.d_model, config.n_heads, config.n_memory)
        self.dropout = nn.Dropout(config.dropout)
        self.norm = nn.LayerNorm(config.d_model)
        self.ff = FeedForward(config.d_model, config.d_ff, config.dropout)

    def forward(self, x: Tensor, mask: Tensor) -> Tensor:
        """(B, N, D) with key mask (B, 1, 1, N + M) -> (B, N, D)."""
        k, v = self.attention.keys_values(x)
        x = self.norm(x + self.dropout(self.attention.attend(self.attention.query(x), k, v, mask)))
        return self.ff(x)


class MeshedDecoderLayer(nn.Module):
    """Causal self-attention, meshed gated cross-attention over every encoder level, FFN."""

    def __init__(self, config: M2TConfig) -> None:
        super().__init__()
        D = config.d_model
        self.self_attention = MultiHeadAttention(D, config.n_heads)
        self.self_norm = nn.LayerNorm(D)
        self.cross_attention = MultiHeadAttention(D, config.n_heads)  # shared by the encoder levels
        self.cross_norm = nn.LayerNorm(D)
        self.gates = nn.ModuleList(nn.Linear(2 * D, D) for _ in range(config.n_layers))
        self.dropout = nn.Dropout(config.dropout)
        self.ff = FeedForward(D, config.d_ff, config.dropout)

    def forward(
        self, y: Tensor, cross_k: Tensor, cross_v: Tensor, mask: Tensor, cache: Tensor | None
    ) -> tuple[Tensor, Tensor]:
        """One layer over the words ``y``.

        Args:
            y: (B, L, D) word states; with ``cache`` only the new position (L = 1).
            cross_k: (B, n, h, N, d) cross-attention keys of each encoder level (projected once).
            cross_v: (B, n, h, N, d) values.
            mask: (B, 1, 1, N) encoder key mask, True = attend.
            cache: (B, 2, h, t, d) self-attention keys and values of the t earlier positions, or None
                (teacher forcing over the whole sequence, causal mask).

        Returns:
            New states (B, L, D) and the self-attention keys/values of all positions (B, 2, h, t + L, d).
        """
        sa = self.self_attention
        q, (k, v) = sa.query(y), (sa.heads(sa.k_proj(y)), sa.heads(sa.v_proj(y)))  # (B, h, L, d)
        if cache is not None:
            k, v = torch.cat([cache[:, 0], k], 2), torch.cat([cache[:, 1], v], 2)  # (B, h, t+L, d)
        y = self.self_norm(y + self.dropout(sa.attend(q, k, v, None, is_causal=cache is None)))
        q = self.cross_attention.query(y)  # (B, h, L, d), the same for every level
        meshed = 0.0
        for i, gate in enumerate(self.gates):
            c = self.cross_attention.attend(q, cross_k[:, i], cross_v[:, i], mask)  # (B, L, D)
            c = self.cross_norm(y + self.dropout(c))
            meshed = meshed + torch.sigmoid(gate(torch.cat([y, c], -1))) * c  # (B, L, D)
        y = self.ff(meshed / math.sqrt(len(self.gates)))
        return y, torch.stack([k, v], 1)  # (B, L, D), (B, 2, h, t+L, d)


def sinusoid_table(n_positions: int, d_model: int) -> Tensor:
    """Fixed sinusoidal position encodings (Vaswani et al. 2017), (n_positions, D)."""
    pos = torch.arange(n_positions, dtype=torch.float32)[:, None]  # (P, 1)
    div = torch.exp(torch.arange(0, d_model, 2, dtype=torch.float32) * (-math.log(10000.0) / d_model))
    table = torch.zeros(n_positions, d_model)
    table[:, 0::2] = torch.sin(pos * div)
    table[:, 1::2] = torch.cos(pos * div[: d_model // 2])
    return table


@dataclass
class M2TMemory:
    """Encoder output as the decoder reads it, fixed over one caption.

    Attributes:
        keys: (B, n_dec, n_enc, h, N, d) cross-attention keys per decoder layer and encoder level.
        values: (B, n_dec, n_enc, h, N, d) values.
        mask: (B, 1, 1, N) True at real encoder tokens (all-zero regions are padding).
    """

    keys: Tensor
    values: Tensor
    mask: Tensor

    def repeat_interleave(self, repeats: int) -> M2TMemory:
        """Repeat every example ``repeats`` times along the batch (for beams): B -> B * repeats."""
        return M2TMemory(*(t.repeat_interleave(repeats, dim=0) for t in (self.keys, self.values, self.mask)))


class M2T(nn.Module):
    """Memory-augmented encoder and meshed decoder (plain ``nn.Module``)."""

    def __init__(self, config: M2TConfig) -> None:
        super().__init__()
        self.config = config
        D = config.d_model
        # "+ctrl": joints become extra region-like tokens (thesis: linear 14 -> region feature width).
        self.joint_proj = nn.Linear(config.joint_dim, config.feature_dim) if config.uses_joints else None
        self.joint_norm = (
            JointNormalizer(config.n_joint_steps, config.joint_dim) if config.uses_joints else None
        )
        self.in_proj = nn.Linear(config.feature_dim, D)
        self.in_norm = nn.LayerNorm(D)
        self.dropout = nn.Dropout(config.dropout)
        self.encoder = nn.ModuleList(MemoryEncoderLayer(config) for _ in range(config.n_layers))
        self.embedding = nn.Embedding(config.vocab_size, D, padding_idx=PAD_ID)
        self.register_buffer("positions", sinusoid_table(config.max_len, D), persistent=False)
        self.decoder = nn.ModuleList(MeshedDecoderLayer(config) for _ in range(config.n_layers))
        self.out = nn.Linear(D, config.vocab_size, bias=False)

    def encode(self, batch: dict[str, Tensor]) -> M2TMemory:
        """Run the encoder and project every decoder layer's cross-attention keys/values once."""
        cfg = self.config
        regions = batch[BATCH_REGIONS]  # (B, R, F)
        if regions.dim() != 3 or tuple(regions.shape[1:]) != (cfg.n_regions, cfg.feature_dim):
            raise ValueError(
                f"`{BATCH_REGIONS}` must be (B, {cfg.n_regions}, {cfg.feature_dim}). "
                f"Got {tuple(regions.shape)}."
            )
        real = (regions != 0).any(dim=-1)  # (B, R): zero-padded regions are not attended
        tokens = regions
        if self.joint_proj is not None:
            joints = batch[BATCH_JOINTS]  # (B, T, 14)
            if joints.dim() != 3 or tuple(joints.shape[1:]) != (cfg.n_joint_steps, cfg.joint_dim):
                raise ValueError(
                    f"`{BATCH_JOINTS}` must be (B, {cfg.n_joint_steps}, {cfg.joint_dim}). "
                    f"Got {tuple(joints.shape)}."
                )
            tokens = torch.cat([regions, self.joint_proj(self.joint_norm(joints))], dim=1)  # (B, R+T, F)
            real = torch.cat([real, real.new_ones(joints.shape[:2])], dim=1)  # (B, N)
        x = self.in_norm(self.dropout(F.relu(self.in_proj(tokens))))  # (B, N, D)
        B = x.shape[0]
        memory_cols = real.new_ones(B, cfg.n_memory)
        self_mask = torch.cat([real, memory_cols], dim=1)[:, None, None]  # (B, 1, 1, N+M)
        levels = []
        for layer in self.encoder:
            x = layer(x, self_mask)
            levels.append(x)
        keys, values = [], []
        for layer in self.decoder:
            kv = [layer.cross_attention.keys_values(level) for level in levels]  # n x 2 x (B, h, N, d)
            keys.append(torch.stack([k for k, _ in kv], 1))  # (B, n_enc, h, N, d)
            values.append(torch.stack([v for _, v in kv], 1))
        return M2TMemory(torch.stack(keys, 1), torch.stack(values, 1), real[:, None, None])

    def decode(self, tokens: Tensor, memory: M2TMemory, cache: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Logits of the next token at each input position.

        Args:
            tokens: (B, L) inputs starting with ``<sos>``; with ``cache``, the one new token (B, 1).
            memory: Encoder memory with batch B.
            cache: (B, n_dec, 2, h, t, d) self-attention keys/values of the t earlier positions, or None.

        Returns:
            (B, L, V) logits and the updated cache (B, n_dec, 2, h, t + L, d).
        """
        start = 0 if cache is None else cache.shape[4]
        L = tokens.shape[1]
        if start + L > self.positions.shape[0]:
            raise ValueError(f"Decoding position {start + L} exceeds `max_len` ({self.positions.shape[0]}).")
        y = self.embedding(tokens) + self.positions[start : start + L]  # (B, L, D)
        new_cache = []
        for j, layer in enumerate(self.decoder):
            y, kv = layer(
                y, memory.keys[:, j], memory.values[:, j], memory.mask, None if cache is None else cache[:, j]
            )
            new_cache.append(kv)
        return self.out(y), torch.stack(new_cache, 1)  # (B, L, V), (B, n_dec, 2, h, t+L, d)

    def empty_cache(self, batch_size: int, device: torch.device) -> Tensor:
        """Decoder state before the first token: (B, n_dec, 2, h, 0, d)."""
        cfg = self.config
        return torch.zeros(batch_size, cfg.n_layers, 2, cfg.n_heads, 0, cfg.d_head, device=device)


# ---------------------------------------------------------------------------------------------- wrapper
class M2TModel(RobodescModel):
    """Meshed-Memory Transformer wrapper: loss and the incremental decoding step.

    Decoding, the stochastic forward pass and checkpoints are ``RobodescModel``'s, driven by ``step``.

    Args:
        config: The model configuration.
        vocab: Vocabulary for ``generate`` and ``tokenizer.json``; its size must equal ``config.vocab_size``.

    Raises:
        ValueError: If ``vocab`` does not match ``config.vocab_size``.
    """

    config_class = M2TConfig
    name = "m2t"
    stochastic_rows = 256

    def __init__(self, config: M2TConfig, vocab: Vocabulary | None = None) -> None:
        super().__init__(config, vocab)  # checks len(vocab) == config.vocab_size
        self.model = M2T(config)

    def configure_optimizers(
        self, lr: float = 1e-3, weight_decay: float = 0.0, betas: tuple[float, float] = (0.9, 0.98)
    ) -> torch.optim.AdamW:
        """AdamW parameter groups of the base class with the paper's betas (0.9, 0.98)."""
        return super().configure_optimizers(lr=lr, weight_decay=weight_decay, betas=betas)

    def teacher_forced_logits(self, batch: dict[str, Tensor], inputs: Tensor) -> Tensor:
        """(B, L, V) next-token logits of the inputs ``<sos> w1 ...`` (B, L)."""
        return self.model.decode(inputs, self.model.encode(batch))[0]

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Teacher-forced cross entropy (the paper's XE phase), ignoring ``<pad>``.

        Returns:
            The mean token loss and scalars ``loss``, ``token_acc`` and ``n_tokens``.
        """
        check_batch_keys(batch, self.config.train_keys, self.config.label)
        tokens = batch[BATCH_TOKENS]  # (B, L)
        length = int((tokens != PAD_ID).sum(dim=1).max())  # trailing all-pad columns carry no loss
        inputs, targets = tokens[:, : length - 1], tokens[:, 1:length]  # (B, L-1)
        logits = self.teacher_forced_logits(batch, inputs)  # (B, L-1, V)
        return self.caption_loss(logits, targets)

    # ------------------------------------------------------------------------------------ decoding
    @property
    def longest_caption(self) -> int:
        """``config.max_len``: the size of the sinusoidal position table."""
        return self.config.max_len

    def encode_for_decoding(self, batch: dict[str, Tensor], off: frozenset[str]) -> M2TMemory:
        """Encode once and project every decoder layer's cross-attention keys/values (no options)."""
        return self.model.encode(batch)

    def initial_state(self, memory: M2TMemory) -> Tensor:
        """(B, n_dec, 2, h, 0, d): no self-attention keys/values before the first token."""
        return self.model.empty_cache(memory.mask.shape[0], memory.mask.device)

    def step(self, tokens: Tensor, cache: Tensor, memory: M2TMemory) -> tuple[Tensor, Tensor, None]:
        """One incremental decoding step shared by greedy and beam search.

        Args:
            tokens: (N,) previous token ids.
            cache: (N, n_dec, 2, h, t, d) self-attention keys/values of the earlier positions.
            memory: Encoder memory with batch N.

        Returns:
            Log-probabilities (N, V) with ``<pad>``/``<sos>`` excluded, the new cache, and None (no
            per-region attention map: the meshed decoder's attention is multi-head over several levels).
        """
        logits, cache = self.model.decode(tokens[:, None], memory, cache)  # (N, 1, V)
        logits = logits[:, 0].float()
        logits[:, [PAD_ID, SOS_ID]] = float("-inf")
        return logits.log_softmax(dim=-1), cache, None
