"""The self-describing checkpoint folder of every robodesc model: save, check and load, no pickles.

    <folder>/config.json         the config fields, ``type`` and a robodesc format marker
    <folder>/model.safetensors   every weight and fitted statistic (buffers included)
    <folder>/tokenizer.json      the vocabulary, when the model holds one

``PretrainedMixin`` adds ``save_pretrained``/``from_pretrained`` (a local folder or a Hub repo id) to
``RobodescModel`` on top of ``huggingface_hub.PyTorchModelHubMixin``, and refuses a folder that another
program, another model type or another version of a config wrote.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from pathlib import Path
from typing import Any

from huggingface_hub import PyTorchModelHubMixin, hf_hub_download
from safetensors.torch import load_model

from robodesc.checksums import verify_checksums, write_checksums
from robodesc.constants import CHECKSUMS_FILE, CONFIG_FILE, TOKENIZER_FILE, WEIGHTS_FILE
from robodesc.data.vocab import Vocabulary

logger = logging.getLogger(__name__)

# Written into config.json next to the config fields; a folder without it was not saved by robodesc.
CHECKPOINT_FORMAT_KEY = "robodesc_format"
CHECKPOINT_FORMAT_VERSION = 1
# Keys of the Hub download arguments ``from_pretrained`` passes on when reading config.json.
HUB_KEYS = ("revision", "cache_dir", "force_download", "token", "local_files_only")


def read_checkpoint_config(source: str, hub_kwargs: dict[str, Any] | None = None) -> dict:
    """``config.json`` of a checkpoint folder or Hub repo id, as a dict (not yet checked).

    Raises:
        FileNotFoundError: If a local folder has no ``config.json`` or no ``model.safetensors``.
        ValueError: If ``config.json`` is not valid JSON.
    """
    hub_kwargs = hub_kwargs or {}
    if os.path.isdir(source):
        path = Path(source) / CONFIG_FILE
        if not path.is_file():
            raise FileNotFoundError(f"{source} is not a robodesc checkpoint: no {CONFIG_FILE} in it.")
        if not (Path(source) / WEIGHTS_FILE).is_file():
            raise FileNotFoundError(f"{source} is not a robodesc checkpoint: no {WEIGHTS_FILE} in it.")
    else:
        path = Path(
            hf_hub_download(source, CONFIG_FILE, **{k: hub_kwargs[k] for k in HUB_KEYS if k in hub_kwargs})
        )
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(
            f"{source} is not a robodesc checkpoint: {CONFIG_FILE} is not valid JSON ({e})."
        ) from e


class PretrainedMixin(PyTorchModelHubMixin):
    """``save_pretrained``/``from_pretrained`` of the checkpoint folder (see the module docstring).

    The class using it has ``config``, ``vocab``, ``config_class`` and ``name`` (``RobodescModel``).
    """

    def save_pretrained(self, save_directory: str | Path, **kwargs: Any) -> str | None:
        """Write ``config.json``, ``model.safetensors`` and (if the model holds one) ``tokenizer.json``.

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
    def from_pretrained(cls, pretrained_model_name_or_path: str | Path, **kwargs: Any) -> PretrainedMixin:
        """Load a model saved by ``save_pretrained`` (a local folder or a Hub repo id).

        Weights are loaded strictly (every tensor must match), and ``tokenizer.json`` is loaded when present.
        The model is returned in eval mode.

        Raises:
            FileNotFoundError: If the folder has no ``config.json`` or no ``model.safetensors``.
            ValueError: If ``config.json`` was not written by this robodesc model class.
        """
        source = str(pretrained_model_name_or_path)
        cls._check_checkpoint_config(read_checkpoint_config(source, kwargs), source)
        return super().from_pretrained(pretrained_model_name_or_path, **kwargs)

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
        fields = {f.name for f in dataclasses.fields(cls.config_class)}
        unknown = set(config) - fields - {"type", CHECKPOINT_FORMAT_KEY}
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
    ) -> PretrainedMixin:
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
