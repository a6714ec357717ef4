r"""Train the captioner on a robodesc LeRobotDataset.

    python -m robodesc.train --dataset.root=data/robodesc --val_dataset.root=data/robodesc_test \
        --output_dir=outputs/captioner --steps=5000

    # several processes (data-parallel, each takes its own batch_size samples of every global batch);
    # on CPU: torchrun-style processes through --multi_gpu, with --device=cpu (accelerate's plain `--cpu`
    # launcher starts ONE process unless it is given an mpirun hostfile):
    accelerate launch --multi_gpu --num_processes 2 -m robodesc.train --device=cpu --dataset.root=... \
        --output_dir=...

    # resume (same result as an uninterrupted run): the saved config plus --resume=true
    python -m robodesc.train --config_path=outputs/captioner/train_config.json --resume=true

Data flow::

    DatasetConfig --EpisodeIndex--> episodes --CaptionDataset(model's DataNeeds)--> 5 samples per episode
    before step 1: model.fit_data_statistics(training set), what the model reads off the data
          without gradients (a resumed run loads it from its checkpoint)
        (cached frozen-backbone regions beside the dataset) --EpochBatchSampler(seed, epoch)--> batches
    loop: lr(step) -> update_step (forward, backward, clip, AdamW step) -> log
          every eval_every: greedy decode of the validation episodes -> tag metric All
          every save_every: output_dir/checkpoints/<step>/ (model + training_state), `last` link

A checkpoint folder holds ``config.json``, ``model.safetensors``, ``tokenizer.json`` (the vocabulary, built
from the training captions) and ``train_config.json``, so ``CaptionerModel.from_pretrained(folder)`` loads
it; ``training_state/`` beside them holds the optimizer, the RNG state of every process and the step, which
together with the (seed, epoch)-determined data order make a resumed run bitwise equal to an uninterrupted
one.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

import draccus
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from dataset_builder.cli import cli_main
from robodesc.checkpoints import (
    check_resumable,
    checkpoint_dir,
    config_to_dict,
    load_training_state,
    prepare_run,
    save_checkpoint,
)
from robodesc.constants import TRAIN_CONFIG_FILE
from robodesc.data import (
    CaptionDataset,
    DataNeeds,
    EpisodeIndex,
    EpochBatchSampler,
    Vocabulary,
    build_vocabulary,
    collate,
    to_device,
)
from robodesc.data.episodes import parse_pairs
from robodesc.metrics import compute_tag_metrics
from robodesc.models import RobodescModel, make_model
from robodesc.predict import predict
from robodesc.provenance import LeakageError, check_trainable, overlap, training_data, write_training_data
from robodesc.train_config import TrainConfig, TrainResult

logger = logging.getLogger(__name__)

__all__ = ["TrainConfig", "TrainResult", "get_lr", "main", "train", "update_step", "validate"]


# -------------------------------------------------------------------------------------------- helpers
def get_lr(step: int, cfg: TrainConfig, total_steps: int) -> float:
    """Learning rate of (0-based) ``step``: linear warm-up, then constant or cosine decay to ``min_lr``."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    if cfg.lr_schedule == "constant":
        return cfg.lr
    progress = (step - cfg.warmup_steps) / max(1, total_steps - cfg.warmup_steps)
    return cfg.min_lr + 0.5 * (cfg.lr - cfg.min_lr) * (1.0 + math.cos(math.pi * min(1.0, progress)))


def update_step(model, optimizer, batch: dict, lr: float, grad_clip: float, accelerator) -> dict[str, float]:
    """Exactly one optimizer step (lerobot ``update_policy``): forward, backward, clip, step, zero grads.

    Returns:
        The model's scalars plus ``grad_norm`` and ``lr``.
    """
    for group in optimizer.param_groups:
        group["lr"] = lr
    model.train()
    loss, scalars = model(batch)
    accelerator.backward(loss)
    params = [p for p in model.parameters() if p.requires_grad]
    if grad_clip > 0:
        grad_norm = float(accelerator.clip_grad_norm_(params, grad_clip))
    else:
        grad_norm = float(torch.norm(torch.stack([p.grad.norm() for p in params if p.grad is not None])))
    optimizer.step()
    optimizer.zero_grad(set_to_none=True)
    return {**scalars, "grad_norm": grad_norm, "lr": lr}


@torch.no_grad()
def validate(model: RobodescModel, dataset: CaptionDataset, batch_size: int) -> dict:
    """Greedy-decode the validation episodes: tag metrics (percent) and teacher-forced ``val_loss``."""
    was_training = model.training
    model.eval()
    loader = DataLoader(dataset, batch_size=batch_size, collate_fn=collate)
    losses, weights = [], []
    for batch in loader:
        loss, scalars = model(to_device(batch, next(model.parameters()).device))
        losses.append(float(loss) * scalars["n_tokens"])
        weights.append(scalars["n_tokens"])
    predictions = predict(model, dataset, strategy="greedy", batch_size=batch_size, progress=False)
    model.train(was_training)
    tags = compute_tag_metrics(predictions, [dataset.index.tags[i] for i, _ in dataset.samples])
    scores = {k: v for k, v in tags.items() if not isinstance(v, dict) and k != "n"}
    return {"val_loss": sum(losses) / max(sum(weights), 1.0), **scores, "example": predictions[0]}


def split_indices(cfg: TrainConfig) -> tuple[EpisodeIndex, EpisodeIndex | None]:
    """The training episodes and the validation episodes (a separate dataset, or a held-out tail).

    Raises:
        ValueError: The training data is a generalization set, or the validation data shares its seeds.
    """
    train_index = EpisodeIndex.load(cfg.dataset)
    check_trainable(train_index)
    if cfg.hold_out:
        before = len(train_index)
        train_index = train_index.with_pairs(parse_pairs(cfg.hold_out, "hold_out"), keep=False)
        logger.info("Holding out %s: %d of %d training episodes left", cfg.hold_out, len(train_index), before)
    if cfg.val_dataset is not None:
        val_index = EpisodeIndex.load(cfg.val_dataset)
        shared = overlap(training_data(train_index), val_index.seeds)
        if shared:
            raise LeakageError(
                f"Validation data {cfg.val_dataset.name} shares {len(shared)} episodes with the training "
                f"data {cfg.dataset.name}; record it with --split val."
            )
    elif cfg.val_fraction > 0 and len(train_index) >= 2:
        n_val = max(1, round(cfg.val_fraction * len(train_index)))
        ids = train_index.episode_ids
        train_index, val_index = (
            train_index.with_episodes(ids[:-n_val]),
            train_index.with_episodes(ids[-n_val:]),
        )
        logger.info("Holding out the last %d training episodes for validation", n_val)
    else:
        val_index = None
    if val_index is not None and cfg.val_max_episodes and len(val_index) > cfg.val_max_episodes:
        val_index = val_index.with_episodes(val_index.episode_ids[: cfg.val_max_episodes])
    return train_index, val_index


def make_accelerator(cfg: TrainConfig):
    """An ``accelerate.Accelerator`` for this run (single process unless started by ``accelerate launch``)."""
    from accelerate import Accelerator

    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise ValueError("`device` is 'cuda' but no GPU is available.")
    accelerator = Accelerator(cpu=cfg.device == "cpu")
    if accelerator.num_processes == 1 and "MASTER_ADDR" in os.environ and "WORLD_SIZE" not in os.environ:
        # `accelerate launch --cpu --num_processes N` without an mpirun hostfile runs a single process.
        logger.warning(
            "Started by `accelerate launch` but running as ONE process. For N CPU processes use "
            "`accelerate launch --multi_gpu --num_processes N -m robodesc.train --device=cpu ...`."
        )
    return accelerator


# ---------------------------------------------------------------------------------------------- train
def build_data(cfg: TrainConfig, progress: bool) -> tuple[CaptionDataset, CaptionDataset | None, Vocabulary]:
    """Training samples, validation episodes and the vocabulary of the training captions."""
    train_index, val_index = split_indices(cfg)
    open_slots = bool(getattr(cfg.model, "open_slots", False))
    vocab = build_vocabulary(train_index, max(1, cfg.min_word_freq), open_slots=open_slots)
    needs = DataNeeds.of(dataclasses.replace(cfg.model, vocab_size=len(vocab)))
    train_set = CaptionDataset(train_index, needs, vocab, cfg.captions, cfg.joint_sampling, progress=progress)
    val_set = None
    if val_index is not None:
        val_set = CaptionDataset(
            val_index, needs, vocab, joint_sampling=cfg.joint_sampling, per_episode=True, progress=progress
        )
    return train_set, val_set, vocab


def log_start(
    cfg: TrainConfig, model: RobodescModel, train_set: CaptionDataset, total: int, world: int
) -> None:
    """Write ``train_config.json`` into ``output_dir`` and log what is about to run."""
    Path(cfg.output_dir).mkdir(parents=True, exist_ok=True)
    (Path(cfg.output_dir) / TRAIN_CONFIG_FILE).write_text(json.dumps(config_to_dict(cfg), indent=2) + "\n")
    per_epoch = EpochBatchSampler.batches_per_epoch(len(train_set), cfg.batch_size, world)
    logger.info(
        "Training %s (%d params) on %d samples (%d episodes): %d steps of %d x %d, %d steps per epoch",
        *(cfg.model.type, model.num_parameters(), len(train_set), len(train_set.index)),
        *(total, cfg.batch_size, world, per_epoch),
    )


def start_model(
    cfg: TrainConfig, vocab: Vocabulary, train_set: CaptionDataset, resume_from: Path | None, accelerator
) -> tuple[RobodescModel, torch.optim.Optimizer, int]:
    """The model, its optimizer and the first step: resumed from a checkpoint, or fresh.

    A fresh model has its data statistics fitted first (``RobodescModel.fit_data_statistics``).
    """
    torch.manual_seed(cfg.seed)
    model = make_model(cfg.model, vocab)
    optimizer = model.configure_optimizers(lr=cfg.lr, weight_decay=cfg.weight_decay)
    if resume_from is not None:
        check_resumable(resume_from, cfg, vocab)
        step = load_training_state(resume_from, model, optimizer, accelerator)
        logger.info("Resumed %s at step %d", resume_from, step)
        return model, optimizer, step
    model.fit_data_statistics(train_set)
    torch.manual_seed(cfg.seed + 1 + accelerator.process_index)  # dropout: reproducible, per process
    return model, optimizer, 0


def epoch_loader(
    cfg: TrainConfig, train_set: CaptionDataset, step: int, per_epoch: int, accelerator
) -> DataLoader:
    """The batches of the epoch that ``step`` falls in, from that step on (this process' share)."""
    epoch, start = divmod(step, per_epoch)
    sampler = EpochBatchSampler(
        len(train_set),
        cfg.batch_size,
        cfg.seed,
        epoch,
        start,
        accelerator.process_index,
        accelerator.num_processes,
    )
    # A fixed generator keeps the DataLoader from drawing on the global RNG (dropout's), for resumability.
    generator = torch.Generator().manual_seed(cfg.seed)
    return DataLoader(
        train_set, batch_sampler=sampler, collate_fn=collate, num_workers=cfg.num_workers, generator=generator
    )


def train(cfg: TrainConfig) -> TrainResult:
    """Train a captioner as ``cfg`` says; see the module docstring for the layout of ``output_dir``.

    Returns:
        The last checkpoint, steps done and the validation metrics (of the main process).

    Raises:
        FileExistsError: If ``output_dir`` holds checkpoints and ``resume`` is False.
        DatasetFormatError: If a dataset is missing or lacks robodesc features.
        ValueError: If a resumed checkpoint's model or vocabulary differs from this run.
    """
    torch.set_num_threads(cfg.num_threads)
    accelerator = make_accelerator(cfg)
    is_main, world = accelerator.is_main_process, accelerator.num_processes
    resume_from = prepare_run(cfg)
    with accelerator.main_process_first():  # the main process builds the feature caches, the others read them
        train_set, val_set, vocab = build_data(cfg, progress=is_main and cfg.progress)
    cfg = dataclasses.replace(cfg, model=cfg.model.for_training_data(len(vocab), train_set.index.tags))
    provenance = training_data(train_set.index)
    model, optimizer, step = start_model(cfg, vocab, train_set, resume_from, accelerator)
    model, optimizer = accelerator.prepare(model.to(accelerator.device), optimizer)
    raw_model = accelerator.unwrap_model(model)
    per_epoch = EpochBatchSampler.batches_per_epoch(len(train_set), cfg.batch_size, world)
    if per_epoch == 0:
        raise ValueError(
            f"Dataset {cfg.dataset.name} gives {len(train_set)} samples, fewer than one batch of "
            f"{cfg.batch_size} x {world} processes; lower --batch_size."
        )
    total = cfg.steps or cfg.epochs * per_epoch
    if is_main:
        log_start(cfg, raw_model, train_set, total, world)
    history, val, window, last_loss = [], None, [], float("nan")
    bar = tqdm(total=total, initial=step, desc="train", unit="step", disable=not (cfg.progress and is_main))
    t0, start_step = time.perf_counter(), step
    while step < total:
        for batch in epoch_loader(cfg, train_set, step, per_epoch, accelerator):
            lr = get_lr(step, cfg, total)
            metrics = update_step(
                model, optimizer, to_device(batch, accelerator.device), lr, cfg.grad_clip, accelerator
            )
            step += 1
            window.append(metrics["loss"])
            bar.update(1)
            if step % cfg.log_every == 0 or step == total:
                last_loss, window = sum(window) / len(window), []
                bar.set_postfix(loss=f"{last_loss:.3f}", lr=f"{lr:.1e}")
                if is_main:
                    rate = (step - start_step) * cfg.batch_size * world / (time.perf_counter() - t0)
                    log_step(step, total, last_loss, metrics, rate)
            if val_set is not None and cfg.eval_every and (step % cfg.eval_every == 0 or step == total):
                if is_main:
                    val = validate(raw_model, val_set, cfg.val_batch_size)
                    history.append({"step": step, **val})
                    bar.set_postfix(loss=f"{last_loss:.3f}", val_all=f"{val['all']:.1f}")
                    logger.info(
                        "step %d validation: All %.2f%% val_loss %.4f, e.g. %r",
                        *(step, val["all"], val["val_loss"], val["example"]),
                    )
                accelerator.wait_for_everyone()
            if step % cfg.save_every == 0 or step == total:
                folder = checkpoint_dir(cfg.output_dir, step)
                save_checkpoint(folder, raw_model, optimizer, step, cfg, accelerator)
                if is_main:
                    write_training_data(folder, provenance)
            if step >= total:
                break
    bar.close()
    accelerator.wait_for_everyone()
    accelerator.end_training()
    return TrainResult(checkpoint_dir(cfg.output_dir, step), step, last_loss, val, history)


def log_step(step: int, total: int, loss: float, metrics: dict[str, float], rate: float) -> None:
    """Log the training metrics of a logging window."""
    tag_acc = f" role_loss {metrics['role_loss']:.3f}" if "role_loss" in metrics else ""
    logger.info(
        "step %d/%d loss %.4f token_acc %.3f%s lr %.2e grad_norm %.2f %.1f samples/s",
        *(step, total, loss, metrics["token_acc"], tag_acc),
        *(metrics["lr"], metrics["grad_norm"], rate),
    )


@cli_main(ValueError, OSError)
def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``python -m robodesc.train --help``)."""
    main_process = int(os.environ.get("RANK", "0")) == 0  # other processes of `accelerate launch` log less
    logging.basicConfig(
        level=logging.INFO if main_process else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    cfg = draccus.parse(TrainConfig, args=argv)
    result = train(cfg)
    logger.info("Done: %d steps, last checkpoint %s", result.step, result.checkpoint)
    return 0


if __name__ == "__main__":
    sys.exit(main())
