"""Building blocks of the thesis captioner: additive attention (eq. 3.4-3.8) and the two encoders (3.2, 3.3).

``Captioner`` (``network.py``) composes them; each is a plain ``nn.Module``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from robodesc.constants import BATCH_IMAGES, BATCH_JOINTS, BATCH_REGIONS
from robodesc.models.backbones import SmallCNN
from robodesc.models.captioner.configuration_captioner import Backbone, CaptionerConfig
from robodesc.models.decoding import StepRows
from robodesc.models.normalize import JointNormalizer

# Elementwise kernels run the last numel % 32 elements of a tensor on a scalar path: rows of a multiple of
# 32 elements give each element the same path whichever rows are picked.
_VECTOR_BLOCK = 32


class AdditiveAttention(nn.Module):
    """Bahdanau attention of a query over a set (eq. 3.4-3.7).

    ``weights = softmax(W_v tanh(q W_q + b_q + K) + b_v)`` with ``K = X W_k + b_k`` precomputed by
    ``project_keys``; the context is ``weights . X``.

    Args:
        hidden: Width of query, keys and values.
    """

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.query_proj = nn.Linear(hidden, hidden)  # W_q, b_q
        self.key_proj = nn.Linear(hidden, hidden)  # W_k, b_k
        self.score = nn.Linear(hidden, 1, bias=False)  # W_v (b_v cancels in the softmax: left out)

    def project_keys(self, values: Tensor) -> Tensor:
        """(B, N, H) values -> (B, N, H) keys; call once per sequence."""
        return self.key_proj(values)

    def forward(
        self, query: Tensor, keys: Tensor, values: Tensor, rows: StepRows | None = None
    ) -> tuple[Tensor, Tensor]:
        """Attend.

        Args:
            query: (B, H) decoder state.
            keys: (B, N, H) output of ``project_keys``.
            values: (B, N, H) the encoded set.
            rows: In a beam search, the rows that matter: the tanh, most of a step's time, is computed only
                there, once per distinct state; every matrix product keeps the whole batch's shape, so those
                rows get the same bits as without ``rows``.

        Returns:
            Context (B, H) and attention weights (B, N).
        """
        q = self.query_proj(query)  # (B, H)
        if rows is None or keys[0].numel() % _VECTOR_BLOCK:
            # tanh in place: the (B, N, H) sum is the largest tensor of a decoding step, made once, not twice
            summed = (q.unsqueeze(1) + keys).tanh_()
        else:
            summed = self._live_sum(q, keys, rows)
        energy = self.score(summed).squeeze(-1)  # (B, N)
        weights = energy.softmax(dim=-1)
        context = torch.bmm(weights.unsqueeze(1), values).squeeze(1)  # (B, H)
        return context, weights

    def _live_sum(self, q: Tensor, keys: Tensor, rows: StepRows) -> Tensor:
        """(B, N, H) tanh(q + K) at the rows that matter; the other rows keep earlier (finite) values."""
        summed = rows.buffer(self, keys)
        for start, stop in rows.runs:
            torch.add(keys[start:stop], q[start:stop].unsqueeze(1), out=summed[start:stop]).tanh_()
        same = torch.equal(q[rows.dups], q[rows.dup_src])
        for dup, src in zip(rows.dups, rows.dup_src, strict=True):
            if same:  # one parent, one state: its sum copied
                summed[dup].copy_(summed[src])
            else:
                torch.add(keys[dup], q[dup], out=summed[dup]).tanh_()
        return summed


class PairMaxPool(nn.MaxPool2d):
    """``nn.MaxPool2d(2)`` that, with no gradient to record, takes the larger of four strided quarters.

    The same values (each 2 x 2 window's largest, NaN included); several times faster on a CPU, where
    ``max_pool2d`` also finds every window's argmax for a backward pass that inference never runs.
    """

    def forward(self, x: Tensor) -> Tensor:
        """(..., H, W) -> (..., H // 2, W // 2)."""
        if torch.is_grad_enabled() and x.requires_grad:
            return super().forward(x)
        x = x[..., : x.shape[-2] // 2 * 2, : x.shape[-1] // 2 * 2]
        return torch.maximum(
            torch.maximum(x[..., 0::2, 0::2], x[..., 0::2, 1::2]),
            torch.maximum(x[..., 1::2, 0::2], x[..., 1::2, 1::2]),
        )


def pair_max_pools(module: nn.Module) -> None:
    """Makes every plain ``nn.MaxPool2d(2)`` under ``module`` (the crop encoders') a ``PairMaxPool``."""
    plain = {
        "kernel_size": 2,
        "stride": 2,
        "padding": 0,
        "dilation": 1,
        "ceil_mode": False,
        "return_indices": False,
    }
    for m in module.modules():
        if type(m) is nn.MaxPool2d and all(getattr(m, k) in (v, (v, v)) for k, v in plain.items()):
            m.__class__ = PairMaxPool


class ContextSelfAttention(nn.Module):
    """Additive self-attention over the set of context vectors ``{C_i, C_j}`` (eq. 3.8).

    Each element is both query and key of itself:
    ``e_n = W_v tanh(c_n W_q + b_q + c_n W_k + b_k) + b_v``, ``C_final = softmax_n(e) . [C_i, C_j]``.
    (W_q and W_k could be merged into one matrix; they are kept separate to match the thesis' equation.)

    Args:
        hidden: Width of the context vectors.
    """

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.query_proj = nn.Linear(hidden, hidden)
        self.key_proj = nn.Linear(hidden, hidden)
        self.score = nn.Linear(hidden, 1, bias=False)  # W_v (b_v cancels in the softmax: left out)

    def forward(self, contexts: Tensor) -> tuple[Tensor, Tensor]:
        """Pool the context set.

        Args:
            contexts: (B, M, H), M = 2 (image context, joint context).

        Returns:
            C_final (B, H) and the weights over the M contexts (B, M).
        """
        energy = self.score(torch.tanh(self.query_proj(contexts) + self.key_proj(contexts))).squeeze(
            -1
        )  # (B, M)
        weights = energy.softmax(dim=-1)
        return torch.bmm(weights.unsqueeze(1), contexts).squeeze(1), weights  # (B, H), (B, M)


class ImageEncoder(nn.Module):
    """Region features -> image embedding I_e = ReLU(I_final W_image + b_image) (eq. 3.2).

    With ``backbone == "cnn"`` it owns a ``SmallCNN`` that first turns raw frames into regions.

    Args:
        config: The captioner config.
    """

    def __init__(self, config: CaptionerConfig) -> None:
        super().__init__()
        self.config = config
        self.cnn = (
            SmallCNN(config.cnn_channels, config.region_grid) if config.backbone == Backbone.CNN else None
        )
        self.proj = nn.Linear(config.feature_dim, config.hidden)
        self.dropout = nn.Dropout(config.dropout)

    def forward(self, batch: dict[str, Tensor]) -> Tensor:
        """Return I_e, (B, R, H), R = start-image regions followed by end-image regions."""
        cfg = self.config
        if self.cnn is not None:
            images = batch[BATCH_IMAGES]  # (B, n_images, 3, S, S)
            expected = (cfg.n_images, 3, cfg.image_size, cfg.image_size)
            if images.dim() != 5 or tuple(images.shape[1:]) != expected:
                raise ValueError(
                    f"`{BATCH_IMAGES}` must be (B, {', '.join(map(str, expected))}). "
                    f"Got {tuple(images.shape)}."
                )
            B = images.shape[0]
            regions = self.cnn(images.flatten(0, 1))  # (B * n_images, grid*grid, C)
            regions = regions.reshape(B, cfg.n_regions, -1)  # (B, R, C)
        else:
            regions = batch[BATCH_REGIONS]  # (B, R, F)
            if regions.dim() != 3 or tuple(regions.shape[1:]) != (cfg.n_regions, cfg.feature_dim):
                raise ValueError(
                    f"`{BATCH_REGIONS}` must be (B, {cfg.n_regions}, {cfg.feature_dim}). "
                    f"Got {tuple(regions.shape)}."
                )
        return self.dropout(F.relu(self.proj(regions)))  # (B, R, H)


class JointEncoder(nn.Module):
    """Joint trace -> (J_e, J_hidden) = GRU(ReLU(J W_joint + b_joint)) (eq. 3.3).

    J is the trace standardised with the training set's statistics (``JointNormalizer``).

    Args:
        config: The captioner config.
    """

    def __init__(self, config: CaptionerConfig) -> None:
        super().__init__()
        self.config = config
        self.norm = JointNormalizer(config.n_joint_steps, config.trace_dim)
        self.proj = nn.Linear(config.trace_dim, config.hidden)
        self.dropout = nn.Dropout(config.dropout)
        self.gru = nn.GRU(config.hidden, config.hidden, batch_first=True)
        n_flat = config.n_joint_steps * config.trace_dim
        self.summary = nn.Linear(n_flat, config.hidden) if config.trace_summary else None

    def forward(self, joints: Tensor) -> tuple[Tensor, Tensor]:
        """Encode (B, T, D) traces into J_e (B, T, H) and J_hidden (B, H)."""
        cfg = self.config
        if joints.dim() != 3 or tuple(joints.shape[1:]) != (cfg.n_joint_steps, cfg.trace_dim):
            raise ValueError(
                f"`{BATCH_JOINTS}` must be (B, {cfg.n_joint_steps}, {cfg.trace_dim}). "
                f"Got {tuple(joints.shape)}."
            )
        z = self.norm(joints)  # (B, T, D)
        x = self.dropout(F.relu(self.proj(z)))  # (B, T, H)
        outputs, last = self.gru(x)  # (B, T, H), (1, B, H)
        last = last.squeeze(0)  # (B, H)
        if cfg.joint_max_pool:
            pooled = outputs.max(dim=1).values  # (B, H)
            outputs = torch.cat([outputs, pooled[:, None]], dim=1)  # (B, T+1, H)
            last = last + pooled
        if self.summary is not None:
            summary = self.dropout(torch.tanh(self.summary(z.flatten(1))))  # (B, H)
            outputs = torch.cat([outputs, summary[:, None]], dim=1)  # (B, T+1 or T+2, H)
            last = last + summary
        return outputs, last  # (B, T(+2), H), (B, H)
