"""``CaptionerModel``: the thesis captioner's wrapper (loss, decoding hooks, fitted statistics, checkpoints).

The network itself is ``network.Captioner`` (data flow in its module docstring); decoding, the stochastic
forward pass and checkpoints are ``RobodescModel``'s, driven by ``step`` below. A grounded model writes its
sentences with the value slots open (``<object>``) and ``finish_sentences`` fills them with the role heads'
answers under the action they name, among the values the schema admits for it.
"""

from __future__ import annotations

import logging
from collections.abc import Collection

import torch
from torch import Tensor

from dataset_builder.language.roles import Role, realize, tags_of
from dataset_builder.language.tagsets import other_agent
from robodesc.constants import BATCH_ROLES, BATCH_TOKENS
from robodesc.data.vocab import PAD_ID, SOS_ID, Vocabulary
from robodesc.models.base import RobodescModel
from robodesc.models.captioner.blocks import pair_max_pools
from robodesc.models.captioner.configuration_captioner import CaptionerConfig
from robodesc.models.captioner.grounded import ACTIONS, role_values
from robodesc.models.captioner.network import Captioner, EncoderMemory
from robodesc.models.decoding import StepRows
from robodesc.models.generation import check_batch_keys

logger = logging.getLogger(__name__)


class CaptionerModel(RobodescModel):
    """Thesis captioner wrapper: loss, decoding step, fitted statistics, role answers.

    Args:
        config: The model configuration.
        vocab: Vocabulary used by ``generate`` to return sentences and saved as ``tokenizer.json``; optional
            (``generate_ids`` works without it). Its size must equal ``config.vocab_size``.

    Raises:
        ValueError: If ``vocab`` does not match ``config.vocab_size``.
    """

    config_class = CaptionerConfig
    name = "captioner"
    steps_on_live_rows = True

    def __init__(self, config: CaptionerConfig, vocab: Vocabulary | None = None) -> None:
        super().__init__(config, vocab)  # checks len(vocab) == config.vocab_size
        self.model = Captioner(config)
        pair_max_pools(self.model)  # the same values, faster without a gradient

    # ---------------------------------------------------------------------------- fitted statistics
    def fit_data_statistics(self, train_set) -> None:
        """Fit the trace standardisation and, when grounded, that of the event geometry (no gradient)."""
        super().fit_data_statistics(train_set)
        if self.model.roles is not None and self.config.cartesian_trace:
            self.model.roles.fit_geometry(train_set.grounding.geometry)

    # ------------------------------------------------------------------------------------ training
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Teacher-forced cross entropy over the caption tokens, ignoring ``<pad>`` (plus the role loss).

        Args:
            batch: Must hold ``config.train_keys``; ``BATCH_TOKENS`` is (B, L) ``<sos> ... <eos> <pad>*``.

        Returns:
            The loss and scalars ``loss``, ``token_acc`` (share of target tokens predicted right by argmax)
            and ``n_tokens``; when grounded the loss is ``caption + role_loss_weight * role`` and the
            scalars add ``caption_loss``, ``role_loss`` and one ``role_<name>`` loss per role.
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
        if self.model.roles is None:
            return loss, scalars
        role_loss, parts = self.model.roles.loss(self.model.role_logits(batch, memory), batch[BATCH_ROLES])
        loss = loss + self.config.role_loss_weight * role_loss
        scalars = {**scalars, "caption_loss": scalars["loss"], "loss": float(loss.detach())}
        return loss, {**scalars, "role_loss": float(role_loss.detach()), **parts}

    def teacher_forced_logits(self, batch: dict[str, Tensor], inputs: Tensor) -> Tensor:
        """(B, L, V) next-token logits of the inputs ``<sos> w1 ...`` (B, L)."""
        return self.model.teacher_forced_logits(inputs, self.model.encode(batch))

    # ------------------------------------------------------------------------------------ decoding
    def decoding_report(self, off: Collection[str] = ()) -> dict[str, object]:
        """``{"open_slots": True}`` for a grounded model: the role heads filled the value slots."""
        return {"open_slots": True} if self.model.roles is not None else {}

    def encode_for_decoding(self, batch: dict[str, Tensor], off: frozenset[str]) -> EncoderMemory:
        """Encode once for decoding (the captioner has no optional decoding parts)."""
        return self.model.encode(batch)

    def initial_state(self, memory: EncoderMemory) -> Tensor:
        """(B, H) the decoder's start state."""
        return memory.init_hidden

    def step(
        self, tokens: Tensor, hidden: Tensor, memory: EncoderMemory, rows: StepRows | None = None
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """One decoding step shared by every strategy.

        Args:
            tokens: (N,) previous token ids.
            hidden: (N, H) decoder state.
            memory: Encoder memory with batch N.
            rows: In a beam search, the rows that matter (``robodesc.models.decoding.StepRows``).

        Returns:
            Log-probabilities of the next token (N, V), renormalised with ``<pad>`` and ``<sos>`` excluded,
            the new state (N, H) and the image attention weights (N, R) or None.
        """
        emb = self.model.dropout(self.model.embedding(tokens))  # (N, E)
        hidden, image_weights = self.model.decode_step(emb, hidden, memory, rows)
        logits = self.model.logits(hidden).float()  # (N, V)
        logits[:, [PAD_ID, SOS_ID]] = float("-inf")
        return logits.log_softmax(dim=-1), hidden, image_weights

    @torch.inference_mode()
    def predict_roles(
        self, batch: dict[str, Tensor], memory: EncoderMemory | None = None
    ) -> list[dict[str, str]] | None:
        """Per example, the role heads' action and each role's admissible value (None if not grounded).

        ``memory``: the batch encoded already (``GenerationOutput.memory``).
        """
        if self.model.roles is None:
            return None
        check_batch_keys(batch, self.config.input_keys, self.config.label)
        logits = self.model.role_logits(batch, memory if memory is not None else self.model.encode(batch))
        action = logits[Role.ACTION].argmax(dim=-1)  # (B,)
        masked = self.model.roles.masked(logits, action)
        picks = {r: masked[r].argmax(dim=-1).tolist() for r in self.model.roles.roles}
        out = []
        for b, a in enumerate(action.tolist()):
            row = {"action": ACTIONS[a]}
            for r in self.model.roles.roles:
                if r is not Role.ACTION and bool(torch.isfinite(masked[r][b]).any()):
                    row[r.value] = role_values(r)[picks[r][b]]
            if Role.RECEIVER.value in row:  # the robot handed the object is the other one
                row[Role.RECEIVER.value] = other_agent(row[Role.AGENT.value])
            out.append(row)
        return out

    def finish_sentences(
        self, sentences: list[str], batch: dict[str, Tensor], memory: EncoderMemory | None = None
    ) -> list[str]:
        """Open slots filled with the role heads' answers (a model that is not grounded: unchanged)."""
        roles = self.predict_roles(batch, memory)
        if roles is None:
            return sentences
        return [realize(s, tags_of(r["action"], r)) for s, r in zip(sentences, roles, strict=True)]

    @torch.no_grad()
    def predict_tags(
        self, batch: dict[str, Tensor], off: Collection[str] = ()
    ) -> list[dict[str, str]] | None:
        """The role heads' answers as tag sets (None for a model that is not grounded)."""
        self.check_off(off)
        roles = self.predict_roles(batch)
        return None if roles is None else [tags_of(r["action"], r) for r in roles]
