"""Configuration of ``python -m robodesc.train`` (``TrainConfig``) and what a run returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from robodesc.data import CaptionChoice, DatasetConfig, JointSampling
from robodesc.data.episodes import parse_pairs
from robodesc.models import ModelConfig
from robodesc.models.captioner import CaptionerConfig
from robodesc.run_options import RunOptions


@dataclass
class TrainConfig(RunOptions):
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
        hold_out: (task, held object) pairs whose training episodes are left out ("exchange:bottle"): a
            validation condition of its own for names never seen with a task (score the model on the
            validation split's episodes of those pairs, ``robodesc.evaluate --pairs``).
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
    # (task, held object) pairs left out of training, e.g. [exchange:bottle] (a validation condition)
    hold_out: list[str] = field(default_factory=list)
    # Validation batch size (episodes)
    val_batch_size: int = 64
    # Checkpoint interval in steps
    save_every: int = 1000
    # Logging interval in steps
    log_every: int = 50
    # DataLoader workers
    num_workers: int = 0
    # auto | cpu | cuda
    device: str = "auto"
    # Continue from output_dir/checkpoints/last
    resume: bool = False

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
        parse_pairs(self.hold_out, "hold_out")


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
