"""Base classes shared by every robodesc captioning model (the captioner now, the M2T baseline later).

* ``ModelConfig``: a draccus choice registry, so a training config can hold ``model: ModelConfig`` and be
  switched with ``--model.type=captioner`` (lerobot's ``PreTrainedConfig`` pattern).
* ``RobodescModel``: ``nn.Module`` + ``huggingface_hub.PyTorchModelHubMixin`` wrapper. It owns the
  self-describing checkpoint folder (``config.json`` + ``model.safetensors`` + ``tokenizer.json``, no
  pickles),
  the optimizer parameter groups and MC-dropout switching. Subclasses must set ``config_class`` and
  ``name`` (checked when the subclass is created, like lerobot's ``PreTrainedPolicy``).
"""

from __future__ import annotations

import abc
import contextlib
import dataclasses
import json
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import draccus
import torch
import torch.nn.functional as F  # noqa: N812
from huggingface_hub import PyTorchModelHubMixin, hf_hub_download
from safetensors.torch import load_model
from torch import Tensor, nn

from robodesc.checksums import verify_checksums, write_checksums
from robodesc.constants import CHECKSUMS_FILE, CONFIG_FILE, TOKENIZER_FILE, WEIGHTS_FILE
from robodesc.data.vocab import PAD_ID, Vocabulary

logger = logging.getLogger(__name__)

# Written into config.json next to the config fields; a folder without it was not saved by robodesc.
CHECKPOINT_FORMAT_KEY = "robodesc_format"
CHECKPOINT_FORMAT_VERSION = 1
# The model a config file or command line gets when it names no `type`.
DEFAULT_MODEL_TYPE = "captioner"


@dataclasses.dataclass
class ModelConfig(draccus.ChoiceRegistry, abc.ABC):
    """Base of all model configs; subclasses register with ``@ModelConfig.register_subclass(name)``."""

    @classmethod
    def default_choice_name(cls) -> str | None:
        """The model draccus picks when ``--model.type`` is not given (so ``--model.hidden=512`` works)."""
        return DEFAULT_MODEL_TYPE

    def check_decoder_fields(self) -> None:
        """Validates the fields every captioning model has (``vocab_size``, ``max_len``, ``dropout``).

        Raises:
            ValueError: Naming the bad field and its value.
        """
        if not isinstance(self.vocab_size, int) or self.vocab_size < 5:
            raise ValueError(
                f"`vocab_size` must be an integer >= 5 (4 special tokens + 1 word). Got {self.vocab_size!r}."
            )
        if not isinstance(self.max_len, int) or self.max_len < 3:
            raise ValueError(
                f"`max_len` must be an integer >= 3 (<sos>, one word, <eos>). Got {self.max_len!r}."
            )
        if (
            isinstance(self.dropout, bool)
            or not isinstance(self.dropout, int | float)
            or not 0.0 <= self.dropout < 1.0
        ):
            raise ValueError(f"`dropout` must be a float in [0, 1). Got {self.dropout!r}.")
        self.dropout = float(self.dropout)

    @property
    def type(self) -> str:
        """The registered name of this config (``--model.type``)."""
        return self.get_choice_name(self.__class__)

    @property
    @abc.abstractmethod
    def input_keys(self) -> tuple[str, ...]:
        """Batch keys (from ``robodesc.constants``) this model reads, so the loader knows what to produce."""


class RobodescModel(
    nn.Module, PyTorchModelHubMixin, library_name="robodesc", tags=["robodesc", "captioning"]
):
    """Wrapper base class: checkpoints, optimizer groups, MC dropout.

    Subclasses implement ``forward(batch) -> (loss, scalars)`` and ``generate(batch, ...) -> list[str]``
    and take ``(config, vocab=None)`` in ``__init__``.
    """

    config_class: ClassVar[type[ModelConfig]]
    name: ClassVar[str]
    # Config fields added after checkpoints were published, and the value that means "as trained then".
    fields_absent_from_older_checkpoints: ClassVar[dict[str, Any]] = {}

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

    # ------------------------------------------------------------------------------------------ loss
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

    # ----------------------------------------------------------------------------------------- optimizer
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

    # --------------------------------------------------------------------------------------- MC dropout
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

    # -------------------------------------------------------------------------------------- checkpoints
    def save_pretrained(self, save_directory: str | Path, **kwargs: Any) -> str | None:
        """Write ``config.json``, ``model.safetensors`` and (if the model holds one) ``tokenizer.json``.

        ``config.json`` holds the config fields plus ``type`` and a robodesc format marker.

        Args:
            save_directory: Folder to write (created if needed).
            **kwargs: Passed to ``PyTorchModelHubMixin.save_pretrained`` (``push_to_hub`` defaults to False).

        Returns:
            The commit URL when pushing to the Hub, else None.
        """
        if "config" in kwargs:
            raise TypeError("save_pretrained writes the model's own config; do not pass `config`.")
        config = {
            "type": self.config.type,
            CHECKPOINT_FORMAT_KEY: CHECKPOINT_FORMAT_VERSION,
            **dataclasses.asdict(self.config),
        }
        return super().save_pretrained(save_directory, config=config, **kwargs)

    def _save_pretrained(self, save_directory: Path) -> None:
        super()._save_pretrained(save_directory)  # model.safetensors
        # safetensors writes the file owner-only (0600); checkpoints are meant to be shared.
        (Path(save_directory) / WEIGHTS_FILE).chmod(0o644)
        if self.vocab is not None:
            self.vocab.save(Path(save_directory) / TOKENIZER_FILE)
        write_checksums(save_directory)  # sha256 of weights and vocabulary, checked by from_pretrained

    @classmethod
    def from_pretrained(cls, pretrained_model_name_or_path: str | Path, **kwargs: Any) -> RobodescModel:
        """Load a model saved by ``save_pretrained`` (a local folder or a Hub repo id).

        Weights are loaded strictly (every tensor must match), and ``tokenizer.json`` is loaded when present.
        The model is returned in eval mode.

        Raises:
            FileNotFoundError: If the folder has no ``config.json`` or no ``model.safetensors``.
            ValueError: If ``config.json`` was not written by this robodesc model class.
        """
        source = str(pretrained_model_name_or_path)
        cls._check_checkpoint_config(cls._read_checkpoint_config(source, kwargs), source)
        return super().from_pretrained(pretrained_model_name_or_path, **kwargs)

    @classmethod
    def _read_checkpoint_config(cls, source: str, hub_kwargs: dict[str, Any]) -> dict:
        if os.path.isdir(source):
            path = Path(source) / CONFIG_FILE
            if not path.is_file():
                raise FileNotFoundError(f"{source} is not a robodesc checkpoint: no {CONFIG_FILE} in it.")
            if not (Path(source) / WEIGHTS_FILE).is_file():
                raise FileNotFoundError(f"{source} is not a robodesc checkpoint: no {WEIGHTS_FILE} in it.")
        else:
            keys = ("revision", "cache_dir", "force_download", "token", "local_files_only")
            path = Path(
                hf_hub_download(source, CONFIG_FILE, **{k: hub_kwargs[k] for k in keys if k in hub_kwargs})
            )
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise ValueError(
                f"{source} is not a robodesc checkpoint: {CONFIG_FILE} is not valid JSON ({e})."
            ) from e

    @classmethod
    def _check_checkpoint_config(cls, config: dict, source: str) -> None:
        if not isinstance(config, dict) or CHECKPOINT_FORMAT_KEY not in config:
            raise ValueError(
                f"{source} is not a robodesc checkpoint: "
                f"{CONFIG_FILE} has no {CHECKPOINT_FORMAT_KEY!r} marker."
            )
        if config[CHECKPOINT_FORMAT_KEY] != CHECKPOINT_FORMAT_VERSION:
            raise ValueError(
                f"{source}: checkpoint format {config[CHECKPOINT_FORMAT_KEY]!r} "
                f"is not {CHECKPOINT_FORMAT_VERSION}."
            )
        if config.get("type") != cls.name:
            raise ValueError(f"{source} holds a {config.get('type')!r} model, not a {cls.name!r} model.")
        unknown = (
            set(config)
            - {f.name for f in dataclasses.fields(cls.config_class)}
            - {"type", CHECKPOINT_FORMAT_KEY}
        )
        if unknown:
            # The mixin would silently drop these; a renamed field must not load as its default.
            raise ValueError(
                f"{source}: {CONFIG_FILE} has fields unknown to "
                f"{cls.config_class.__name__}: {sorted(unknown)}."
            )

    @classmethod
    def _from_pretrained(
        cls,
        *,
        model_id: str,
        revision: str | None,
        cache_dir: str | Path | None,
        force_download: bool,
        local_files_only: bool,
        token: str | bool | None,
        map_location: str = "cpu",
        strict: bool = True,
        **model_kwargs: Any,
    ) -> RobodescModel:
        hub = {
            "revision": revision,
            "cache_dir": cache_dir,
            "force_download": force_download,
            "local_files_only": local_files_only,
            "token": token,
        }

        def resolve(filename: str, required: bool) -> str | None:
            if os.path.isdir(model_id):
                path = os.path.join(model_id, filename)
                return path if os.path.isfile(path) or required else None
            try:
                return hf_hub_download(model_id, filename, **hub)
            except Exception:
                if required:
                    raise
                return None

        config = model_kwargs.get("config")
        if isinstance(config, dict):
            # The mixin decodes `config` from its annotation, a string under postponed annotations.
            fields = {f.name for f in dataclasses.fields(cls.config_class)}
            # A field added after a checkpoint was written loads as the model it was trained as.
            config = {**cls.fields_absent_from_older_checkpoints, **config}
            model_kwargs["config"] = cls.config_class(**{k: v for k, v in config.items() if k in fields})
        weights_file = resolve(WEIGHTS_FILE, required=True)
        tokenizer_file = resolve(TOKENIZER_FILE, required=False)
        resolve(CHECKSUMS_FILE, required=False)  # fetched beside the weights
        verify_checksums(Path(weights_file).parent)
        if tokenizer_file is not None and "vocab" not in model_kwargs:
            model_kwargs["vocab"] = Vocabulary.load(tokenizer_file)
        model = cls(**model_kwargs)
        missing, unexpected = load_model(model, weights_file, strict=strict, device=map_location)
        if missing or unexpected:
            logger.warning(
                "Loaded %s with missing keys %s and unexpected keys %s", model_id, missing, unexpected
            )
        model.eval()
        return model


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
