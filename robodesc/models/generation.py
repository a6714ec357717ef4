"""Decoding shared by every robodesc model: greedy and beam search, sentences, the stochastic forward pass.

``CaptionGeneration`` is a mixin of ``RobodescModel``. A model supplies its encoder and one step
(meshed-memory-transformer's ``CaptioningModel.step`` idea), and every strategy here runs on them::

    memory = encode_for_decoding(batch, off)        encoded once; repeat_interleave(k) for k beams
    state = initial_state(memory)                   (B, ...) decoder state before the first token
    step(tokens, state, memory) -> (log_probs (N, V), new state, image attention (N, R) | None)
    teacher_forced_logits(batch, inputs) -> (B, L, V)   every layer as in training (stochastic forward)

``decoding_options()`` names the optional parts of a model's decoding (none by default); each is switched
off for one call by naming it in ``off``, so what it adds can be measured on the same weights.
"""

from __future__ import annotations

import abc
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import Tensor

from robodesc.data.vocab import PAD_ID, SOS_ID
from robodesc.models.decoding import DecodeStrategy, GenerationOutput, beam_search, decode_args, greedy_search


@dataclass
class StochasticForwardOutput:
    """Result of ``RobodescModel.stochastic_forward`` (thesis §4.6, Fig. 4.7).

    Attributes:
        tokens: (B, L) the scored sentence, as in ``GenerationOutput.tokens``.
        mask: (B, L) True at words and at the final ``<eos>``, False at padding.
        mean_prob: (B, L) mean over passes of the probability given to each token.
        var_prob: (B, L) variance over passes (population variance, so 0 for one pass) of that probability.
        sentences: The decoded sentences, if the model holds a vocabulary.
    """

    tokens: Tensor
    mask: Tensor
    mean_prob: Tensor
    var_prob: Tensor
    sentences: list[str] | None = None


class CaptionGeneration:
    """Decoding methods of ``RobodescModel``, driven by the hooks a model implements (module docstring)."""

    # Rows per forward of the stochastic forward pass (bounds its memory).
    stochastic_rows: ClassVar[int] = 1024
    # Whether ``step`` takes a beam search's ``StepRows`` as a fourth argument.
    steps_on_live_rows: ClassVar[bool] = False

    @abc.abstractmethod
    def teacher_forced_logits(self, batch: dict[str, Tensor], inputs: Tensor) -> Tensor:
        """(B, L, V) next-token logits of the inputs ``<sos> w1 ...`` (B, L), every layer as in training."""

    @abc.abstractmethod
    def encode_for_decoding(self, batch: dict[str, Tensor], off: frozenset[str]) -> Any:
        """Encode ``batch`` once for decoding; the result has ``repeat_interleave(k)`` (for beams).

        Args:
            batch: Holds ``config.input_keys``.
            off: Names of ``decoding_options()`` to leave out.
        """

    @abc.abstractmethod
    def initial_state(self, memory: Any) -> Tensor:
        """(B, ...) decoder state before the first token, rows as in ``memory``."""

    @abc.abstractmethod
    def step(self, tokens: Tensor, state: Tensor, memory: Any) -> tuple[Tensor, Tensor, Tensor | None]:
        """One decoding step shared by every strategy (``robodesc.models.decoding.StepFn``).

        Args:
            tokens: (N,) previous token ids.
            state: (N, ...) decoder state.
            memory: Encoder memory with batch N.

        Returns:
            Log-probabilities of the next token (N, V) with ``<pad>`` and ``<sos>`` excluded, the new state
            and the image attention weights (N, R), or None.
        """

    def decoding_options(self) -> dict[str, str]:
        """The optional parts of this model's decoding, ``{name: what it does}`` (none by default).

        Each is on unless named in the ``off`` argument of ``generate_ids`` or ``predict_tags``: what it adds
        can be measured on the same weights.
        """
        return {}

    def finish_sentences(
        self, sentences: list[str], batch: dict[str, Tensor], memory: Any = None
    ) -> list[str]:
        """The decoded sentences as the model gives them out.

        Unchanged by default; a model that writes open value slots fills them here. ``memory``: the batch as
        ``encode_for_decoding`` gave it (``GenerationOutput.memory``), not encoded again when given.
        """
        return sentences

    def decoding_report(self, off: Collection[str] = ()) -> dict[str, Any]:
        """What each decoding option that is on decides, for ``results.json`` ({} by default)."""
        return {}

    def check_off(self, off: Collection[str]) -> frozenset[str]:
        """``off`` as a set, checked against ``decoding_options()``.

        Raises:
            ValueError: Naming the unknown options and the model's own.
        """
        unknown = sorted(set(off) - set(self.decoding_options()))
        if unknown:
            raise ValueError(
                f"{self.config.label} has no decoding option {unknown}; "
                f"its options: {sorted(self.decoding_options()) or 'none'}."
            )
        return frozenset(off)

    @property
    def longest_caption(self) -> int | None:
        """The longest ``max_len`` the decoder can produce (a positional table's size), or None."""
        return None

    # ------------------------------------------------------------------------------------------ decoding
    @torch.no_grad()
    def generate_ids(
        self,
        batch: dict[str, Tensor],
        max_len: int | None = None,
        strategy: DecodeStrategy | str = DecodeStrategy.GREEDY,
        beam_size: int | None = None,
        return_attention: bool = False,
        off: Collection[str] = (),
    ) -> GenerationOutput:
        """Decode token ids.

        Args:
            batch: Must hold ``config.input_keys``.
            max_len: Caption length *including* ``<sos>`` and ``<eos>`` (default ``config.max_len``), so at
                most ``max_len - 1`` tokens are generated.
            strategy: "greedy" or "beam" (both use ``step``).
            beam_size: Beam width (default ``config.beam_size``); ignored by greedy.
            return_attention: Also return the per-step image attention weights (if the model has them).
            off: Names of ``decoding_options()`` to leave out.

        Returns:
            The generated tokens, their scores and optionally the attention weights.

        Raises:
            ValueError: On an unknown strategy, option or bad ``max_len``/``beam_size``.
        """
        strategy, max_len, beam_size = decode_args(
            strategy, max_len, beam_size, self.config, longest=self.longest_caption
        )
        off = self.check_off(off)
        check_batch_keys(batch, self.config.input_keys, self.config.label)
        memory = self.encode_for_decoding(batch, off)
        with torch.inference_mode():  # less work per op (no version counters); the results are copied out
            out = self._search(memory, strategy, max_len - 1, beam_size, return_attention)
        attention = None if out.image_attention is None else out.image_attention.clone()
        return GenerationOutput(out.tokens.clone(), out.scores.clone(), attention, memory)

    def _search(
        self, memory: Any, strategy: DecodeStrategy, n_steps: int, beam_size: int, keep_attention: bool
    ) -> GenerationOutput:
        """Greedy or beam search from the encoded batch (``generate_ids``)."""
        state = self.initial_state(memory)
        B, device = state.shape[0], state.device
        if strategy == DecodeStrategy.GREEDY:
            step = lambda tokens, s: self.step(tokens, s, memory)  # noqa: E731
            return greedy_search(step, state, B, n_steps, device, keep_attention)
        beams = memory.repeat_interleave(beam_size)  # encoded once, shared by the beams: example-major
        return beam_search(
            lambda tokens, s, *rows: self.step(tokens, s, beams, *rows),
            state.repeat_interleave(beam_size, dim=0),
            reorder=lambda s, index: s.index_select(0, index),
            batch_size=B,
            beam_size=beam_size,
            n_steps=n_steps,
            device=device,
            keep_attention=keep_attention,
            live_rows=self.steps_on_live_rows,
        )

    @torch.no_grad()
    def generate(
        self,
        batch: dict[str, Tensor],
        max_len: int | None = None,
        strategy: DecodeStrategy | str = DecodeStrategy.GREEDY,
        beam_size: int | None = None,
        return_attention: bool = False,
        off: Collection[str] = (),
    ) -> list[str] | tuple[list[str], list[Tensor | None]]:
        """Generate one sentence per example, decoded with the model's vocabulary.

        Args:
            batch: Must hold ``config.input_keys``.
            max_len: Caption length including ``<sos>``/``<eos>`` (default ``config.max_len``).
            strategy: "greedy" or "beam".
            beam_size: Beam width for "beam" (default ``config.beam_size``).
            return_attention: Also return, per example, the image attention weights (n_words + 1, R) of
                every generated word and the ``<eos>`` (None for a model without them).
            off: Names of ``decoding_options()`` to leave out.

        Returns:
            The sentences, or (sentences, attentions) when ``return_attention``.

        Raises:
            RuntimeError: If the model holds no vocabulary (use ``generate_ids`` then).
        """
        if self.vocab is None:
            raise RuntimeError(
                f"{type(self).__name__}.generate needs a vocabulary: pass `vocab=` or use generate_ids()."
            )
        out = self.generate_ids(batch, max_len, strategy, beam_size, return_attention, off)
        sentences = self.finish_sentences(self.vocab.decode_batch(out.tokens.tolist()), batch, out.memory)
        if not return_attention:
            return sentences
        if out.image_attention is None:
            return sentences, [None] * len(sentences)
        lengths = (out.tokens != PAD_ID).sum(dim=1).tolist()
        return sentences, [out.image_attention[i, :n] for i, n in enumerate(lengths)]

    @torch.no_grad()
    def stochastic_forward(
        self,
        batch: dict[str, Tensor],
        n_passes: int = 500,
        tokens: Tensor | None = None,
        max_rows: int | None = None,
    ) -> StochasticForwardOutput:
        """Per-word confidence by MC dropout (thesis §4.6, Fig. 4.7).

        The sentence is decoded once deterministically (greedy, dropout off) unless ``tokens`` is given;
        then the whole network is run ``n_passes`` times with only dropout active, teacher-forced on that
        sentence, and the probability given to each of its tokens is collected. Passes are batched: every
        example is repeated along the batch, ``max_rows`` rows per forward.

        Args:
            batch: Must hold ``config.input_keys``.
            n_passes: Number of stochastic passes (thesis 500).
            tokens: (B, L) sentence to score, formatted like ``GenerationOutput.tokens`` (no ``<sos>``).
            max_rows: Upper bound on rows per forward pass, to cap memory (default ``stochastic_rows``).

        Returns:
            Per-token mean and variance of the probability over the passes.

        Raises:
            ValueError: If ``n_passes`` or ``max_rows`` < 1.
        """
        max_rows = self.stochastic_rows if max_rows is None else max_rows
        if n_passes < 1 or max_rows < 1:
            raise ValueError(f"`n_passes` and `max_rows` must be >= 1. Got {n_passes} and {max_rows}.")
        was_training = self.training
        self.eval()
        try:
            if tokens is None:
                tokens = self.generate_ids(batch, strategy=DecodeStrategy.GREEDY).tokens  # (B, L)
            B, L = tokens.shape
            inputs = torch.cat([tokens.new_full((B, 1), SOS_ID), tokens[:, :-1]], dim=1)  # (B, L)
            probs = torch.empty(B * n_passes, L, device=tokens.device)
            rows = torch.arange(B, device=tokens.device).repeat_interleave(n_passes)  # (B * n_passes,)
            with self.mc_dropout(), torch.inference_mode():  # ``probs`` is made outside: a plain tensor
                for start in range(0, rows.numel(), max_rows):
                    idx = rows[start : start + max_rows]
                    sub = {k: batch[k].index_select(0, idx) for k in self.config.input_keys}
                    logits = self.teacher_forced_logits(sub, inputs[idx]).float()  # (n, L, V)
                    p = logits.softmax(dim=-1).gather(-1, tokens[idx][..., None]).squeeze(-1)  # (n, L)
                    probs[start : start + idx.numel()] = p
        finally:
            self.train(was_training)
        mask = tokens != PAD_ID
        probs = probs.view(B, n_passes, L).masked_fill(~mask[:, None], 0.0)  # (B, P, L)
        return StochasticForwardOutput(
            tokens=tokens,
            mask=mask,
            mean_prob=probs.mean(dim=1),
            var_prob=probs.var(dim=1, correction=0),
            sentences=self.vocab.decode_batch(tokens.tolist()) if self.vocab is not None else None,
        )

    # ----------------------------------------------------------------------------------------- optimizer


def check_batch_keys(batch: dict[str, Tensor], keys: tuple[str, ...], who: str) -> None:
    """Raise a KeyError naming every key of ``keys`` that ``batch`` lacks.

    Args:
        batch: The batch dict.
        keys: Required keys.
        who: Description of the consumer, for the message.
    """
    missing = [k for k in keys if k not in batch]
    if missing:
        raise KeyError(f"{who} needs batch keys {missing}; the batch has {sorted(batch)}.")
