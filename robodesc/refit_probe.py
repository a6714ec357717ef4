"""Refit the trace probes of a trained captioner checkpoint on its training episodes, in place.

    python -m robodesc.refit_probe --checkpoint=outputs/captioner/checkpoints/last
    python -m robodesc.refit_probe --checkpoint=DIR --dataset.root=data/robodesc   # another training set

The trace probes (``robodesc.models.trace_probe``) are fitted from the training data alone, never from the
captioner's weights, so this gives a checkpoint trained before they existed, or before a change to how
they are fitted, the probes a new training run would fit. ``model.safetensors`` (and ``config.json``,
where the probes are switched on) are rewritten; every trained weight stays as it was, and the training
state beside them is untouched. A local checkpoint folder only (a Hub copy: download it first).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import draccus
import torch

from robodesc.constants import CHECKSUMS_FILE, CONFIG_FILE, WEIGHTS_FILE
from robodesc.data import DatasetConfig
from robodesc.data.episodes import EpisodeIndex, JointSampling, resample_joints
from robodesc.evaluate import CheckpointError, load_checkpoint, resolve_checkpoint
from robodesc.models.tag_head import tag_tasks_of
from robodesc.models.trace_probe import fit_trace_probes, format_probe_report

logger = logging.getLogger(__name__)


@dataclass
class RefitConfig:
    """What to refit.

    Attributes:
        checkpoint: Checkpoint folder or training output folder (its ``checkpoints/last``).
        dataset: Training episodes to fit on (default: the checkpoint's own training dataset, from its
            ``train_config.json``).
        num_threads: torch CPU threads.
    """

    # Checkpoint folder or training output_dir (local)
    checkpoint: str
    # Episodes to fit on (default: the checkpoint's training dataset)
    dataset: DatasetConfig | None = None
    # torch CPU threads
    num_threads: int = 1


def training_dataset(train_config: dict, checkpoint: str) -> DatasetConfig:
    """The dataset a checkpoint was trained on, from its ``train_config.json``."""
    saved = train_config.get("dataset")
    if not isinstance(saved, dict) or not (saved.get("root") or saved.get("repo_id")):
        raise CheckpointError(
            f"{checkpoint} does not say which dataset it was trained on (no train_config.json dataset); "
            "pass --dataset.root=..."
        )
    fields = {f.name for f in dataclasses.fields(DatasetConfig)}
    return DatasetConfig(**{k: v for k, v in saved.items() if k in fields})


def refit(cfg: RefitConfig) -> dict[str, dict[str, float]]:
    """Refit the checkpoint's trace probes (switching them on if it had none); returns the CV report.

    Raises:
        CheckpointError: If the checkpoint is not a local captioner checkpoint with joints and tag heads.
        DatasetFormatError: If the dataset is missing or lacks robodesc features.
    """
    torch.set_num_threads(cfg.num_threads)
    folder = Path(resolve_checkpoint(cfg.checkpoint))
    if not folder.is_dir():
        raise CheckpointError(f"--checkpoint {cfg.checkpoint}: refitting needs a local checkpoint folder.")
    model, train_config = load_checkpoint(folder)
    config = model.config
    if getattr(model, "name", None) != "captioner" or not (config.uses_joints and config.uses_tag_head):
        raise CheckpointError(
            f"{cfg.checkpoint} holds no captioner with the joint trace and tag heads: it has no trace probes."
        )
    dataset = cfg.dataset or training_dataset(train_config, cfg.checkpoint)
    index = EpisodeIndex.load(dataset)
    if not config.uses_trace_probe:  # trained before the probes existed (or with them off): switch them on
        fields = {"trace_probe": True, "tag_tasks": config.tag_tasks or tag_tasks_of(index.tags)}
        new = type(model)(dataclasses.replace(config, **fields), model.vocab)
        missing, unexpected = new.load_state_dict(model.state_dict(), strict=False)
        if unexpected or any(".trace_probe." not in k for k in missing):
            raise CheckpointError(f"{cfg.checkpoint}: its weights do not fit a captioner with trace probes.")
        model = new.eval()
    sampling = JointSampling(train_config.get("joint_sampling", JointSampling.RESAMPLE))
    traces = torch.stack(
        [resample_joints(index.joints(i), config.n_joint_steps, sampling) for i in range(len(index))]
    )
    report = fit_trace_probes(model, traces, index.tags) or {}
    staging = folder / ".refit"
    shutil.rmtree(staging, ignore_errors=True)
    model.save_pretrained(staging)
    # each replaced atomically (the sha256 of the new weights with them); the trained weights are unchanged
    for name in (WEIGHTS_FILE, CONFIG_FILE, CHECKSUMS_FILE):
        os.replace(staging / name, folder / name)
    shutil.rmtree(staging, ignore_errors=True)
    logger.info(
        "Trace probes of %s refitted on %s (%d episodes): %s",
        *(folder, dataset.name, len(index), format_probe_report(report)),
    )
    return report


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``python -m robodesc.refit_probe --help``)."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        try:
            cfg = draccus.parse(RefitConfig, args=argv)
        except draccus.utils.ParsingError as e:
            raise (e.__cause__ if isinstance(e.__cause__, ValueError) else ValueError(str(e))) from None
        refit(cfg)
    except (CheckpointError, ValueError, FileNotFoundError) as e:
        logger.error("%s", e)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
