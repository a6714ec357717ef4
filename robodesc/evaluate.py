r"""Evaluate a trained captioner on a dataset: tag metrics (thesis §4.2), caption metrics, figures.

    python -m robodesc.evaluate --checkpoint=outputs/captioner/checkpoints/last \
        --dataset.root=data/robodesc_test --output_dir=outputs/eval

Writes into ``output_dir``:

* ``results.json``: the eight tag metrics in percent (keys ``action, agent, direction, object, color,
  quantity, object_color, all``; None where no episode has the tag), the caption metrics of pycocoevalcap
  as fractions (``bleu1..bleu4, meteor, rouge_l, cider``; CIDEr-D on its x10 scale), counts and provenance;
* ``results.md``: the same numbers as tables in the layout of the thesis' Table 4.2;
* ``predictions.jsonl``: per episode the prediction, the references, the tags and which tags are right;
* ``figures/``: image attention per word (Fig. 4.2), per-word variance of the stochastic forward pass
  (Fig. 4.7) and the caption-metric bars (Fig. 4.4), as PNG.

The references of an episode are all its sentences (canonical + 4 paraphrases); decoding is beam search
of width ``beam_size`` (default: the model's, 5).
"""

from __future__ import annotations

import json
import logging
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import torch

from dataset_builder.cli import cli_main
from robodesc.constants import CONFIG_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE
from robodesc.data import CaptionDataset, DataNeeds, DatasetConfig, EpisodeIndex
from robodesc.data.episodes import JointSampling, parse_pairs
from robodesc.data.vocab import tokenize
from robodesc.evaluate_report import draw_figures, markdown_tables, write_predictions
from robodesc.metrics import (
    FAILURE_METRIC_KEYS,
    TAG_METRIC_KEYS,
    compute_tag_metrics,
    per_outcome_metrics,
    per_task_metrics,
    predicted_tag_accuracy,
)
from robodesc.models import MODELS, RobodescModel
from robodesc.models.pretrained import CHECKPOINT_FORMAT_KEY, read_checkpoint_config
from robodesc.predict import predict, predict_tags
from robodesc.provenance import check_no_leakage
from robodesc.run_options import RunOptions

logger = logging.getLogger(__name__)


class CheckpointError(ValueError):
    """A path that is not a robodesc checkpoint, or one whose parts do not fit together."""


@dataclass
class EvalConfig(RunOptions):
    """Configuration of ``python -m robodesc.evaluate``.

    Attributes:
        checkpoint: Checkpoint folder, a training ``output_dir`` (its ``checkpoints/last`` is used) or a Hub
            model id.
        dataset: Dataset to evaluate on (``--dataset.root`` or ``--dataset.repo_id``).
        output_dir: Where results and figures go.
        strategy: "beam" or "greedy".
        beam_size: Beam width (default: the model's, 5).
        batch_size: Episodes per decoding batch.
        max_episodes: Evaluate only the first this many episodes (None: all).
        caption_metrics: Compute BLEU/METEOR/ROUGE-L/CIDEr-D (needs Java).
        figures: Draw the figures.
        n_examples: Episodes shown in the attention and variance figures (one per task first).
        n_passes: Passes of the stochastic forward pass (thesis 500).
        seed: Seed of the stochastic forward pass.
        num_threads: torch CPU threads.
        device: "cpu" or "cuda".
        progress: Show progress bars.
        off: Decoding options of the model to switch off (``RobodescModel.decoding_options``, e.g.
            ``[trace_probe]`` for a captioner with fitted trace probes): an ablation on the same weights.
    """

    # Checkpoint folder, training output_dir, or Hub model id
    checkpoint: str
    # Dataset to evaluate on
    dataset: DatasetConfig
    # Output folder of results.json, results.md, predictions.jsonl and figures/
    output_dir: str = "outputs/eval"
    # Decoding: beam | greedy
    strategy: str = "beam"
    # Beam width (default: the model's)
    beam_size: int | None = None
    # Episodes per decoding batch
    batch_size: int = 64
    # Only the first N episodes (default: all)
    max_episodes: int | None = None
    # Only the episodes of these (task, held object) pairs, e.g. [exchange:bottle] (default: all)
    pairs: list[str] = field(default_factory=list)
    # Compute BLEU-1..4, METEOR, ROUGE-L, CIDEr-D (Java)
    caption_metrics: bool = True
    # Draw the PNG figures
    figures: bool = True
    # Episodes shown in the per-word figures
    n_examples: int = 2
    # Stochastic forward passes (thesis 500)
    n_passes: int = 500
    # Seed of the stochastic forward pass
    seed: int = 0
    # cpu | cuda
    device: str = "cpu"
    # Decoding options of the model to switch off, e.g. [trace_probe] (an ablation on the same weights)
    off: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.strategy not in ("beam", "greedy"):
            raise ValueError(f"`strategy` must be 'beam' or 'greedy'. Got {self.strategy!r}.")
        for name in ("batch_size", "n_passes", "num_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1. Got {getattr(self, name)!r}.")
        for name in ("beam_size", "max_episodes"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1 or None. Got {getattr(self, name)!r}.")
        if self.n_examples < 0:
            raise ValueError(f"`n_examples` must be >= 0. Got {self.n_examples!r}.")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"`device` must be 'cpu' or 'cuda'. Got {self.device!r}.")
        parse_pairs(self.pairs, "pairs")


# ------------------------------------------------------------------------------------------- loading
def resolve_checkpoint(path: str | Path) -> str:
    """A local checkpoint folder (a training ``output_dir`` means its last checkpoint) or a Hub id.

    Raises:
        CheckpointError: If a local path exists but holds no checkpoint, or does not exist and is no repo id.
    """
    p = Path(path)
    if p.is_dir():
        if (p / CONFIG_FILE).is_file():
            return str(p)
        last = p / "checkpoints" / "last"
        if (last / CONFIG_FILE).is_file():
            return str(last.resolve())
        raise CheckpointError(
            f"{path} is not a robodesc checkpoint: no {CONFIG_FILE} in it (nor checkpoints/last)."
        )
    if p.exists():
        raise CheckpointError(f"{path} is not a robodesc checkpoint: it is a file, not a checkpoint folder.")
    if str(path).count("/") == 1 and not str(path).startswith((".", "/", "~")):
        return str(path)  # a Hub repo id
    raise CheckpointError(f"Checkpoint {path} does not exist.")


def load_checkpoint(path: str | Path, device: str = "cpu") -> tuple[RobodescModel, dict]:
    """Load a model saved by ``robodesc.train`` and its training config.

    Args:
        path: Checkpoint folder, training output folder or Hub id (see ``resolve_checkpoint``).
        device: Where to put the model.

    Returns:
        The model in eval mode (with its vocabulary) and ``train_config.json`` as a dict ({} if absent).

    Raises:
        CheckpointError: If ``path`` is not a robodesc checkpoint, names an unknown model type, has no
            vocabulary or a vocabulary that does not fit the weights.
    """
    source = resolve_checkpoint(path)
    try:
        config = read_checkpoint_config(source)
    except (OSError, ValueError) as e:
        raise CheckpointError(f"{path} is not a robodesc checkpoint: {e}") from e
    if not isinstance(config, dict) or CHECKPOINT_FORMAT_KEY not in config:
        raise CheckpointError(
            f"{path} is not a robodesc checkpoint: {CONFIG_FILE} has no {CHECKPOINT_FORMAT_KEY!r}."
        )
    kind = config.get("type")
    if kind not in MODELS:
        raise CheckpointError(f"{path} holds a model of unknown type {kind!r}; known: {sorted(MODELS)}.")
    model_cls = MODELS[kind][1]
    try:
        model = model_cls.from_pretrained(source, map_location=device)
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        if "vocab" in str(e):
            raise CheckpointError(f"Vocabulary mismatch in checkpoint {path}: {e}") from e
        raise CheckpointError(f"Could not load checkpoint {path}: {e}") from e
    if model.vocab is None:
        raise CheckpointError(f"Checkpoint {path} has no {TOKENIZER_FILE}: it cannot turn ids into words.")
    train_config = {}
    train_file = Path(source) / TRAIN_CONFIG_FILE
    if train_file.is_file():
        train_config = json.loads(train_file.read_text(encoding="utf-8"))
    return model.to(device).eval(), train_config


def eval_dataset(
    model: RobodescModel,
    train_config: dict,
    dataset: DatasetConfig,
    max_episodes: int | None,
    progress: bool,
    pairs: list[str] = (),
) -> CaptionDataset:
    """One item per episode of ``dataset`` (of ``pairs`` only), prepared as the model was trained."""
    index = EpisodeIndex.load(dataset)
    if pairs:
        index = index.with_pairs(parse_pairs(list(pairs), "pairs"), keep=True)
    if max_episodes is not None and len(index) > max_episodes:
        index = index.with_episodes(index.episode_ids[:max_episodes])
    sampling = JointSampling(train_config.get("joint_sampling", JointSampling.RESAMPLE))
    ds = CaptionDataset(
        index, DataNeeds.of(model.config), joint_sampling=sampling, per_episode=True, progress=progress
    )
    sentences = (ds.token_sentence(k) for k in range(len(ds)))  # as the model writes them
    unknown = {w for s in sentences for w in tokenize(s)} - set(model.vocab.words)
    if unknown:
        logger.warning(
            "Dataset %s uses %d words the model never saw, e.g. %s",
            dataset.name,
            len(unknown),
            sorted(unknown)[:5],
        )
    return ds


def caption_scores(dataset: CaptionDataset, predictions: list[str]) -> dict[str, float]:
    """BLEU-1..4, METEOR, ROUGE-L and CIDEr-D of the predictions against every sentence of each episode."""
    from robodesc.metrics.caption import CaptionEvaluator

    keys = [str(dataset.index.episode_ids[i]) for i, _ in dataset.samples]
    gts = {key: dataset.index.captions(i) for key, (i, _) in zip(keys, dataset.samples, strict=True)}
    evaluator = CaptionEvaluator()
    try:
        return evaluator(gts, {key: [p] for key, p in zip(keys, predictions, strict=True)})
    finally:
        evaluator.close()


def evaluate(cfg: EvalConfig) -> dict:
    """Run the evaluation ``cfg`` describes; see the module docstring for what is written.

    Returns:
        The content of ``results.json``.

    Raises:
        CheckpointError: If the checkpoint is not a robodesc checkpoint.
        DatasetFormatError: If the dataset is missing or lacks robodesc features.
        ValueError: If ``cfg.off`` names an option the model does not have.
    """
    torch.set_num_threads(cfg.num_threads)
    model, train_config = load_checkpoint(cfg.checkpoint, cfg.device)
    off = sorted(model.check_off(cfg.off))
    dataset = eval_dataset(model, train_config, cfg.dataset, cfg.max_episodes, cfg.progress, cfg.pairs)
    check_no_leakage(resolve_checkpoint(cfg.checkpoint), dataset.index)
    predictions = predict(model, dataset, cfg.strategy, cfg.batch_size, cfg.beam_size, cfg.progress, off)
    tags = [dataset.index.tags[i] for i, _ in dataset.samples]
    tag_scores = compute_tag_metrics(predictions, tags)
    results: dict = {k: tag_scores[k] for k in TAG_METRIC_KEYS}
    results |= {k: tag_scores[k] for k in FAILURE_METRIC_KEYS if k in tag_scores}  # failures: outcome, phase
    if cfg.caption_metrics:
        results.update(caption_scores(dataset, predictions))
    answers = predict_tags(model, dataset, cfg.batch_size, off)
    results |= {
        "n_episodes": len(dataset),
        "tag_counts": tag_scores["counts"],
        "per_task": per_task_metrics(predictions, tags),
        "per_outcome": per_outcome_metrics(predictions, tags),  # {} without failures
        # The model's own tag answers (a model with tag heads): what the decoder could have said.
        "tag_head": None if answers is None else predicted_tag_accuracy(answers, tags),
        "checkpoint": str(cfg.checkpoint),
        "dataset": cfg.dataset.name,
        "strategy": cfg.strategy,
        "off": off,
        # What each decoding option that is on decided, e.g. the trace probes that answered
        "decoding": model.decoding_report(off),
        "beam_size": (cfg.beam_size or model.config.beam_size) if cfg.strategy == "beam" else 1,
        "model": model.config.label,
    }
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_predictions(out / "predictions.jsonl", dataset, predictions, tags)
    if cfg.figures:
        results["figures"] = draw_figures(
            *(model, dataset, results, out / "figures", cfg.n_examples, cfg.n_passes, cfg.seed),
            strategy=cfg.strategy,
            beam_size=cfg.beam_size,
            off=off,
        )
    (out / "results.md").write_text(markdown_tables(results, model.config.label), encoding="utf-8")
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    logger.info("All %.2f%% on %d episodes; results in %s", results["all"], len(dataset), out)
    return results


@cli_main(CheckpointError, ValueError, OSError)
def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``python -m robodesc.evaluate --help``)."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        try:
            cfg = draccus.parse(EvalConfig, args=argv)
        except draccus.utils.ParsingError as e:  # our own validation errors, not draccus' wrapper
            raise (e.__cause__ if isinstance(e.__cause__, ValueError) else ValueError(str(e))) from None
        results = evaluate(cfg)
    except (CheckpointError, ValueError, FileNotFoundError) as e:
        logger.error("%s", e)
        return 2
    sys.stdout.write(markdown_tables(results, results["model"]))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
