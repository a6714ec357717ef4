"""Base class of every robodesc captioning model (the thesis captioner and the M2T baseline).

``RobodescModel`` is an ``nn.Module`` with the checkpoint folder of ``robodesc.models.pretrained`` and the
decoding of ``robodesc.models.generation``; it owns the caption loss, optimizer groups and MC-dropout
switching. Subclasses set ``config_class`` and ``name`` (checked when the subclass is created, like
lerobot's ``PreTrainedPolicy``). Besides the decoding hooks, a training or evaluation run calls, without
knowing the model, ``fit_data_statistics`` (once, before training) and ``predict_tags`` (the model's own tag
answers, if it has any).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Collection, Iterator
from typing import Any, ClassVar

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from robodesc.data.vocab import PAD_ID, Vocabulary
from robodesc.models.configuration import ModelConfig
from robodesc.models.generation import CaptionGeneration
from robodesc.models.normalize import JointNormalizer
from robodesc.models.pretrained import PretrainedMixin

logger = logging.getLogger(__name__)


class RobodescModel(
    nn.Module, CaptionGeneration, PretrainedMixin, library_name="robodesc", tags=["robodesc", "captioning"]
):
    """Wrapper base class: decoding, stochastic forward pass, checkpoints, optimizer groups, MC dropout.

    A subclass takes ``(config, vocab=None)`` in ``__init__`` and implements ``forward(batch) -> (loss,
    scalars)`` and the decoding hooks of ``CaptionGeneration`` (``teacher_forced_logits``,
    ``encode_for_decoding``, ``initial_state``, ``step``).
    """

    config_class: ClassVar[type[ModelConfig]]
    name: ClassVar[str]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if not getattr(cls, "config_class", None):
            raise TypeError(f"Class {cls.__name__} must define 'config_class'.")
        if not getattr(cls, "name", None):
            raise TypeError(f"Class {cls.__name__} must define 'name'.")

    def __init__(self, config: ModelConfig, vocab: Vocabulary | None = None) -> None:
        super().__init__()
        if not isinstance(config, self.config_class):
            raise TypeError(f"`config` must be a {self.config_class.__name__}. Got {type(config).__name__}.")
        if vocab is not None and len(vocab) != config.vocab_size:
            raise ValueError(
                f"`config.vocab_size` ({config.vocab_size}) must equal len(vocab) ({len(vocab)}); "
                "build the config with vocab_size=len(vocab)."
            )
        self.config = config
        self.vocab = vocab

    # ----------------------------------------------------------------------------------- data statistics
    def fit_data_statistics(self, train_set) -> None:
        """Fit what the model reads off the training data instead of learning it, once before training.

        By default every ``JointNormalizer`` in the model is fitted on the training episodes' traces as
        the model reads them; a subclass adds what it fits.

        Args:
            train_set: The training ``robodesc.data.CaptionDataset``.
        """
        normalizers = [m for m in self.modules() if isinstance(m, JointNormalizer)]
        traces = train_set.joint_traces() if normalizers else None
        for m in normalizers:
            m.fit(traces)
        if normalizers:
            logger.info("Joint statistics fitted on %d training episodes", len(traces))

    def predict_tags(
        self, batch: dict[str, Tensor], off: Collection[str] = ()
    ) -> list[dict[str, str]] | None:
        """The model's own answer for every tag key per example, or None for a model that has none."""
        return None

    @staticmethod
    def caption_loss(logits: Tensor, targets: Tensor) -> tuple[Tensor, dict[str, float]]:
        """Teacher-forced cross entropy of (B, L, V) logits against (B, L) targets, ignoring ``<pad>``.

        Returns:
            The mean token loss and scalars ``loss``, ``token_acc`` (share of target tokens predicted
            right by argmax) and ``n_tokens``.
        """
        loss = F.cross_entropy(logits.flatten(0, 1).float(), targets.flatten(), ignore_index=PAD_ID)
        with torch.no_grad():
            mask = targets != PAD_ID
            n_tokens = int(mask.sum())
            correct = int(((logits.argmax(dim=-1) == targets) & mask).sum())
        scalars = {"loss": loss.item(), "token_acc": correct / max(n_tokens, 1), "n_tokens": float(n_tokens)}
        return loss, scalars

    # ------------------------------------------------------------------------------------------ decoding

    def configure_optimizers(
        self, lr: float = 1e-3, weight_decay: float = 0.0, betas: tuple[float, float] = (0.9, 0.999)
    ) -> torch.optim.AdamW:
        """AdamW with weight decay on matrices only (nanoGPT ``configure_optimizers``).

        Parameters with ``p.dim() >= 2`` (linear/conv/GRU weights, embeddings) are decayed; biases and norm
        gains are not. Frozen parameters are left out. With ``weight_decay=0`` this is the thesis' Adam.

        Args:
            lr: Learning rate (thesis: 1e-3).
            weight_decay: Decoupled weight decay for the decay group.
            betas: Adam betas.

        Returns:
            The optimizer.
        """
        params = [p for p in self.parameters() if p.requires_grad]
        decay = [p for p in params if p.dim() >= 2]
        no_decay = [p for p in params if p.dim() < 2]
        logger.info(
            "Optimizer groups: %d decayed tensors (%d params), %d non-decayed (%d params)",
            len(decay),
            sum(p.numel() for p in decay),
            len(no_decay),
            sum(p.numel() for p in no_decay),
        )
        groups = [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
        return torch.optim.AdamW(groups, lr=lr, betas=betas)

    def num_parameters(self, trainable_only: bool = True) -> int:
        """Count (trainable) parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)

    @contextlib.contextmanager
    def mc_dropout(self) -> Iterator[None]:
        """Context in which only the dropout layers are active (everything else in eval mode).

        Used by the stochastic forward pass (thesis §4.6). The previous train/eval state is restored.
        """
        modes = {m: m.training for m in self.modules()}
        self.eval()
        for m in self.modules():
            if isinstance(m, nn.Dropout):
                m.train()
        try:
            yield
        finally:
            for m, mode in modes.items():
                m.training = mode
