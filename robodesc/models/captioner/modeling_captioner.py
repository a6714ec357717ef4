"""``CaptionerModel``: the thesis captioner's wrapper (loss, decoding hooks, fitted statistics, checkpoints).

The network itself is ``network.Captioner`` (data flow in its module docstring); decoding, the stochastic
forward pass and checkpoints are ``RobodescModel``'s, driven by ``step`` below.
"""

from __future__ import annotations

import logging
from collections.abc import Collection, Sequence
from typing import Any

import torch
from torch import Tensor

from dataset_builder.language.lexicon import content_words
from robodesc.constants import BATCH_JOINTS, BATCH_TAGS, BATCH_TOKENS
from robodesc.data.vocab import PAD_ID, SOS_ID, Vocabulary
from robodesc.models.base import RobodescModel
from robodesc.models.captioner.configuration_captioner import CaptionerConfig
from robodesc.models.captioner.network import Captioner, EncoderMemory
from robodesc.models.captioner.tags import encode_tag_targets, predicted_tags, tag_loss
from robodesc.models.captioner.trace_probe import format_probe_report
from robodesc.models.generation import check_batch_keys

logger = logging.getLogger(__name__)

# The decoding option that lets the fitted trace probes decide the keys they answer for.
TRACE_PROBE = "trace_probe"


class CaptionerModel(RobodescModel):
    """Thesis captioner wrapper: loss, decoding step, fitted statistics, tag answers.

    Args:
        config: The model configuration.
        vocab: Vocabulary used by ``generate`` to return sentences and saved as ``tokenizer.json``; optional
            (``generate_ids`` works without it). Its size must equal ``config.vocab_size``.

    Raises:
        ValueError: If ``vocab`` does not match ``config.vocab_size``.
    """

    config_class = CaptionerConfig
    name = "captioner"

    def __init__(self, config: CaptionerConfig, vocab: Vocabulary | None = None) -> None:
        super().__init__(config, vocab)  # checks len(vocab) == config.vocab_size
        self.model = Captioner(config)

    # ---------------------------------------------------------------------------- fitted statistics
    def fit_data_statistics(self, traces: Tensor, tags: Sequence[str]) -> None:
        """Fit the joint standardisation and, with ``config.trace_probe``, the trace probes (no gradient)."""
        super().fit_data_statistics(traces, tags)
        if self.model.trace_probe is not None:
            report = self.model.trace_probe.fit(traces, tags)
            logger.info("Trace probes fitted (5-fold cross-validated): %s", format_probe_report(report))

    # ------------------------------------------------------------------------------------ training
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Teacher-forced cross entropy over the caption tokens, ignoring ``<pad>`` (plus the tag loss).

        Args:
            batch: Must hold ``config.train_keys``; ``BATCH_TOKENS`` is (B, L) ``<sos> ... <eos> <pad>*``.

        Returns:
            The loss and scalars ``loss``, ``token_acc`` (share of target tokens predicted right by argmax)
            and ``n_tokens``. With tag heads the loss is ``caption + tag_loss_weight * tag`` and the
            scalars add ``caption_loss``, ``tag_loss`` and ``tag_acc`` (and ``probe_loss``, ``probe_acc``).
        """
        check_batch_keys(batch, self.config.train_keys, self.config.label)
        tokens = batch[BATCH_TOKENS]  # (B, L)
        # Trim trailing all-pad columns: no loss there, and the decoder loop is the main cost.
        length = int((tokens != PAD_ID).sum(dim=1).max())
        tokens = tokens[:, :length]
        inputs, targets = tokens[:, :-1], tokens[:, 1:]  # (B, L-1)
        memory = self.model.encode(batch)
        logits = self.model.teacher_forced_logits(inputs, memory)  # (B, L-1, V)
        loss, scalars = self.caption_loss(logits, targets)
        if memory.tag_logits is None:
            return loss, scalars
        targets = encode_tag_targets(batch[BATCH_TAGS], self.config.tag_classes, tokens.device)  # (B, K)
        t_loss, t_scalars = tag_loss(memory.tag_logits, targets)
        if memory.probe_logits is not None:
            p_loss, p_scalars = tag_loss(memory.probe_logits, targets)
            t_loss = t_loss + p_loss
            t_scalars = {
                **t_scalars,
                "tag_loss": float(t_loss.detach()),  # heads + probe: the term the weight scales
                "probe_loss": p_scalars["tag_loss"],
                "probe_acc": p_scalars["tag_acc"],
            }
        loss = loss + self.config.tag_loss_weight * t_loss
        return loss, {**scalars, "caption_loss": scalars["loss"], "loss": float(loss.detach()), **t_scalars}

    def teacher_forced_logits(self, batch: dict[str, Tensor], inputs: Tensor) -> Tensor:
        """(B, L, V) next-token logits of the inputs ``<sos> w1 ...`` (B, L)."""
        return self.model.teacher_forced_logits(inputs, self.model.encode(batch))

    # ------------------------------------------------------------------------------------ decoding
    def decoding_options(self) -> dict[str, str]:
        """``trace_probe`` when the model has fitted trace probes (they decide the keys they answer for)."""
        if self.model.trace_probe is None:
            return {}
        return {TRACE_PROBE: "the fitted trace probes decide the tag keys they read off the joint trace"}

    def decoding_report(self, off: Collection[str] = ()) -> dict[str, Any]:
        """``{"trace_probe": {action: {key: cross-validated accuracy}}}`` of the probes that answer."""
        if TRACE_PROBE not in self.decoding_options() or TRACE_PROBE in off:
            return {}
        return {TRACE_PROBE: self.model.trace_probe.answering(self.config.trace_probe_min_accuracy)}

    def encode_for_decoding(self, batch: dict[str, Tensor], off: frozenset[str]) -> EncoderMemory:
        """Encode; unless ``off`` names it, let the trace probes answer and bar the words they rule out."""
        memory = self._encode_with_probes(batch, off)
        memory.banned = self.banned_words(memory)
        return memory

    def _encode_with_probes(self, batch: dict[str, Tensor], off: frozenset[str]) -> EncoderMemory:
        memory = self.model.encode(batch)
        if self.model.trace_probe is not None and TRACE_PROBE not in off:
            memory.trace_logits, memory.probe_decides = self.model.probe_answers(
                memory.tag_logits, batch[BATCH_JOINTS]
            )
        return memory

    def initial_state(self, memory: EncoderMemory) -> Tensor:
        """(B, H) the decoder's start state."""
        return memory.init_hidden

    def step(
        self, tokens: Tensor, hidden: Tensor, memory: EncoderMemory
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """One decoding step shared by every strategy.

        Args:
            tokens: (N,) previous token ids.
            hidden: (N, H) decoder state.
            memory: Encoder memory with batch N.

        Returns:
            Log-probabilities of the next token (N, V), renormalised with ``<pad>``, ``<sos>`` and the
            barred words excluded, the new state (N, H) and the image attention weights (N, R) or None.
        """
        emb = self.model.dropout(self.model.embedding(tokens))  # (N, E)
        hidden, image_weights = self.model.decode_step(emb, hidden, memory)
        logits = self.model.logits(hidden, memory).float()  # (N, V)
        logits[:, [PAD_ID, SOS_ID]] = float("-inf")
        if memory.banned is not None:
            logits = logits.masked_fill(memory.banned, float("-inf"))
        return logits.log_softmax(dim=-1), hidden, image_weights

    def banned_words(self, memory: EncoderMemory) -> Tensor | None:
        """(B, V) words decoding must not write, or None where the trace probe answers for no key.

        For each key the trace probe answers for that the heads' action has (per ``config.tag_tasks``): the
        words of every value it did not predict (Pour's "fully"/"completely"/"entirely" when it says
        partially), except words that also name a value predicted for another key of that action.
        """
        decides = memory.probe_decides
        if memory.tag_logits is None or decides is None or not bool(decides.any()) or self.vocab is None:
            return None
        classes, tasks = self.config.tag_classes, self.config.tag_tasks
        ids = {
            key: {v: {self.vocab.id_of(w) for w in content_words(v) if w in self.vocab} for v in values}
            for key, values in classes.items()
        }
        banned = torch.zeros(memory.init_hidden.shape[0], self.config.vocab_size, dtype=torch.bool)
        names = list(classes)
        for b, tags in enumerate(predicted_tags(memory.answer_logits(), classes)):
            has = [k for k in classes if tags.get("action") in tasks.get(k, ())]
            kept = set().union(*(ids[k][tags[k]] for k in has))
            for key in sorted(names[k] for k in decides[b].nonzero().flatten().tolist()):
                if key in has:
                    others = set().union(*(w for v, w in ids[key].items() if v != tags[key]))
                    banned[b, sorted(others - kept)] = True
        return banned.to(memory.init_hidden.device)

    @torch.no_grad()
    def predict_tags(
        self, batch: dict[str, Tensor], off: Collection[str] = ()
    ) -> list[dict[str, str]] | None:
        """The model's tags per example, every key included (None for a model without tag heads).

        The tag heads' answers, the trace probe's where it answers (unless ``off`` names it).
        """
        if not self.config.uses_tag_head:
            return None
        check_batch_keys(batch, self.config.input_keys, self.config.label)
        memory = self._encode_with_probes(batch, self.check_off(off))
        return predicted_tags(memory.answer_logits(), self.config.tag_classes)
