"""The thesis captioner (Chapter 3): start/end image regions + 14-D joint trace -> one sentence.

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
        (tag heads, ours: C_t = attn(D_hidden, tag keys, T_e) joins the set; see models/tag_head.py)
        D_hidden = GRUCell([embed(w_{t-1}), C_final], D_hidden)     eq. 3.9, D_hidden_0 = J_hidden
        logits_t = Linear(dropout(D_hidden))                         (B, V)
        (tag_copy, ours: logits_t += sum_k sigmoid(W_g D_hidden)_k W_k log p_k, the heads' answers)
    image_dropout (ours, training only): all regions of an example zeroed with that probability

The key projections ``I_e W_k + b_k`` and ``J_e W_k + b_k`` do not depend on the decoder state, so they are
computed once per sequence (``Captioner.encode``) and reused at every step, by training, greedy and beam
decoding alike (recomputing them per step made training 2-4x slower in the notes' measurements).

``CaptionerModel`` is the wrapper that owns the loss, decoding, the stochastic forward pass and checkpoints;
``Captioner`` and the blocks below are plain ``nn.Module`` s.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, overload

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from dataset_builder.language.lexicon import content_words, value_words
from robodesc.constants import BATCH_IMAGES, BATCH_JOINTS, BATCH_REGIONS, BATCH_TAGS, BATCH_TOKENS
from robodesc.data.vocab import PAD_ID, SOS_ID, Vocabulary
from robodesc.models.backbones import SmallCNN
from robodesc.models.base import RobodescModel, check_batch_keys
from robodesc.models.captioner.configuration_captioner import Backbone, CaptionerConfig, Modality
from robodesc.models.decoding import (
    DecodeStrategy,
    GenerationOutput,
    beam_search,
    decode_args,
    greedy_search,
)
from robodesc.models.normalize import JointNormalizer
from robodesc.models.tag_head import TagHead, encode_tag_targets, predicted_tags, tag_loss
from robodesc.models.trace_probe import TraceProbe

logger = logging.getLogger(__name__)

# Log-probabilities of the heads' answers are clamped here before ``tag_copy`` maps them to word logits.
LOG_PROB_FLOOR = 10.0


# ----------------------------------------------------------------------------------------------- blocks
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
        self.score = nn.Linear(hidden, 1)  # W_v, b_v

    def project_keys(self, values: Tensor) -> Tensor:
        """(B, N, H) values -> (B, N, H) keys; call once per sequence."""
        return self.key_proj(values)

    def forward(self, query: Tensor, keys: Tensor, values: Tensor) -> tuple[Tensor, Tensor]:
        """Attend.

        Args:
            query: (B, H) decoder state.
            keys: (B, N, H) output of ``project_keys``.
            values: (B, N, H) the encoded set.

        Returns:
            Context (B, H) and attention weights (B, N).
        """
        energy = self.score(torch.tanh(self.query_proj(query).unsqueeze(1) + keys)).squeeze(-1)  # (B, N)
        weights = energy.softmax(dim=-1)
        context = torch.bmm(weights.unsqueeze(1), values).squeeze(1)  # (B, H)
        return context, weights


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
        self.score = nn.Linear(hidden, 1)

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
        self.norm = JointNormalizer(config.n_joint_steps, config.joint_dim)
        self.proj = nn.Linear(config.joint_dim, config.hidden)
        self.dropout = nn.Dropout(config.dropout)
        self.gru = nn.GRU(config.hidden, config.hidden, batch_first=True)
        n_flat = config.n_joint_steps * config.joint_dim
        self.summary = nn.Linear(n_flat, config.hidden) if config.trace_summary else None

    def forward(self, joints: Tensor) -> tuple[Tensor, Tensor]:
        """Encode (B, T, 14) joints into J_e (B, T, H) and J_hidden (B, H)."""
        cfg = self.config
        if joints.dim() != 3 or tuple(joints.shape[1:]) != (cfg.n_joint_steps, cfg.joint_dim):
            raise ValueError(
                f"`{BATCH_JOINTS}` must be (B, {cfg.n_joint_steps}, {cfg.joint_dim}). "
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
        trace_logits: Per tag key (B, n_k) logits of the trace probe (``trace_probe``; zeros for keys it
            never answers), or None without a trace probe.
        probe_decides: (B, K) True where the trace probe answers for the key, or None without one.
        banned: (B, V) True for the words decoding must not write (``heads_decide``, ``trace_probe``), or
            None.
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
    """Encoders, attention and GRU decoder of the thesis model (plain ``nn.Module``).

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
                task_probe=config.tag_task_probe and config.tag_trace_probe and config.uses_joints,
                grasp_bins=config.tag_grasp_bins if config.uses_joints else 0,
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
        # (K, n_actions) 1 where the action's episodes have the key (tag_copy_by_task), fixed by the config
        self.register_buffer("key_actions", None, persistent=False)
        if self.tag_copy is not None and config.tag_copy_by_task and config.tag_tasks:
            if "action" not in config.tag_classes:
                keys = list(config.tag_classes)
                raise ValueError(f"`tag_copy_by_task` needs an 'action' tag key; the tag keys are {keys}.")
            has = [
                [float(a in config.tag_tasks.get(key, ())) for a in config.tag_classes["action"]]
                for key in config.tag_classes
            ]
            self.register_buffer("key_actions", torch.tensor(has), persistent=False)
        n_contexts = int(config.uses_images) + int(config.uses_joints) + int(config.uses_tag_head)
        self.fusion = ContextSelfAttention(H) if n_contexts > 1 else None
        # Image-only has no J_hidden to start the decoder from (see CaptionerConfig.modality).
        self.init_from_image = nn.Linear(H, H) if config.modality == Modality.IMAGE else None
        self.embedding = nn.Embedding(config.vocab_size, config.embed_dim, padding_idx=PAD_ID)
        self.cell = nn.GRUCell(config.embed_dim + H, H)
        self.dropout = nn.Dropout(config.dropout)
        self.out = nn.Linear(H, config.vocab_size)

    def encode(self, batch: dict[str, Tensor]) -> EncoderMemory:
        """Run the encoders and project the attention keys once."""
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
            values = torch.cat(
                [memory[k] for k in ("image_values", "joint_values") if k in memory], dim=1
            )  # (B, R + T, H)
            trace = self.joint_encoder.norm(batch[BATCH_JOINTS]) if self.joint_encoder is not None else None
            raw = batch[BATCH_JOINTS] if self.joint_encoder is not None else None
            logits, tag_values, probe = self.tag_head(
                values, memory["init_hidden"], trace, return_probe=True, raw_trace=raw
            )  # [(B, n_k)], (B, K, H), [(B, n_k)] or None
            memory["tag_logits"] = logits
            if self.config.tag_probe_loss:
                memory["probe_logits"] = probe
            memory["tag_values"] = tag_values
            memory["tag_keys"] = self.tag_attention.project_keys(tag_values)  # (B, K, H)
            memory["init_hidden"] = memory["init_hidden"] + tag_values.mean(dim=1)
            if self.tag_copy is not None:
                memory["tag_words"] = torch.stack(
                    [
                        words(lg.float().log_softmax(dim=-1).clamp(min=-LOG_PROB_FLOOR))
                        for lg, words in zip(logits, self.tag_copy["words"], strict=True)
                    ],
                    dim=1,
                )  # (B, K, V)
                if self.key_actions is not None:
                    memory["tag_words"] = memory["tag_words"] * self.key_weights(logits)[:, :, None]
            if self.trace_probe is not None and not self.training:  # decoding only: no loss reads them
                memory["trace_logits"], memory["probe_decides"] = self.probe_answers(logits, raw)
        return EncoderMemory(**memory)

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

    def key_weights(self, logits: list[Tensor]) -> Tensor:
        """(B, K) heads' probability that each key belongs to the episode's action (``tag_copy_by_task``)."""
        action = list(self.config.tag_classes).index("action")
        p_action = logits[action].float().softmax(dim=-1)  # (B, n_actions)
        return p_action @ self.key_actions.T  # (B, K)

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


# ---------------------------------------------------------------------------------------------- outputs
@dataclass
class StochasticForwardOutput:
    """Result of ``CaptionerModel.stochastic_forward`` (thesis §4.6, Fig. 4.7).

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


# ---------------------------------------------------------------------------------------------- wrapper
class CaptionerModel(RobodescModel):
    """Thesis captioner wrapper: loss, decoding, stochastic forward pass, checkpoints.

    Args:
        config: The model configuration.
        vocab: Vocabulary used by ``generate`` to return sentences and saved as ``tokenizer.json``; optional
            (``generate_ids`` works without it). Its size must equal ``config.vocab_size``.

    Raises:
        ValueError: If ``vocab`` does not match ``config.vocab_size``.
    """

    config_class = CaptionerConfig
    name = "captioner"
    fields_absent_from_older_checkpoints: ClassVar[dict[str, Any]] = {
        "tag_copy": False,
        "tag_copy_init": False,
        "tag_copy_by_task": False,
        "tag_probe_loss": False,
        "tag_task_probe": False,
        "tag_grasp_bins": 0,
        "image_dropout": 0.0,
        "trace_probe": False,
    }

    def __init__(self, config: CaptionerConfig, vocab: Vocabulary | None = None) -> None:
        super().__init__(config, vocab)  # checks len(vocab) == config.vocab_size
        self.model = Captioner(config)
        if self.model.tag_copy is not None and vocab is not None and config.tag_copy_init:
            self._init_tag_copy(vocab)

    @torch.no_grad()
    def _init_tag_copy(self, vocab: Vocabulary) -> None:
        """Start each key's word map at "a value's own words get its log-probability" (``tag_copy_init``).

        ``W_k[w, j] = 1`` for every word ``w`` of value ``j`` (its name and synonyms,
        ``value_words``) that no other value of the key, and no key of the same task (``tag_tasks``),
        has, 0 elsewhere: a word shared by several values ("robot", "bowl", "big") or keys (Pour's two
        colours) is left to the decoder. With the gate half open at the start, a
        word of a value the heads rule out starts ``0.5 * log p`` lower.
        """
        classes, tasks = self.config.tag_classes, self.config.tag_tasks
        words_of = {key: [value_words(v) for v in values] for key, values in classes.items()}
        for words_map, key in zip(self.model.tag_copy["words"], classes, strict=True):
            sets = words_of[key]
            # Words of another key of the same task (Pour's two colours; all keys without `tag_tasks`)
            # would be pushed at both keys' places: they stay with the decoder too.
            rivals = [
                k
                for k in classes
                if k != key and (tasks is None or set(tasks.get(k, ())) & set(tasks.get(key, ())))
            ]
            crossed = set().union(*(w for k in rivals for w in words_of[k]))
            weight = torch.zeros_like(words_map.weight)  # (V, n_k)
            for j, own in enumerate(sets):
                others = crossed.union(*(w for i, w in enumerate(sets) if i != j))
                for word in own - others:
                    if word in vocab:
                        weight[vocab.id_of(word), j] = 1.0
            words_map.weight.copy_(weight)

    # ------------------------------------------------------------------------------------ training
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Teacher-forced cross entropy over the caption tokens, ignoring ``<pad>`` (plus the tag loss).

        Args:
            batch: Must hold ``config.train_keys``; ``BATCH_TOKENS`` is (B, L) ``<sos> ... <eos> <pad>*``.

        Returns:
            The loss and scalars ``loss``, ``token_acc`` (share of target tokens predicted right by argmax)
            and ``n_tokens``. With tag heads the loss is ``caption + tag_loss_weight * tag`` and the
            scalars add ``caption_loss``, ``tag_loss`` and ``tag_acc``.
        """
        check_batch_keys(batch, self.config.train_keys, f"CaptionerModel({self.config.modality.value})")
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
        head = self.model.tag_head
        if head.task_weight is not None and self.config.tag_task_probe_l2 > 0:
            penalty = self.config.tag_task_probe_l2 * head.task_weight.square().sum()
            t_scalars = {**t_scalars, "task_probe_l2": float(penalty.detach())}
            loss = loss + penalty
        return loss, {**scalars, "caption_loss": scalars["loss"], "loss": float(loss.detach()), **t_scalars}

    @torch.no_grad()
    def predict_tags(self, batch: dict[str, Tensor]) -> list[dict[str, str]] | None:
        """The model's tags per example, every key included (None for a model without tag heads).

        The tag heads' answers, the trace probe's where it answers (``config.trace_probe``).
        """
        if not self.config.uses_tag_head:
            return None
        check_batch_keys(batch, self.config.input_keys, f"CaptionerModel({self.config.modality.value})")
        memory = self.model.encode(batch)
        return predicted_tags(memory.answer_logits(), self.config.tag_classes)

    # ------------------------------------------------------------------------------------ decoding
    def step(
        self, tokens: Tensor, hidden: Tensor, memory: EncoderMemory
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """One decoding step shared by every strategy.

        Args:
            tokens: (N,) previous token ids.
            hidden: (N, H) decoder state.
            memory: Encoder memory with batch N.

        Returns:
            Log-probabilities of the next token (N, V), renormalised with ``<pad>`` and ``<sos>`` excluded
            (they are never generated), the new state (N, H) and the image attention weights (N, R) or None.
        """
        emb = self.model.dropout(self.model.embedding(tokens))  # (N, E)
        hidden, image_weights = self.model.decode_step(emb, hidden, memory)
        logits = self.model.logits(hidden, memory).float()  # (N, V)
        logits[:, [PAD_ID, SOS_ID]] = float("-inf")
        if memory.banned is not None:
            logits = logits.masked_fill(memory.banned, float("-inf"))
        return logits.log_softmax(dim=-1), hidden, image_weights

    def banned_words(self, memory: EncoderMemory) -> Tensor | None:
        """(B, V) words decoding must not write (None without ``config.heads_decide`` keys or trace probe).

        For each key of ``config.heads_decide`` that the heads' action has (per ``config.tag_tasks``;
        every example for "quantity" without them), and each key the trace probe answers for, the words of
        every value the model did not predict (Pour's "fully"/"completely"/"entirely" when it says
        partially), except words that also name a value it predicted for another key of that action.

        Raises:
            ValueError: Without a vocabulary, or for a key other than "quantity" without ``tag_tasks``.
        """
        keys = self.config.heads_decide
        decides = memory.probe_decides
        if memory.tag_logits is None or not (keys or (decides is not None and bool(decides.any()))):
            return None
        if self.vocab is None:
            if not keys:
                return None  # the trace probe's answers cannot bar words without a vocabulary
            raise ValueError("`heads_decide` needs the model's vocabulary (none is attached).")
        tasks = self.config.tag_tasks
        if tasks is None and set(keys) - {"quantity"}:
            raise ValueError(
                f"`heads_decide` {sorted(set(keys) - {'quantity'})} needs the model's `tag_tasks` (which "
                "actions have which tag keys); this checkpoint was trained without them."
            )
        classes = self.config.tag_classes
        ids = {
            key: {v: {self.vocab.id_of(w) for w in content_words(v) if w in self.vocab} for v in values}
            for key, values in classes.items()
        }
        banned = torch.zeros(memory.init_hidden.shape[0], self.config.vocab_size, dtype=torch.bool)
        names = list(classes)
        for b, tags in enumerate(predicted_tags(memory.answer_logits(), classes)):
            action = tags.get("action")
            has = [k for k in classes if tasks is None or action in tasks.get(k, ())]
            kept = set().union(*(ids[k][tags[k]] for k in has)) if tasks is not None else set()
            probed = set() if decides is None else {names[k] for k in decides[b].nonzero().flatten().tolist()}
            for key in (*keys, *sorted(probed - set(keys))):
                if key not in has:
                    continue
                others = set().union(*(w for v, w in ids.get(key, {}).items() if v != tags.get(key)))
                banned[b, sorted(others - kept)] = True
        return banned.to(memory.init_hidden.device)

    @torch.no_grad()
    def generate_ids(
        self,
        batch: dict[str, Tensor],
        max_len: int | None = None,
        strategy: DecodeStrategy | str = DecodeStrategy.GREEDY,
        beam_size: int | None = None,
        return_attention: bool = False,
    ) -> GenerationOutput:
        """Decode token ids.

        Args:
            batch: Must hold ``config.input_keys``.
            max_len: Caption length *including* ``<sos>`` and ``<eos>`` (default ``config.max_len``), so at
                most ``max_len - 1`` tokens are generated.
            strategy: "greedy" or "beam".
            beam_size: Beam width (default ``config.beam_size``); ignored by greedy.
            return_attention: Also return the per-step image attention weights.

        Returns:
            The generated tokens, their scores and optionally the attention weights.

        Raises:
            ValueError: On an unknown strategy or bad ``max_len``/``beam_size``.
        """
        strategy, max_len, beam_size = decode_args(strategy, max_len, beam_size, self.config)
        check_batch_keys(batch, self.config.input_keys, f"CaptionerModel({self.config.modality.value})")
        memory = self.model.encode(batch)
        memory.banned = self.banned_words(memory)
        keep_attention = return_attention and self.config.uses_images
        if strategy == DecodeStrategy.GREEDY:
            return self._greedy(memory, max_len - 1, keep_attention)
        return self._beam(memory, max_len - 1, beam_size, keep_attention)

    def _greedy(self, memory: EncoderMemory, n_steps: int, keep_attention: bool) -> GenerationOutput:
        return greedy_search(
            lambda tokens, hidden: self.step(tokens, hidden, memory),
            memory.init_hidden,
            batch_size=memory.init_hidden.shape[0],
            n_steps=n_steps,
            device=memory.init_hidden.device,
            keep_attention=keep_attention,
        )

    def _beam(
        self, memory: EncoderMemory, n_steps: int, beam_size: int, keep_attention: bool
    ) -> GenerationOutput:
        B = memory.init_hidden.shape[0]
        # Encoded once per example, then shared by its beams: (B, ...) -> (B * K, ...), example-major.
        memory = memory.repeat_interleave(beam_size)
        return beam_search(
            lambda tokens, hidden: self.step(tokens, hidden, memory),
            memory.init_hidden,
            reorder=lambda hidden, index: hidden.index_select(0, index),
            batch_size=B,
            beam_size=beam_size,
            n_steps=n_steps,
            device=memory.init_hidden.device,
            keep_attention=keep_attention,
        )

    @overload
    def generate(
        self,
        batch: dict[str, Tensor],
        max_len: int | None = ...,
        strategy: DecodeStrategy | str = ...,
        beam_size: int | None = ...,
        return_attention: Literal[False] = ...,
    ) -> list[str]: ...

    @overload
    def generate(
        self,
        batch: dict[str, Tensor],
        max_len: int | None = ...,
        strategy: DecodeStrategy | str = ...,
        beam_size: int | None = ...,
        return_attention: Literal[True] = ...,
    ) -> tuple[list[str], list[Tensor | None]]: ...

    @torch.no_grad()
    def generate(
        self,
        batch: dict[str, Tensor],
        max_len: int | None = None,
        strategy: DecodeStrategy | str = DecodeStrategy.GREEDY,
        beam_size: int | None = None,
        return_attention: bool = False,
    ) -> list[str] | tuple[list[str], list[Tensor | None]]:
        """Generate one sentence per example, decoded with the model's vocabulary.

        Args:
            batch: Must hold ``config.input_keys``.
            max_len: Caption length including ``<sos>``/``<eos>`` (default ``config.max_len``).
            strategy: "greedy" or "beam" (both use ``step``).
            beam_size: Beam width for "beam" (default ``config.beam_size``).
            return_attention: Also return, per example, the image attention weights (n_words + 1, R) of
                every generated word and the ``<eos>`` (None for a control-only model).

        Returns:
            The sentences, or (sentences, attentions) when ``return_attention``.

        Raises:
            RuntimeError: If the model holds no vocabulary (use ``generate_ids`` then).
        """
        if self.vocab is None:
            raise RuntimeError(
                "CaptionerModel.generate needs a vocabulary: pass `vocab=` or use generate_ids()."
            )
        out = self.generate_ids(batch, max_len, strategy, beam_size, return_attention)
        sentences = self.vocab.decode_batch(out.tokens.tolist())
        if not return_attention:
            return sentences
        lengths = (out.tokens != PAD_ID).sum(dim=1).tolist()
        if out.image_attention is None:
            return sentences, [None] * len(sentences)
        return sentences, [out.image_attention[i, :n] for i, n in enumerate(lengths)]

    # -------------------------------------------------------------------------- stochastic forward
    @torch.no_grad()
    def stochastic_forward(
        self,
        batch: dict[str, Tensor],
        n_passes: int = 500,
        tokens: Tensor | None = None,
        max_rows: int = 1024,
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
            max_rows: Upper bound on rows per forward pass, to cap memory.

        Returns:
            Per-token mean and variance of the probability over the passes.

        Raises:
            ValueError: If ``n_passes`` or ``max_rows`` < 1.
        """
        if n_passes < 1 or max_rows < 1:
            raise ValueError(f"`n_passes` and `max_rows` must be >= 1. Got {n_passes} and {max_rows}.")
        was_training = self.training
        self.eval()
        try:
            if tokens is None:
                tokens = self.generate_ids(batch, strategy=DecodeStrategy.GREEDY).tokens  # (B, L)
            B, L = tokens.shape
            sos = torch.full((B, 1), SOS_ID, dtype=torch.long, device=tokens.device)
            inputs = torch.cat([sos, tokens[:, :-1]], dim=1)  # (B, L)
            mask = tokens != PAD_ID
            probs = torch.empty(B * n_passes, L, device=tokens.device)
            rows = torch.arange(B, device=tokens.device).repeat_interleave(n_passes)  # (B * n_passes,)
            with self.mc_dropout():
                for start in range(0, rows.numel(), max_rows):
                    idx = rows[start : start + max_rows]
                    sub = {k: batch[k].index_select(0, idx) for k in self.config.input_keys}
                    logits = self.model.teacher_forced_logits(
                        inputs[idx], self.model.encode(sub)
                    )  # (n, L, V)
                    p = (
                        logits.float().softmax(dim=-1).gather(-1, tokens[idx][..., None]).squeeze(-1)
                    )  # (n, L)
                    probs[start : start + idx.numel()] = p
        finally:
            self.train(was_training)
        probs = probs.view(B, n_passes, L).masked_fill(~mask[:, None], 0.0)  # (B, P, L)
        sentences = self.vocab.decode_batch(tokens.tolist()) if self.vocab is not None else None
        return StochasticForwardOutput(
            tokens=tokens,
            mask=mask,
            mean_prob=probs.mean(dim=1),
            var_prob=probs.var(dim=1, correction=0),
            sentences=sentences,
        )
