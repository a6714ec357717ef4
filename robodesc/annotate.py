r"""Annotate a dataset's episodes offline: a sentence, its tags and a confidence for each, from a checkpoint.

    python -m robodesc.annotate --checkpoint=outputs/captioner/checkpoints/last \
        --dataset.root=data/rollouts [--output_root=data/rollouts_annotated | --in_place=true]

Every episode is captioned with the inputs ``describe`` gives the model (``robodesc.inference``), by beam
search (the model's width, 5): the sentence, its tags by the inverse engine
(``dataset_builder.language.inverse``) and a confidence (the geometric mean of its tokens' probabilities).
They are written into a new dataset (default ``<root>_annotated``) or, with ``--in_place``, into the
dataset itself, as ``robodesc.annotate_write`` says; either way the target changes in one rename at the
end. The dataset's tags and captions may be absent (an unlabeled rollout): only the state is needed, and
the frames for a model that reads images. Predictions are journaled beside the target as they are made,
so a rerun after a crash goes on where it stopped, and a rerun on an annotated target skips the episodes
it has (from the same checkpoint).
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import logging
import multiprocessing
import shutil
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import draccus
import torch
from tqdm import tqdm

from dataset_builder.cli import cli_main
from dataset_builder.features import OBS_STATE
from dataset_builder.language.inverse import parse
from robodesc import annotate_write as W
from robodesc.constants import BATCH_IMAGES, BATCH_REGIONS
from robodesc.data import DatasetConfig, EpisodeIndex, JointSampling
from robodesc.data.video import close_decoders
from robodesc.evaluate import CheckpointError, load_checkpoint, resolve_checkpoint
from robodesc.inference import caption_batch, make_batch
from robodesc.run_options import RunOptions

logger = logging.getLogger(__name__)


class AnnotateError(ValueError):
    """Bad annotator input: the message names it."""


@dataclass
class AnnotateConfig(RunOptions):
    """Configuration of ``python -m robodesc.annotate`` (each field is documented by the comment above it)."""

    # Checkpoint folder, training output_dir or Hub model id
    checkpoint: str | None = None
    # The dataset to annotate (--dataset.root=DIR)
    dataset: DatasetConfig | None = None
    # Where the annotated dataset goes (default: <root>_annotated); not with --in_place
    output_root: str | None = None
    # Write the annotations into the dataset itself (atomic: one rename at the end)
    in_place: bool = False
    # Episodes per batch (backbone and beam search run on a whole batch)
    batch_size: int = 32
    # Beam width (default: the model's, 5)
    beam_size: int | None = None
    # Processes predicting batches side by side (each loads the model); 1: this process alone
    workers: int = 2

    def __post_init__(self) -> None:
        if self.checkpoint is None:
            raise ValueError("Give --checkpoint=DIR (a robodesc checkpoint).")
        if self.dataset is None or self.dataset.root is None:
            raise ValueError("Give --dataset.root=DIR (a local LeRobotDataset).")
        if self.in_place and self.output_root is not None:
            raise ValueError("Give either --output_root=DIR or --in_place=true, not both.")
        if min(self.batch_size, self.num_threads, self.workers) < 1:
            raise ValueError(
                f"`batch_size`, `num_threads` and `workers` must be >= 1. "
                f"Got {self.batch_size}, {self.num_threads}, {self.workers}."
            )

    @property
    def target(self) -> Path:
        """The folder that ends up holding the annotated dataset."""
        root = Path(self.dataset.root).absolute()
        if self.in_place:
            return root
        if self.output_root:
            return Path(self.output_root).absolute()
        return root.with_name(root.name + "_annotated")


@dataclass
class AnnotateSummary:
    """What a run did: the target, episodes predicted now and skipped (annotated before)."""

    target: Path
    predicted: int
    skipped: int

    def report(self) -> str:
        """One line for the terminal."""
        return f"annotated {self.target}: {self.predicted} episodes predicted, {self.skipped} already done"


def checkpoint_id(path: str) -> str:
    """A fingerprint of a checkpoint's files (16 hex digits): a rerun skips only what this model made."""
    source = Path(resolve_checkpoint(path))
    h = hashlib.sha256()
    if not source.is_dir():  # a Hub id: its name
        h.update(str(path).encode())
    for f in sorted(source.iterdir()) if source.is_dir() else []:
        if f.is_file() and f.suffix in (".json", ".safetensors"):
            h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def check_target(cfg: AnnotateConfig) -> None:
    """Refuses an ``--output_root`` that holds something other than an annotation of this dataset.

    Raises:
        AnnotateError: Naming the folder.
    """
    target, source = cfg.target, Path(cfg.dataset.root).absolute()
    if cfg.in_place or not target.exists():
        return
    if not target.is_dir():
        raise AnnotateError(f"--output_root {target} is a file; choose a new folder.")
    if not any(target.iterdir()):
        target.rmdir()  # an empty folder: ours to fill
        return
    try:
        prov = json.loads((target / "meta" / W.ANNOTATION_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        prov = {}
    if prov.get("format") != W.FORMAT or prov.get("source") != str(source):
        raise AnnotateError(
            f"--output_root {target} exists and is not an annotation of {source} (no "
            f"meta/{W.ANNOTATION_FILE} naming it); choose a new folder. Nothing was changed."
        )


class Annotator:
    """A loaded model and the episodes of a dataset, captioned a batch at a time.

    Args:
        model: The captioner (eval mode, with its vocabulary).
        train_config: Its ``train_config.json`` (the joint sampling it was trained with).
        index: The dataset's episodes.
        beam_size: Beam width (None: the model's).
    """

    def __init__(self, model, train_config: dict, index: EpisodeIndex, beam_size: int | None = None) -> None:
        self.model, self.index, self.beam_size = model, index, beam_size
        self.sampling = JointSampling(train_config.get("joint_sampling", JointSampling.RESAMPLE))
        self.reads_frames = any(k in model.config.input_keys for k in (BATCH_REGIONS, BATCH_IMAGES))
        if self.reads_frames and not index.has_video:
            raise AnnotateError(f"{model.config.label} reads images; dataset {index.root} has no camera.")

    def read(self, i: int) -> tuple[torch.Tensor | None, torch.Tensor]:
        """(frames (2, 3, H, W) uint8 or None, (T, 14) trace) of episode position ``i``."""
        return (self.index.frames(i) if self.reads_frames else None), self.index.joints(i)

    def warm(self) -> None:
        """Builds what a first batch builds (the backbone's trace, the scene geometry), before a fork."""
        make_batch(self.model, [self.read(0)], self.sampling, self.index.fps)

    def predict(self, positions: list[int], raw: list[tuple] | None = None) -> list[dict]:
        """The prediction lines of episode positions ``positions`` (``raw``: what ``read`` gave for them)."""
        raw = raw if raw is not None else [self.read(i) for i in positions]
        batch = make_batch(self.model, raw, self.sampling, self.index.fps)
        caps = caption_batch(self.model, batch, beam_size=self.beam_size)
        return [
            {"episode_index": self.index.episode_ids[i], "sentence": s, "tags": parse(s), "confidence": c}
            for i, s, c in zip(positions, caps.sentences, caps.confidence, strict=True)
        ]


_WORKER: dict[str, Annotator] = {}  # a worker process's own annotator (a forked one: its parent's)


def _worker_init(cfg: AnnotateConfig) -> None:
    torch.set_num_threads(cfg.num_threads)
    if "annotator" in _WORKER:  # forked: the model and all inherited, but not the parent's open videos
        close_decoders()
        return
    model, train_config = load_checkpoint(cfg.checkpoint)
    index = EpisodeIndex.load(cfg.dataset, required=(OBS_STATE,))
    _WORKER["annotator"] = Annotator(model, train_config, index, cfg.beam_size)


def _worker_predict(positions: list[int]) -> list[dict]:
    return _WORKER["annotator"].predict(positions)


@contextlib.contextmanager
def _predictor(cfg: AnnotateConfig, annotator: Annotator, n_batches: int) -> Iterator[Callable]:
    """``predict(batches)`` -> each batch's predictions, in order: here, or in ``cfg.workers`` processes.

    With one thread each, the workers are forked once this process holds all a batch needs (the model,
    the backbone's trace, the scene geometry: seconds to build), and start at once. With more, they are
    spawned and load the model themselves (OpenMP hangs in a forked child that starts several threads):
    worth it only when there are more batches than workers.
    """
    workers = min(cfg.workers, n_batches)
    if workers <= 1:
        yield lambda batches: map(annotator.predict, batches)
        return
    fork = cfg.num_threads == 1
    if fork:
        annotator.warm()
        _WORKER["annotator"] = annotator
    ctx = multiprocessing.get_context("fork" if fork else "spawn")
    try:
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init, initargs=(cfg,)) as pool:
            if fork:  # every worker forked now, before this process starts other threads (tqdm's)
                pool.submit(int).result()
            yield lambda batches: pool.map(_worker_predict, batches)
    finally:
        _WORKER.pop("annotator", None)


def annotate(cfg: AnnotateConfig) -> AnnotateSummary:
    """Annotate ``cfg.dataset`` into ``cfg.target`` (module docstring).

    Raises:
        CheckpointError: Not a robodesc checkpoint.
        DatasetFormatError: The dataset is missing or not a LeRobotDataset with a state.
        AnnotateError: The output folder is someone else's, or the model needs frames the dataset lacks.
    """
    torch.set_num_threads(cfg.num_threads)
    source, target = Path(cfg.dataset.root).absolute(), cfg.target
    index = EpisodeIndex.load(cfg.dataset, required=(OBS_STATE,))
    check_target(cfg)
    model, train_config = load_checkpoint(cfg.checkpoint)
    annotator = Annotator(model, train_config, index, cfg.beam_size)
    ckpt = checkpoint_id(cfg.checkpoint)
    work = target.with_name(target.name + ".annotating")
    journal = work / W.JOURNAL_FILE
    done = {
        e: line
        for e, line in {**W.read_journal(target / "meta" / W.JOURNAL_FILE), **W.read_journal(journal)}.items()
        if line.get("checkpoint") == ckpt
    }
    wanted = set(index.episode_ids)
    todo = [i for i, e in enumerate(index.episode_ids) if e not in done]
    skipped = len(wanted) - len(todo)
    batches = [todo[s : s + cfg.batch_size] for s in range(0, len(todo), cfg.batch_size)]
    with _predictor(cfg, annotator, len(batches)) as predict:  # before the bar starts its thread
        bar = tqdm(total=len(todo), desc="annotate", unit="ep", disable=not cfg.progress)
        for preds in predict(batches):  # in order, as each batch is done
            lines = [{**p, "checkpoint": ckpt} for p in preds]
            W.append_journal(journal, lines)
            done.update((line["episode_index"], line) for line in lines)
            bar.update(len(lines))
    bar.close()
    already = W.read_journal(target / "meta" / W.JOURNAL_FILE)
    if target.is_dir() and all(already.get(e, {}).get("checkpoint") == ckpt for e in wanted):
        shutil.rmtree(work, ignore_errors=True)  # nothing new: the target holds every prediction
        return AnnotateSummary(target, len(todo), skipped)
    stage = work / "stage"
    W.stage_copy(source, stage)
    W.apply(stage, {e: done[e] for e in wanted}, provenance(cfg, model, ckpt, source, len(wanted)))
    W.commit(stage, target)
    shutil.rmtree(work, ignore_errors=True)
    return AnnotateSummary(target, len(todo), skipped)


def provenance(cfg: AnnotateConfig, model, ckpt: str, source: Path, n: int) -> dict:
    """The ``meta/robodesc_annotation.json`` of an annotated dataset."""
    from importlib.metadata import version

    return {
        "format": W.FORMAT,
        "source": str(source),
        "checkpoint": str(cfg.checkpoint),
        "checkpoint_id": ckpt,
        "model": model.config.label,
        "beam_size": cfg.beam_size or model.config.beam_size,
        "episodes": n,
        "style": W.PREDICTED_STYLE,
        "features": [W.PREDICTED_TAGS, W.PREDICTED_CONFIDENCE],
        "confidence": "geometric mean of the beam's token probabilities (<eos> included)",
        "time": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "versions": {p: version(p) for p in ("robodesc", "lerobot", "torch")},
    }


@cli_main(CheckpointError, ValueError, OSError)
def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``python -m robodesc.annotate --help``)."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg = draccus.parse(AnnotateConfig, args=argv)  # bad flags: one line from cli_main
    summary = annotate(cfg)
    sys.stdout.write(summary.report() + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
