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
    before step 1: joint statistics and the trace probes (robodesc.models.trace_probe) fitted on the
          training traces (a resumed run loads them from its checkpoint)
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
from dataclasses import dataclass, field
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
    CaptionChoice,
    CaptionDataset,
    DataNeeds,
    DatasetConfig,
    EpisodeIndex,
    EpochBatchSampler,
    JointSampling,
    Vocabulary,
    build_vocabulary,
    collate,
    to_device,
)
from robodesc.evaluate import predict
from robodesc.metrics import compute_tag_metrics
from robodesc.models import ModelConfig, RobodescModel, make_model
from robodesc.models.captioner import CaptionerConfig
from robodesc.models.normalize import fit_joint_normalizers, fit_task_normalizers
from robodesc.models.tag_head import encode_tag_targets, tag_classes_of, tag_tasks_of
from robodesc.models.trace_probe import fit_trace_probes, format_probe_report

logger = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    """Configuration of ``python -m robodesc.train``.

    Attributes:
        dataset: Training dataset (local ``--dataset.root`` or ``--dataset.repo_id``).
        val_dataset: Validation dataset (e.g. the test split, recorded with ``--split test``); if unset,
            the last ``val_fraction`` of the training episodes are held out.
        val_fraction: Share of training episodes held out for validation when ``val_dataset`` is unset.
        model: Model config (``--model.type=captioner`` is the default; e.g. ``--model.modality=control``).
        output_dir: Where checkpoints and ``train_config.json`` go.
        captions: Sentences per episode used as samples: "all" (canonical + 4 paraphrases, 5 samples per
            episode and epoch), "canonical" or "paraphrases".
        joint_sampling: "resample" (interpolate to ``model.n_joint_steps``) or "pad" (repeat the last state).
        min_word_freq: Words rarer than this in the training captions map to ``<unk>``.
        steps: Total optimizer steps; overrides ``epochs`` when set.
        epochs: Passes over the training samples (used when ``steps`` is unset).
        batch_size: Samples per step and process.
        lr: Peak learning rate (AdamW; thesis Adam 1e-3).
        lr_schedule: "constant" or "cosine" (decay to ``min_lr`` at the last step).
        warmup_steps: Linear warm-up steps.
        min_lr: Final learning rate of the cosine schedule.
        weight_decay: AdamW weight decay on matrices (0 = the thesis' Adam).
        grad_clip: Gradient-norm clip (0 disables).
        seed: Seed of initialisation, data order and dropout.
        eval_every: Validate every this many steps (and at the end); 0 disables.
        val_max_episodes: At most this many validation episodes per validation (None: all).
        val_batch_size: Episodes per batch during validation.
        save_every: Checkpoint every this many steps (and at the end).
        log_every: Log training metrics every this many steps.
        num_threads: torch CPU threads per process (1 is fastest on a shared machine).
        num_workers: DataLoader worker processes (items are cheap: 0 is usually best).
        device: "auto" (GPU if available), "cpu" or "cuda".
        resume: Continue ``output_dir/checkpoints/last``.
        progress: Show progress bars.
    """

    # Training dataset: --dataset.root=DIR or --dataset.repo_id=ID
    dataset: DatasetConfig
    # Validation dataset (default: hold out `val_fraction` of the training episodes)
    val_dataset: DatasetConfig | None = None
    # Share of training episodes held out when no val_dataset is given
    val_fraction: float = 0.1
    # Model config, e.g. --model.hidden=512 --model.modality=control
    model: ModelConfig = field(default_factory=CaptionerConfig)
    # Output folder of checkpoints
    output_dir: str = "outputs/captioner"
    # Training sentences per episode: all (5) | canonical | paraphrases
    captions: CaptionChoice = CaptionChoice.ALL
    # Joint trace to fixed length: resample | pad
    joint_sampling: JointSampling = JointSampling.RESAMPLE
    # Words seen fewer times in the training captions become <unk>
    min_word_freq: int = 1
    # Total optimizer steps (overrides epochs)
    steps: int | None = None
    # Passes over the training samples when steps is unset
    epochs: int = 20
    # Samples per step and process
    batch_size: int = 32
    # Peak learning rate
    lr: float = 1e-3
    # Learning-rate schedule: constant | cosine
    lr_schedule: str = "cosine"
    # Linear warm-up steps
    warmup_steps: int = 100
    # Final learning rate of the cosine schedule
    min_lr: float = 1e-5
    # AdamW weight decay on matrices
    weight_decay: float = 0.0
    # Gradient-norm clipping (0 = off)
    grad_clip: float = 5.0
    # Seed of initialisation, data order and dropout
    seed: int = 0
    # Validation interval in steps (0 = never)
    eval_every: int = 500
    # Validation episodes per validation (None = all)
    val_max_episodes: int | None = 500
    # Validation batch size (episodes)
    val_batch_size: int = 64
    # Checkpoint interval in steps
    save_every: int = 1000
    # Logging interval in steps
    log_every: int = 50
    # torch CPU threads per process
    num_threads: int = 1
    # DataLoader workers
    num_workers: int = 0
    # auto | cpu | cuda
    device: str = "auto"
    # Continue from output_dir/checkpoints/last
    resume: bool = False
    # Show progress bars
    progress: bool = True

    def __post_init__(self) -> None:
        self.captions = CaptionChoice(self.captions)
        self.joint_sampling = JointSampling(self.joint_sampling)
        for name in ("batch_size", "epochs", "num_threads", "log_every", "save_every", "val_batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"`{name}` must be a positive integer. Got {value!r}.")
        for name in ("steps", "val_max_episodes"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ValueError(f"`{name}` must be a positive integer or None. Got {value!r}.")
        for name in ("eval_every", "warmup_steps", "num_workers", "min_word_freq"):
            if getattr(self, name) < 0:
                raise ValueError(f"`{name}` must be >= 0. Got {getattr(self, name)!r}.")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"`val_fraction` must be in [0, 1). Got {self.val_fraction!r}.")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"`lr_schedule` must be 'constant' or 'cosine'. Got {self.lr_schedule!r}.")
        if not (self.lr > 0 and 0 <= self.min_lr <= self.lr):
            raise ValueError(
                f"Need lr > 0 and 0 <= min_lr <= lr. Got lr={self.lr!r}, min_lr={self.min_lr!r}."
            )
        if self.grad_clip < 0 or self.weight_decay < 0:
            raise ValueError(
                f"`grad_clip` and `weight_decay` must be >= 0. Got {self.grad_clip}, {self.weight_decay}."
            )
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"`device` must be 'auto', 'cpu' or 'cuda'. Got {self.device!r}.")


@dataclass
class TrainResult:
    """What ``train`` returns.

    Attributes:
        checkpoint: The last checkpoint folder (load it with ``from_pretrained`` or ``robodesc.evaluate``).
        step: Steps done.
        train_loss: Mean training loss of the last logging window.
        val: Validation metrics of the last validation (tag metrics in percent, ``val_loss``), if any.
        history: Every validation, as ``{"step": ..., **metrics}``.
    """

    checkpoint: Path
    step: int
    train_loss: float
    val: dict | None = None
    history: list[dict] = field(default_factory=list)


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
    """The training episodes and the validation episodes (a separate dataset, or a held-out tail)."""
    train_index = EpisodeIndex.load(cfg.dataset)
    if cfg.val_dataset is not None:
        val_index = EpisodeIndex.load(cfg.val_dataset)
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
    vocab = build_vocabulary(train_index, max(1, cfg.min_word_freq))
    needs = DataNeeds.of(dataclasses.replace(cfg.model, vocab_size=len(vocab)))
    train_set = CaptionDataset(train_index, needs, vocab, cfg.captions, cfg.joint_sampling, progress=progress)
    val_set = None
    if val_index is not None:
        val_set = CaptionDataset(
            val_index, needs, vocab, joint_sampling=cfg.joint_sampling, per_episode=True, progress=progress
        )
    return train_set, val_set, vocab


def model_config_for_data(config: ModelConfig, vocab: Vocabulary, train_set: CaptionDataset) -> ModelConfig:
    """The model config with what the training data decides: vocabulary size and tag classes (tag heads)."""
    fields = {"vocab_size": len(vocab)}
    if getattr(config, "tag_head", False) and config.tag_classes is None:
        fields["tag_classes"] = tag_classes_of(train_set.index.tags)
    if getattr(config, "tag_head", False) and config.tag_tasks is None:  # captioner config only
        fields["tag_tasks"] = tag_tasks_of(train_set.index.tags)
    return dataclasses.replace(config, **fields)


def action_indices(config: ModelConfig, train_set: CaptionDataset) -> torch.Tensor | None:
    """(N_episodes,) each training episode's action as an index into the model's "action" tag classes.

    None when the model has no such classes (no tag heads): then it has no per-task normalizer to fit.
    """
    actions = (getattr(config, "tag_classes", None) or {}).get("action")
    if not actions:
        return None
    return encode_tag_targets(train_set.index.tags, {"action": actions}, torch.device("cpu"))[:, 0]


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
    is_main, rank, world = accelerator.is_main_process, accelerator.process_index, accelerator.num_processes
    resume_from = prepare_run(cfg)
    with accelerator.main_process_first():  # the main process builds the feature caches, the others read them
        train_set, val_set, vocab = build_data(cfg, progress=is_main and cfg.progress)
    cfg = dataclasses.replace(cfg, model=model_config_for_data(cfg.model, vocab, train_set))
    torch.manual_seed(cfg.seed)
    model = make_model(cfg.model, vocab)
    optimizer = model.configure_optimizers(lr=cfg.lr, weight_decay=cfg.weight_decay)
    step = 0
    if resume_from is not None:
        check_resumable(resume_from, cfg, vocab)
        step = load_training_state(resume_from, model, optimizer, accelerator)
        logger.info("Resumed %s at step %d", resume_from, step)
    else:
        traces = train_set.joint_traces()
        if fit_joint_normalizers(model, traces):
            logger.info("Joint statistics fitted on %d training episodes", len(train_set.index))
        tasks = action_indices(cfg.model, train_set)
        if tasks is not None and fit_task_normalizers(model, traces, tasks):
            logger.info("Per-task joint statistics fitted on the same episodes")
        probes = fit_trace_probes(model, traces, train_set.index.tags)
        if probes is not None:
            logger.info("Trace probes fitted (5-fold cross-validated): %s", format_probe_report(probes))
        torch.manual_seed(cfg.seed + 1 + rank)  # dropout masks: reproducible, different per process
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
        epoch, start = divmod(step, per_epoch)
        sampler = EpochBatchSampler(len(train_set), cfg.batch_size, cfg.seed, epoch, start, rank, world)
        # A fixed generator keeps the DataLoader from drawing on the global RNG (dropout's), for resumability.
        generator = torch.Generator().manual_seed(cfg.seed)
        loader = DataLoader(
            train_set,
            batch_sampler=sampler,
            collate_fn=collate,
            num_workers=cfg.num_workers,
            generator=generator,
        )
        for batch in loader:
            lr = get_lr(step, cfg, total)
            batch = to_device(batch, accelerator.device)
            metrics = update_step(model, optimizer, batch, lr, cfg.grad_clip, accelerator)
            step += 1
            window.append(metrics["loss"])
            bar.update(1)
            if step % cfg.log_every == 0 or step == total:
                last_loss, window = sum(window) / len(window), []
                rate = (step - start_step) * cfg.batch_size * world / (time.perf_counter() - t0)
                bar.set_postfix(loss=f"{last_loss:.3f}", lr=f"{lr:.1e}")
                if is_main:
                    tag_acc = f" tag_acc {metrics['tag_acc']:.3f}" if "tag_acc" in metrics else ""
                    logger.info(
                        "step %d/%d loss %.4f token_acc %.3f%s lr %.2e grad_norm %.2f %.1f samples/s",
                        *(step, total, last_loss, metrics["token_acc"], tag_acc),
                        *(lr, metrics["grad_norm"], rate),
                    )
            if val_set is not None and cfg.eval_every and (step % cfg.eval_every == 0 or step == total):
                if is_main:
                    val = validate(raw_model, val_set, cfg.val_batch_size)
                    history.append({"step": step, **val})
                    bar.set_postfix(loss=f"{last_loss:.3f}", val_all=f"{val['all']:.1f}")
                    logger.info(
                        "step %d validation: All %.2f%% val_loss %.4f, e.g. %r",
                        step,
                        val["all"],
                        val["val_loss"],
                        val["example"],
                    )
                accelerator.wait_for_everyone()
            if step % cfg.save_every == 0 or step == total:
                save_checkpoint(
                    checkpoint_dir(cfg.output_dir, step), raw_model, optimizer, step, cfg, accelerator
                )
            if step >= total:
                break
    bar.close()
    accelerator.wait_for_everyone()
    accelerator.end_training()
    return TrainResult(checkpoint_dir(cfg.output_dir, step), step, last_loss, val, history)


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
