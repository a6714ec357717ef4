"""Greedy and beam decoding shared by every captioning model, driven by the model's single ``step``.

A model exposes one step function (meshed-memory-transformer's ``CaptioningModel.step`` idea)::

    step(tokens: (N,) previous ids, state) -> (log_probs (N, V), new_state, attention (N, R) | None)

where ``state`` is whatever the model carries between steps (a GRU hidden state for the captioner, cached
keys for a transformer). Beam search also needs ``reorder(state, index)`` that picks rows ``index`` (N,)
of the state. Encoder outputs that are the same for every beam of one example (e.g. projected attention
keys) live in the step's closure, repeated once per beam, and never need reordering. A step that takes a
third argument (``live_rows=True``) gets the ``StepRows`` of each step: which rows can still change the
result and which of them share a state, so that it may skip work for the others (the captioner's
attention does).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import torch
from torch import Tensor

from robodesc.data.vocab import EOS_ID, PAD_ID, SOS_ID

StepFn = Callable[[Tensor, Any], tuple[Tensor, Any, Tensor | None]]
ReorderFn = Callable[[Any, Tensor], Any]


class DecodeStrategy(StrEnum):
    """Decoding strategies of every model's ``generate``; all share the model's ``step``."""

    GREEDY = "greedy"
    BEAM = "beam"


def decode_args(
    strategy: DecodeStrategy | str,
    max_len: int | None,
    beam_size: int | None,
    config: Any,
    longest: int | None = None,
) -> tuple[DecodeStrategy, int, int]:
    """Validate the arguments of a ``generate_ids`` call and fill in the config's defaults.

    Args:
        strategy: "greedy" or "beam".
        max_len: Caption length including ``<sos>``/``<eos>``; None: ``config.max_len``.
        beam_size: Beam width; None: ``config.beam_size``. Checked only for beam search.
        config: The model config (``max_len``, ``beam_size``).
        longest: Upper bound on ``max_len`` (a transformer's positional table), if any.

    Returns:
        (strategy, max_len, beam_size).

    Raises:
        ValueError: Naming the bad argument and its value.
    """
    try:
        strategy = DecodeStrategy(strategy)
    except ValueError:
        raise ValueError(
            f"`strategy` must be one of {[s.value for s in DecodeStrategy]}. Got {strategy!r}."
        ) from None
    max_len = config.max_len if max_len is None else max_len
    if max_len < 2 or (longest is not None and max_len > longest):
        bound = f"in [2, {longest}]" if longest is not None else ">= 2"
        raise ValueError(f"`max_len` must be {bound}. Got {max_len}.")
    beam_size = config.beam_size if beam_size is None else beam_size
    if strategy == DecodeStrategy.BEAM and beam_size < 1:
        raise ValueError(f"`beam_size` must be >= 1. Got {beam_size}.")
    return strategy, max_len, beam_size


@dataclass
class StepRows:
    """The rows of one beam step whose output can change the result, and which of them share a state.

    A finished beam, a beam at -inf and every beam of a decided example (its best beam has finished
    strictly ahead of all the others, so no later step can change its winner) may get any finite output;
    rows extended from the same parent hold the same state, so what depends on the state alone can be
    computed once per parent (at the rows of ``runs``) and copied to ``dups``.

    Attributes:
        runs: (start, stop) ranges of the rows that matter, one row per distinct parent.
        dups: The other rows that matter.
        dup_src: For each of ``dups``, a row of ``runs`` with its parent.
        decided: (B,) the examples decided so far.
        buffers: Scratch tensors a step keeps for the whole search (``buffer``).
    """

    runs: list[tuple[int, int]]
    dups: list[int]
    dup_src: list[int]
    decided: Tensor
    buffers: dict = field(default_factory=dict)

    def buffer(self, key: object, like: Tensor) -> Tensor:
        """A tensor shaped as ``like`` kept under ``key`` for the whole search (zeros when made)."""
        if key not in self.buffers:
            self.buffers[key] = torch.zeros_like(like)
        return self.buffers[key]

    @classmethod
    def start(cls, beam_scores: Tensor) -> StepRows:
        """The first step's, from the beams' scores (B, K): beam 0 of every example."""
        keep = beam_scores.isfinite().view(-1)
        parents = torch.arange(len(keep), device=keep.device)
        return cls.of(parents, keep, torch.zeros_like(keep[: len(beam_scores)]), {})

    def after(self, parents: Tensor, beam_scores: Tensor, finished: Tensor) -> StepRows:
        """The next step's, from each row's parent row (N,) and the beams' scores and ends (B, K)."""
        decided = self.decided | _decided(beam_scores, finished)
        dead = finished | beam_scores.isneginf() | decided[:, None]
        return StepRows.of(parents, ~dead.view(-1), decided, self.buffers)

    @classmethod
    def of(cls, parents: Tensor, keep: Tensor, decided: Tensor, buffers: dict) -> StepRows:
        """From each row's parent row (N,) and whether it matters (N,) bool (a Python loop: N is small)."""
        first: dict[int, int] = {}  # parent -> its lowest row that matters
        dups, src = [], []
        for row, (parent, alive) in enumerate(zip(parents.tolist(), keep.tolist(), strict=True)):
            if alive and parent in first:
                dups.append(row)
                src.append(first[parent])
            elif alive:
                first[parent] = row
        runs: list[tuple[int, int]] = []
        for row in sorted(first.values()):
            if runs and runs[-1][1] == row:
                runs[-1] = (runs[-1][0], row + 1)
            else:
                runs.append((row, row + 1))
        return cls(runs, dups, src, decided, buffers)


def _decided(beam_scores: Tensor, finished: Tensor) -> Tensor:
    """(B,) examples whose best beam has finished with a score above every other beam's."""
    top = beam_scores.topk(min(2, beam_scores.shape[1]), dim=1).values  # (B, <=2)
    lead = finished.gather(1, beam_scores.argmax(dim=1, keepdim=True)).squeeze(1)
    return lead if top.shape[1] == 1 else lead & (top[:, 0] > top[:, 1])


@dataclass
class GenerationOutput:
    """Result of decoding.

    Attributes:
        tokens: (B, L) generated ids without ``<sos>``: words, then ``<eos>`` (absent if the step limit was
            reached first), then ``<pad>``.
        scores: (B,) summed log-probabilities of the returned tokens (``<eos>`` included).
        image_attention: (B, L, R) attention weights of the step that produced each token (zeros after
            ``<eos>``), when requested and the model provides them; else None.
        memory: What the model encoded the batch into (one row per example), for a caller that reads more
            from it (a grounded captioner's role heads), or None.
    """

    tokens: Tensor
    scores: Tensor
    image_attention: Tensor | None = None
    memory: Any = None


def greedy_search(
    step: StepFn,
    state: Any,
    batch_size: int,
    n_steps: int,
    device: torch.device,
    keep_attention: bool = False,
) -> GenerationOutput:
    """Pick the most likely token at every step.

    Args:
        step: The model's step function.
        state: Initial decoder state for ``batch_size`` rows.
        batch_size: B.
        n_steps: Maximum number of generated tokens (``<eos>`` included).
        device: Device of the decoder.
        keep_attention: Collect the attention weights ``step`` returns.

    Returns:
        The decoded tokens, their scores and optionally the attention weights.
    """
    B = batch_size
    tokens = torch.full((B,), SOS_ID, dtype=torch.long, device=device)
    finished = torch.zeros(B, dtype=torch.bool, device=device)
    scores = torch.zeros(B, device=device)
    out, attention = [], []
    for _ in range(n_steps):
        log_probs, state, weights = step(tokens, state)  # (B, V)
        best, tokens = log_probs.max(dim=-1)  # (B,)
        tokens = tokens.masked_fill(finished, PAD_ID)
        scores += best.masked_fill(finished, 0.0)
        out.append(tokens)
        if keep_attention and weights is not None:
            attention.append(weights.masked_fill(finished[:, None], 0.0))
        finished |= tokens == EOS_ID
        if bool(finished.all()):
            break
    return GenerationOutput(
        tokens=torch.stack(out, dim=1),  # (B, L)
        scores=scores,
        image_attention=torch.stack(attention, dim=1) if attention else None,  # (B, L, R)
    )


def beam_search(
    step: StepFn,
    state: Any,
    reorder: ReorderFn,
    batch_size: int,
    beam_size: int,
    n_steps: int,
    device: torch.device,
    keep_attention: bool = False,
    live_rows: bool = False,
) -> GenerationOutput:
    """Beam search batched over B x K rows, ranking by summed log-probabilities (no length normalisation).

    Rows are example-major: row ``b * K + k`` is beam k of example b, so ``state`` (and whatever ``step``
    closes over) must have been repeated with ``repeat_interleave(K, dim=0)``. A finished beam is extended
    only by ``<pad>`` at no cost, so it competes with live beams at its final score.

    Args:
        step: The model's step function.
        state: Initial decoder state for ``B * K`` rows.
        reorder: ``reorder(state, index)`` returns the rows ``index`` (B*K,) of ``state``.
        batch_size: B.
        beam_size: K.
        n_steps: Maximum number of generated tokens (``<eos>`` included).
        device: Device of the decoder.
        keep_attention: Collect the attention weights ``step`` returns.
        live_rows: Call ``step(tokens, state, rows)`` with the ``StepRows`` of each step.

    Returns:
        The best beam of every example.
    """
    B, K = batch_size, beam_size
    tokens = torch.full((B * K,), SOS_ID, dtype=torch.long, device=device)
    # Only beam 0 is live at the start, otherwise K copies of the same beam would fill the top K.
    beam_scores = torch.full((B, K), float("-inf"), device=device)
    beam_scores[:, 0] = 0.0
    finished = torch.zeros(B, K, dtype=torch.bool, device=device)
    history = torch.zeros(B, K, 0, dtype=torch.long, device=device)
    attention = None
    row_offset = (torch.arange(B, device=device) * K)[:, None]  # (B, 1)
    pad_only = None
    rows = StepRows.start(beam_scores) if live_rows else None
    for _ in range(n_steps):
        log_probs, state, weights = step(tokens, state, *([rows] if live_rows else []))  # (B*K, V)
        V = log_probs.shape[-1]
        if pad_only is None:
            pad_only = torch.full((V,), float("-inf"), device=device)
            pad_only[PAD_ID] = 0.0
        log_probs = torch.where(finished[..., None], pad_only, log_probs.view(B, K, V))  # (B, K, V)
        candidates = (beam_scores[..., None] + log_probs).view(B, K * V)  # (B, K*V)
        beam_scores, flat = candidates.topk(K, dim=-1)  # (B, K)
        source = torch.div(flat, V, rounding_mode="floor")  # (B, K): the beam each candidate extends
        tokens = flat % V  # (B, K)
        history = torch.cat([_pick(history, source), tokens[..., None]], dim=-1)  # (B, K, t)
        if keep_attention and weights is not None:
            weights = _pick(weights.view(B, K, -1), source)  # (B, K, R)
            weights = weights.masked_fill(_pick(finished, source)[..., None], 0.0)
            attention = (
                weights[:, :, None]
                if attention is None
                else torch.cat([_pick(attention, source), weights[:, :, None]], 2)
            )
        finished = _pick(finished, source) | (tokens == EOS_ID)
        parents = (row_offset + source).view(B * K)
        state = reorder(state, parents)
        tokens = tokens.view(B * K)
        rows = rows.after(parents, beam_scores, finished) if live_rows else None
        # Scores only fall as beams grow: once the best finished beam scores at least as well as every live
        # one, no later step can change the winner, so stopping here gives the identical result.
        best_finished = beam_scores.masked_fill(~finished, float("-inf")).max(dim=1).values  # (B,)
        best_live = beam_scores.masked_fill(finished, float("-inf")).max(dim=1).values  # (B,)
        if bool((best_finished >= best_live).all()):
            break
    best = beam_scores.argmax(dim=1)  # (B,)
    example = torch.arange(B, device=device)
    return GenerationOutput(
        tokens=history[example, best],  # (B, L)
        scores=beam_scores[example, best],
        image_attention=attention[example, best] if attention is not None else None,  # (B, L, R)
    )


def _pick(x: Tensor, source: Tensor) -> Tensor:
    """Select beams along dim 1: x (B, K, ...) and source (B, K) -> (B, K, ...)."""
    index = source.view(*source.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:])
    return x.gather(1, index)
