"""Training checkpoints: the folder layout, saving and restoring the full training state, resume checks.

    output_dir/checkpoints/000500/   config.json, model.safetensors, tokenizer.json, train_config.json
                                     training_state/ optimizer, per-process RNG state, step
    output_dir/checkpoints/last  ->  the latest of them (moved atomically after each save)

Together with the (seed, epoch)-determined data order of ``EpochBatchSampler`` this makes a resumed run
bitwise equal to an uninterrupted one (``tests/robodesc/test_train.py``).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import draccus
import torch
from safetensors.torch import load_file, save_file

from robodesc.checksums import verify_checksums
from robodesc.constants import CONFIG_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE, WEIGHTS_FILE
from robodesc.data import Vocabulary
from robodesc.models import RobodescModel

if TYPE_CHECKING:
    from robodesc.train_config import TrainConfig

logger = logging.getLogger(__name__)

CHECKPOINTS_DIR = "checkpoints"
LAST_LINK = "last"
TRAINING_STATE_DIR = "training_state"
# The step of a checkpoint, written with its weights at each save (and never rewritten after).
TRAINING_STEP_FILE = "training_step.json"
# Fields that may differ between a run and its resumption without changing the result.
RESUME_FREE_FIELDS = frozenset(
    (
        "steps",
        "epochs",
        "resume",
        "progress",
        "num_threads",
        "num_workers",
        "log_every",
        "save_every",
        "device",
    )
)


def config_to_dict(cfg: TrainConfig) -> dict:
    """JSON-able form of a config (draccus encoding: what ``--config_path`` reads back)."""
    return json.loads(json.dumps(draccus.encode(cfg)))


def checkpoint_dir(output_dir: str | Path, step: int) -> Path:
    """Folder of the checkpoint at ``step``."""
    return Path(output_dir) / CHECKPOINTS_DIR / f"{step:06d}"


def save_checkpoint(
    folder: Path, model: RobodescModel, optimizer, step: int, cfg: TrainConfig, accelerator
) -> None:
    """Write model + config + vocabulary + train config, and the training state (optimizer, RNG, step).

    Every process writes its own RNG state; the main process writes the rest and moves the ``last`` link.
    """
    state_dir = folder / TRAINING_STATE_DIR
    if accelerator.is_main_process:
        model.save_pretrained(folder)
        (folder / TRAIN_CONFIG_FILE).write_text(json.dumps(config_to_dict(cfg), indent=2) + "\n")
        state_dir.mkdir(parents=True, exist_ok=True)
        sd = optimizer.state_dict()
        tensors = {f"{pid}.{k}": v.contiguous() for pid, s in sd["state"].items() for k, v in s.items()}
        save_file(tensors, state_dir / "optimizer.safetensors")
        (state_dir / "optimizer_param_groups.json").write_text(json.dumps(sd["param_groups"], indent=1))
        (state_dir / TRAINING_STEP_FILE).write_text(json.dumps({"step": step}) + "\n")
    accelerator.wait_for_everyone()
    rng = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        rng["cuda"] = torch.cuda.get_rng_state()
    save_file(rng, state_dir / f"rng_state_{accelerator.process_index}.safetensors")
    accelerator.wait_for_everyone()
    if accelerator.is_main_process:
        link = folder.parent / LAST_LINK
        tmp = folder.parent / f".{LAST_LINK}.tmp"
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(folder.name)
        tmp.replace(link)
        logger.info("Saved checkpoint %s", folder)


def load_training_state(folder: Path, model: RobodescModel, optimizer, accelerator) -> int:
    """Restore weights, optimizer, this process' RNG state from a checkpoint; return its step."""
    from safetensors.torch import load_model

    state_dir = folder / TRAINING_STATE_DIR
    rng_file = state_dir / f"rng_state_{accelerator.process_index}.safetensors"
    if not rng_file.is_file():
        raise FileNotFoundError(
            f"{folder} has no training state for process {accelerator.process_index} ({rng_file})."
        )
    verify_checksums(folder)
    load_model(model, folder / WEIGHTS_FILE, strict=True)
    groups = json.loads((state_dir / "optimizer_param_groups.json").read_text())
    state: dict[int, dict] = {}
    for key, value in load_file(state_dir / "optimizer.safetensors").items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = value
    optimizer.load_state_dict({"state": state, "param_groups": groups})
    rng = load_file(rng_file)
    torch.set_rng_state(rng["torch"])
    if "cuda" in rng and torch.cuda.is_available():
        torch.cuda.set_rng_state(rng["cuda"])
    return int(json.loads((state_dir / TRAINING_STEP_FILE).read_text())["step"])


def check_resumable(folder: Path, cfg: TrainConfig, vocab: Vocabulary) -> None:
    """Refuse to resume a checkpoint whose model or vocabulary differs; warn on other changed settings."""
    saved = Vocabulary.load(folder / TOKENIZER_FILE)
    if saved != vocab:
        new = sorted(set(vocab.words) - set(saved.words))[:10]
        raise ValueError(
            f"Vocabulary mismatch: {folder / TOKENIZER_FILE} ({len(saved)} tokens) differs from the "
            f"vocabulary of dataset {cfg.dataset.name} ({len(vocab)} tokens; new words {new}). "
            "Resume on the same dataset."
        )
    saved_model = json.loads((folder / CONFIG_FILE).read_text())
    mine = config_to_dict(cfg)
    diff = {k: (saved_model.get(k), v) for k, v in mine["model"].items() if saved_model.get(k) != v}
    if diff:
        raise ValueError(f"Cannot resume {folder}: model config differs (saved, now): {diff}.")
    old = json.loads((folder / TRAIN_CONFIG_FILE).read_text())
    changed = sorted(k for k in mine if k not in RESUME_FREE_FIELDS and old.get(k) != mine[k])
    if changed:
        logger.warning(
            "Resuming %s with changed settings %s: the result will differ from one run.", folder, changed
        )


def prepare_run(cfg: TrainConfig) -> Path | None:
    """Check the output folder; return the checkpoint to resume, if any."""
    ckpts = Path(cfg.output_dir) / CHECKPOINTS_DIR
    if cfg.resume:
        last = ckpts / LAST_LINK
        if not (last / CONFIG_FILE).is_file():
            raise FileNotFoundError(
                f"--resume=true but {cfg.output_dir} has no checkpoint ({last} is missing)."
            )
        return last.resolve()
    if ckpts.exists() and any(ckpts.iterdir()):
        raise FileExistsError(
            f"--output_dir={cfg.output_dir} already holds checkpoints; pass --resume=true to continue it "
            "or choose another --output_dir."
        )
    return None
