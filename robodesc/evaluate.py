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
from torch.utils.data import DataLoader
from tqdm import tqdm

from dataset_builder.cli import cli_main
from robodesc.constants import CONFIG_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE
from robodesc.data import (
    BATCH_EPISODE,
    CaptionDataset,
    DataNeeds,
    DatasetConfig,
    EpisodeIndex,
    collate,
    to_device,
)
from robodesc.data.episodes import JointSampling
from robodesc.data.vocab import tokenize
from robodesc.metrics import METRIC_KEYS, TAG_METRIC_KEYS, TAG_METRIC_NAMES, compute_tag_metrics
from robodesc.metrics.tags import per_item_correctness, per_task_metrics
from robodesc.models import MODELS, RobodescModel
from robodesc.models.base import CHECKPOINT_FORMAT_KEY
from robodesc.models.captioner.configuration_captioner import HEADS_DECIDE_KEYS
from robodesc.models.tag_head import head_accuracy

logger = logging.getLogger(__name__)

CAPTION_METRIC_NAMES = {
    "bleu1": "BLEU-1",
    "bleu2": "BLEU-2",
    "bleu3": "BLEU-3",
    "bleu4": "BLEU-4",
    "meteor": "METEOR",
    "rouge_l": "ROUGE-L",
    "cider": "CIDEr-D",
}


class CheckpointError(ValueError):
    """A path that is not a robodesc checkpoint, or one whose parts do not fit together."""


@dataclass
class EvalConfig:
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
        heads_decide: Tag keys whose words the decoding takes from the model's tag heads (captioner with
            tag heads only; e.g. ``[quantity]``); empty: the decoder alone decides every word.
        trace_probe: Let the checkpoint's fitted trace probes decide the keys they answer for
            (``CaptionerConfig.trace_probe``); false decodes without them (an ablation: what the
            decoder and heads say alone).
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
    # torch CPU threads
    num_threads: int = 1
    # cpu | cuda
    device: str = "cpu"
    # Show progress bars
    progress: bool = True
    # Tag keys whose words decoding takes from the tag heads, e.g. [quantity] (captioner with tag heads)
    heads_decide: list[str] = field(default_factory=list)
    # Let the checkpoint's fitted trace probes decide the keys they answer for (false: ablation)
    trace_probe: bool = True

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
        unknown = set(self.heads_decide) - HEADS_DECIDE_KEYS
        if unknown:
            raise ValueError(f"`heads_decide` supports {sorted(HEADS_DECIDE_KEYS)}. Got {sorted(unknown)}.")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"`device` must be 'cpu' or 'cuda'. Got {self.device!r}.")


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
        config = RobodescModel._read_checkpoint_config(source, {})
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
    model: RobodescModel, train_config: dict, dataset: DatasetConfig, max_episodes: int | None, progress: bool
) -> CaptionDataset:
    """One item per episode of ``dataset``, prepared as the model was trained (joint sampling, caches)."""
    index = EpisodeIndex.load(dataset)
    if max_episodes is not None and len(index) > max_episodes:
        index = index.with_episodes(index.episode_ids[:max_episodes])
    sampling = JointSampling(train_config.get("joint_sampling", JointSampling.RESAMPLE))
    ds = CaptionDataset(
        index, DataNeeds.of(model.config), joint_sampling=sampling, per_episode=True, progress=progress
    )
    unknown = {w for i in range(len(index)) for s in index.captions(i) for w in tokenize(s)} - set(
        model.vocab.words
    )
    if unknown:
        logger.warning(
            "Dataset %s uses %d words the model never saw, e.g. %s",
            dataset.name,
            len(unknown),
            sorted(unknown)[:5],
        )
    return ds


@torch.no_grad()
def predict(
    model: RobodescModel,
    dataset: CaptionDataset,
    strategy: str = "beam",
    batch_size: int = 64,
    beam_size: int | None = None,
    progress: bool = True,
) -> list[str]:
    """Generate one sentence per item of ``dataset`` (in order)."""
    model.eval()
    device = next(model.parameters()).device
    loader = DataLoader(dataset, batch_size=batch_size, collate_fn=collate)
    out: list[str] = []
    for batch in tqdm(loader, desc=f"decoding ({strategy})", unit="batch", disable=not progress):
        out += model.generate(to_device(batch, device), strategy=strategy, beam_size=beam_size)
    return out


@torch.no_grad()
def predict_head_tags(
    model: RobodescModel, dataset: CaptionDataset, batch_size: int = 64
) -> list[dict] | None:
    """The tag heads' answer per item of ``dataset`` (None for a model without tag heads)."""
    if not getattr(model.config, "uses_tag_head", False):
        return None
    model.eval()
    device = next(model.parameters()).device
    predicted: list[dict[str, str]] = []
    for batch in DataLoader(dataset, batch_size=batch_size, collate_fn=collate):
        predicted += model.predict_tags(to_device(batch, device))
    return predicted


def tag_head_accuracy(model: RobodescModel, dataset: CaptionDataset, batch_size: int = 64) -> dict | None:
    """Per tag key, percent of episodes the model's tag heads name right (None without tag heads)."""
    predicted = predict_head_tags(model, dataset, batch_size)
    if predicted is None:
        return None
    return head_accuracy(predicted, [dataset.index.tags[i] for i, _ in dataset.samples])


def example_positions(dataset: CaptionDataset, n: int) -> list[int]:
    """Up to ``n`` item positions for figures: the first episode of each task, then the next ones."""
    first_of_task: dict[str, int] = {}
    for k, (i, _) in enumerate(dataset.samples):
        first_of_task.setdefault(json.loads(dataset.index.tags[i]).get("task", ""), k)
    chosen = list(first_of_task.values())[:n]
    chosen += [k for k in range(len(dataset)) if k not in chosen][: n - len(chosen)]
    return chosen


# ---------------------------------------------------------------------------------------- reporting
def markdown_tables(results: dict, label: str) -> str:
    """Tag metrics in the layout of Table 4.2, then the caption metrics (Fig. 4.4's numbers)."""

    def cell(v: float | None, fmt: str) -> str:
        return "–" if v is None else format(v, fmt)

    tag_head = " | ".join(TAG_METRIC_NAMES[k] for k in TAG_METRIC_KEYS)
    tag_row = " | ".join(cell(results.get(k), ".2f") for k in TAG_METRIC_KEYS)
    lines = [
        f"Tag metrics (%) on {results['dataset']} "
        f"({results['n_episodes']} episodes, {results['strategy']} decoding)",
        "",
        f"| Model | {tag_head} |",
        "|---" * (len(TAG_METRIC_KEYS) + 1) + "|",
        f"| {label} | {tag_row} |",
    ]
    if all(k in results for k in METRIC_KEYS):
        cap_head = " | ".join(CAPTION_METRIC_NAMES[k] for k in METRIC_KEYS)
        cap_row = " | ".join(cell(results[k], ".4f") for k in METRIC_KEYS)
        lines += [
            "",
            "Caption metrics (pycocoevalcap; CIDEr-D on its x10 scale)",
            "",
            f"| Model | {cap_head} |",
            "|---" * (len(METRIC_KEYS) + 1) + "|",
            f"| {label} | {cap_row} |",
        ]
    return "\n".join(lines) + "\n"


def model_label(model: RobodescModel) -> str:
    """Short description of a model for tables, e.g. ``captioner (both, H=256)`` or ``m2t (image, d=128)``."""
    cfg = model.config
    width = f"H={cfg.hidden}" if hasattr(cfg, "hidden") else f"d={getattr(cfg, 'd_model', '?')}"
    parts = [str(getattr(cfg, "modality", "")), width]
    return f"{cfg.type} ({', '.join(p for p in parts if p)})"


def draw_figures(
    model: RobodescModel, dataset: CaptionDataset, results: dict, cfg: EvalConfig, out: Path
) -> dict:
    """Fig. 4.2 (attention), Fig. 4.7 (per-word variance) and Fig. 4.4 (caption metrics) as PNG files."""
    from robodesc import figures

    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, str] = {}
    if all(k in results for k in METRIC_KEYS):
        paths["caption_metrics"] = str(figures.caption_metric_bars(results, out / "caption_metrics.png"))
    positions = example_positions(dataset, cfg.n_examples)
    if not positions:
        return paths
    device = next(model.parameters()).device
    batch = to_device(collate([dataset[k] for k in positions]), device)
    gen = model.generate_ids(batch, strategy=cfg.strategy, beam_size=cfg.beam_size, return_attention=True)
    torch.manual_seed(cfg.seed)
    sfp = model.stochastic_forward(batch, n_passes=cfg.n_passes, tokens=gen.tokens)
    examples = []
    for row, k in enumerate(positions):
        n = int(sfp.mask[row].sum())
        words = [model.vocab.word_of(int(t)) for t in gen.tokens[row, :n]]
        i = dataset.samples[k][0]
        examples.append(
            {
                "episode": dataset.index.episode_ids[i],
                "words": words,
                "mean_prob": sfp.mean_prob[row, :n].tolist(),
                "var_prob": sfp.var_prob[row, :n].tolist(),
            }
        )
        if gen.image_attention is not None:
            name = f"attention_episode{dataset.index.episode_ids[i]}.png"
            paths[f"attention_{k}"] = str(
                figures.attention_figure(
                    dataset.index.frames(i),
                    words,
                    gen.image_attention[row, :n],
                    model.config.region_grid,
                    out / name,
                )
            )
    paths["word_variance"] = str(
        figures.word_variance_figure(examples, cfg.n_passes, out / "word_variance.png")
    )
    results["stochastic_forward"] = examples
    return paths


def evaluate(cfg: EvalConfig) -> dict:
    """Run the evaluation ``cfg`` describes; see the module docstring for what is written.

    Returns:
        The content of ``results.json``.

    Raises:
        CheckpointError: If the checkpoint is not a robodesc checkpoint.
        DatasetFormatError: If the dataset is missing or lacks robodesc features.
    """
    torch.set_num_threads(cfg.num_threads)
    model, train_config = load_checkpoint(cfg.checkpoint, cfg.device)
    if cfg.heads_decide:
        if not getattr(model.config, "uses_tag_head", False):
            raise CheckpointError(
                f"--heads_decide needs a captioner with tag heads; {cfg.checkpoint} has none."
            )
        model.config.heads_decide = tuple(cfg.heads_decide)  # decoding only: the weights are unchanged
    probe = getattr(getattr(model, "model", None), "trace_probe", None)
    if not cfg.trace_probe and probe is not None:
        model.model.trace_probe = probe = None  # decoding only: the weights are unchanged
    dataset = eval_dataset(model, train_config, cfg.dataset, cfg.max_episodes, cfg.progress)
    predictions = predict(model, dataset, cfg.strategy, cfg.batch_size, cfg.beam_size, cfg.progress)
    tags = [dataset.index.tags[i] for i, _ in dataset.samples]
    tag_scores = compute_tag_metrics(predictions, tags)
    beam = (cfg.beam_size or model.config.beam_size) if cfg.strategy == "beam" else 1
    results: dict = {k: tag_scores[k] for k in TAG_METRIC_KEYS}
    if cfg.caption_metrics:
        from robodesc.metrics.caption import CaptionEvaluator

        keys = [str(dataset.index.episode_ids[i]) for i, _ in dataset.samples]
        gts = {key: dataset.index.captions(i) for key, (i, _) in zip(keys, dataset.samples, strict=True)}
        evaluator = CaptionEvaluator()
        try:
            results.update(evaluator(gts, {key: [p] for key, p in zip(keys, predictions, strict=True)}))
        finally:
            evaluator.close()
    results |= {
        "n_episodes": len(dataset),
        "tag_counts": tag_scores["counts"],
        "per_task": per_task_metrics(predictions, tags),
        # The tag heads' own answers (models with tag heads only): what the decoder could have said.
        "tag_head": tag_head_accuracy(model, dataset, cfg.batch_size),
        "checkpoint": str(cfg.checkpoint),
        "dataset": cfg.dataset.name,
        "strategy": cfg.strategy,
        "heads_decide": list(cfg.heads_decide),
        # {action: {key: cross-validated accuracy}} of the trace probes that decided keys (None: none)
        "trace_probe": None if probe is None else probe.answering(model.config.trace_probe_min_accuracy),
        "beam_size": beam,
        "model": model_label(model),
    }
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "predictions.jsonl", "w", encoding="utf-8") as f:
        for (i, _), pred, ok in zip(
            dataset.samples, predictions, per_item_correctness(predictions, tags), strict=True
        ):
            row = {
                BATCH_EPISODE: dataset.index.episode_ids[i],
                "prediction": pred,
                "references": dataset.index.captions(i),
                "tags": json.loads(dataset.index.tags[i]),
                "correct": ok,
            }
            f.write(json.dumps(row) + "\n")
    if cfg.figures:
        results["figures"] = draw_figures(model, dataset, results, cfg, out / "figures")
    (out / "results.md").write_text(markdown_tables(results, model_label(model)), encoding="utf-8")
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
