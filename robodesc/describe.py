r"""Describe one episode in one sentence, with a per-word confidence from the stochastic forward pass.

    python -m robodesc.describe --checkpoint=outputs/captioner/checkpoints/last \
        --dataset.root=data/robodesc_test --episode=3

    # or from files: two images (PNG/JPEG) and a (T, 14) joint trace (.npy, .csv or .json)
    python -m robodesc.describe --checkpoint=... --start_image=a.png --end_image=b.png --joints=trace.npy

    # or step by step: the episode's recorded subtask rows with their start times (no model)
    python -m robodesc.describe --steps=true --dataset.root=data/robodesc_test --episode=3

The sentence is decoded by beam search (width 5 by default); then the network runs ``n_passes`` times with
only dropout active, teacher-forced on that sentence (thesis §4.6), and each word's confidence is the mean
probability the passes give it (± their standard deviation).
"""

from __future__ import annotations

import json
import logging
import sys
from dataclasses import dataclass
from pathlib import Path

import draccus
import numpy as np
import torch
from torch import Tensor

from dataset_builder.cli import cli_main
from robodesc.data import DatasetConfig, EpisodeIndex, JointSampling
from robodesc.evaluate import CheckpointError, load_checkpoint
from robodesc.inference import caption_batch, make_inputs
from robodesc.models import RobodescModel

logger = logging.getLogger(__name__)


@dataclass
class DescribeConfig:
    """Configuration of ``python -m robodesc.describe``.

    Attributes:
        checkpoint: Checkpoint folder, training ``output_dir`` or Hub model id (not needed with ``steps``).
        dataset: Dataset holding the episode (``--dataset.root``); unset when describing files.
        episode: Episode index within the dataset.
        start_image: First frame (image file), instead of a dataset episode.
        end_image: Last frame (image file).
        joints: Joint trace file: ``.npy`` or ``.csv`` (T rows of 14 values) or ``.json`` (list of lists).
        fps: Frame rate of the ``joints`` trace (the recorder's default is 5).
        strategy: "beam" or "greedy".
        beam_size: Beam width (default: the model's).
        n_passes: Stochastic forward passes (thesis 500).
        seed: Seed of the stochastic passes.
        num_threads: torch CPU threads.
        device: "cpu" or "cuda".
        steps: Print the episode's recorded subtask rows with their times instead of a sentence.
    """

    # Checkpoint folder, training output_dir or Hub model id (not needed with --steps)
    checkpoint: str | None = None
    # Dataset holding the episode
    dataset: DatasetConfig | None = None
    # Episode index in the dataset
    episode: int = 0
    # First frame as an image file (instead of a dataset episode)
    start_image: str | None = None
    # Last frame as an image file
    end_image: str | None = None
    # Joint trace file (.npy, .csv or .json; T x 14)
    joints: str | None = None
    # Frame rate of the --joints trace (a dataset episode's own rate is used otherwise)
    fps: float = 5.0
    # Decoding: beam | greedy
    strategy: str = "beam"
    # Beam width (default: the model's)
    beam_size: int | None = None
    # Stochastic forward passes
    n_passes: int = 500
    # Seed of the stochastic passes
    seed: int = 0
    # torch CPU threads
    num_threads: int = 1
    # cpu | cuda
    device: str = "cpu"
    # Print the episode's recorded subtask rows with their start times (no model)
    steps: bool = False

    def __post_init__(self) -> None:
        if self.steps and self.dataset is None:
            raise ValueError("--steps describes a dataset episode: give --dataset.root=DIR --episode=N.")
        if not self.steps and self.checkpoint is None:
            raise ValueError("Give --checkpoint=DIR (or --steps=true for the recorded steps).")
        from_files = any(x is not None for x in (self.start_image, self.end_image, self.joints))
        if from_files == (self.dataset is not None):
            raise ValueError(
                "Describe either a dataset episode (--dataset.root=DIR --episode=N) or files "
                "(--joints=FILE, and --start_image/--end_image for image models), not both or neither."
            )
        if self.episode < 0:
            raise ValueError(f"`episode` must be >= 0. Got {self.episode}.")
        if self.strategy not in ("beam", "greedy"):
            raise ValueError(f"`strategy` must be 'beam' or 'greedy'. Got {self.strategy!r}.")
        if self.n_passes < 1:
            raise ValueError(f"`n_passes` must be >= 1. Got {self.n_passes}.")


@dataclass
class Description:
    """A generated sentence with per-word confidence.

    Attributes:
        sentence: The sentence.
        words: Its tokens, ending with ``<eos>`` when the model ended the sentence.
        confidence: Mean probability of each token over the stochastic passes.
        std: Standard deviation of that probability.
        reference: The episode's canonical sentence, when it comes from a dataset.
    """

    sentence: str
    words: list[str]
    confidence: list[float]
    std: list[float]
    reference: str | None = None

    def format(self) -> str:
        """Human-readable: the sentence, then one ``word  confidence ± std`` line per token."""
        # An undertrained model may stop at once; say so rather than print an empty line.
        lines = [self.sentence or "(no words: the model ended the sentence at once)", ""]
        lines += [
            f"  {w:<14s} {c:.3f} ± {s:.3f}"
            for w, c, s in zip(self.words, self.confidence, self.std, strict=True)
        ]
        if self.reference is not None:
            lines += ["", f"reference: {self.reference}"]
        return "\n".join(lines) + "\n"


def read_joints(path: str | Path) -> Tensor:
    """Read a (T, D) joint trace from ``.npy``, ``.csv`` or ``.json``.

    Raises:
        ValueError: On another extension or a trace that is not 2-D.
    """
    path = Path(path)
    if path.suffix == ".npy":
        data = np.load(path)
    elif path.suffix == ".csv":
        data = np.loadtxt(path, delimiter=",", ndmin=2)
    elif path.suffix == ".json":
        data = np.asarray(json.loads(path.read_text()), dtype=np.float32)
    else:
        raise ValueError(f"--joints={path}: expected a .npy, .csv or .json file.")
    if data.ndim != 2:
        raise ValueError(f"--joints={path}: expected a (T, D) trace. Got shape {data.shape}.")
    return torch.as_tensor(data, dtype=torch.float32)


def read_image(path: str | Path) -> Tensor:
    """Read an RGB image file as (3, H, W) uint8."""
    from PIL import Image

    with Image.open(path) as img:
        return torch.from_numpy(np.asarray(img.convert("RGB")).copy()).permute(2, 0, 1)


def describe(
    cfg: DescribeConfig, loaded: tuple[RobodescModel, dict] | None = None, index: EpisodeIndex | None = None
) -> Description:
    """Describe the episode (or files) ``cfg`` names.

    Args:
        cfg: What to describe.
        loaded: The model and training config of ``cfg.checkpoint``, when loaded already (a warm caller).
        index: ``cfg.dataset`` indexed already.

    Raises:
        CheckpointError: If the checkpoint is not a robodesc checkpoint.
        DatasetFormatError: If the dataset is missing, lacks features or has no such episode.
        ValueError: On unreadable input files.
    """
    torch.set_num_threads(cfg.num_threads)
    model, train_config = loaded or load_checkpoint(cfg.checkpoint, cfg.device)
    sampling = JointSampling(train_config.get("joint_sampling", JointSampling.RESAMPLE))
    reference = None
    if cfg.dataset is not None:
        index = index or EpisodeIndex.load(cfg.dataset)
        if cfg.episode not in index.episode_ids:
            raise ValueError(
                f"Dataset {cfg.dataset.name} has no episode {cfg.episode} (it has {len(index)})."
            )
        i = index.episode_ids.index(cfg.episode)
        frames = index.frames(i) if index.has_video else None
        joints, reference, fps = index.joints(i), index.tasks[i], index.fps
    else:
        if cfg.joints is None:
            raise ValueError("Describing files needs --joints=FILE (a (T, 14) trace).")
        joints, fps = read_joints(cfg.joints), cfg.fps
        frames = None
        if cfg.start_image is not None and cfg.end_image is not None:
            frames = torch.stack([read_image(cfg.start_image), read_image(cfg.end_image)])
    batch = {k: v.to(cfg.device) for k, v in make_inputs(model, frames, joints, sampling, fps).items()}
    captions = caption_batch(model, batch, strategy=cfg.strategy, beam_size=cfg.beam_size)
    torch.manual_seed(cfg.seed)
    sfp = model.stochastic_forward(batch, n_passes=cfg.n_passes, tokens=captions.tokens)
    n = int(sfp.mask[0].sum())
    return Description(
        sentence=captions.sentences[0],
        words=[model.vocab.word_of(int(t)) for t in captions.tokens[0, :n]],
        confidence=sfp.mean_prob[0, :n].tolist(),
        std=sfp.var_prob[0, :n].sqrt().tolist(),
        reference=reference,
    )


def describe_steps(cfg: DescribeConfig) -> str:
    """The episode's canonical sentence, then one ``start time  subtask`` line per recorded step.

    Raises:
        DatasetFormatError: If the dataset is missing or lacks features.
        ValueError: If it has no such episode, or the episode no subtask rows.
    """
    index = EpisodeIndex.load(cfg.dataset)
    if cfg.episode not in index.episode_ids:
        raise ValueError(f"Dataset {cfg.dataset.name} has no episode {cfg.episode} (it has {len(index)}).")
    i = index.episode_ids.index(cfg.episode)
    rows = index.subtasks(i)
    if not rows:
        raise ValueError(
            f"Episode {cfg.episode} of {cfg.dataset.name} has no subtask rows (recorded without them)."
        )
    return "\n".join([index.tasks[i], "", *(f"{t:7.2f} s  {text}" for t, text in rows)]) + "\n"


@cli_main(CheckpointError, ValueError, OSError)
def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``python -m robodesc.describe --help``): prints the sentence and confidences."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg = draccus.parse(DescribeConfig, args=argv)  # bad flags: one line from cli_main
    try:
        text = describe_steps(cfg) if cfg.steps else describe(cfg).format()
    except (CheckpointError, ValueError, OSError) as e:
        logger.error("%s", e)
        return 2
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
