"""What ``robodesc.evaluate`` writes beside ``results.json``: Markdown tables, predictions, figures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from robodesc.data import BATCH_EPISODE, CaptionDataset, collate, to_device
from robodesc.metrics import METRIC_KEYS, METRIC_NAMES, TAG_METRIC_KEYS, TAG_METRIC_NAMES
from robodesc.metrics.tags import per_item_correctness
from robodesc.models import RobodescModel


def markdown_tables(results: dict, label: str) -> str:
    """Tag metrics in the layout of Table 4.2, then the caption metrics (Fig. 4.4's numbers)."""

    def table(title: str, keys: tuple[str, ...], names: dict[str, str], fmt: str) -> list[str]:
        """``title`` over a one-row table of the ``keys`` of ``results`` ("–" where one is None)."""
        cells = ("–" if results.get(k) is None else format(results[k], fmt) for k in keys)
        return [
            title,
            "",
            "| Model | " + " | ".join(names[k] for k in keys) + " |",
            "|---" * (len(keys) + 1) + "|",
            f"| {label} | " + " | ".join(cells) + " |",
        ]

    episodes = f"{results['n_episodes']} episodes, {results['strategy']} decoding"
    lines = table(
        f"Tag metrics (%) on {results['dataset']} ({episodes})", TAG_METRIC_KEYS, TAG_METRIC_NAMES, ".2f"
    )
    if all(k in results for k in METRIC_KEYS):
        title = "Caption metrics (pycocoevalcap; CIDEr-D on its x10 scale)"
        lines += ["", *table(title, METRIC_KEYS, METRIC_NAMES, ".4f")]
    return "\n".join(lines) + "\n"


def write_predictions(path: Path, dataset: CaptionDataset, predictions: list[str], tags: list[str]) -> None:
    """``predictions.jsonl``: per episode the prediction, the references, the tags and which are right."""
    with open(path, "w", encoding="utf-8") as f:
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


def example_positions(dataset: CaptionDataset, n: int) -> list[int]:
    """Up to ``n`` item positions for figures: the first episode of each task, then the next ones."""
    first_of_task: dict[str, int] = {}
    for k, (i, _) in enumerate(dataset.samples):
        first_of_task.setdefault(json.loads(dataset.index.tags[i]).get("task", ""), k)
    chosen = list(first_of_task.values())[:n]
    chosen += [k for k in range(len(dataset)) if k not in chosen][: n - len(chosen)]
    return chosen


def draw_figures(
    model: RobodescModel,
    dataset: CaptionDataset,
    results: dict,
    out: Path,
    n_examples: int,
    n_passes: int,
    seed: int,
    **decoding: Any,
) -> dict:
    """Fig. 4.2 (attention), Fig. 4.7 (per-word variance) and Fig. 4.4 (caption metrics) as PNG files.

    Args:
        model: The evaluated model.
        dataset: The evaluated items.
        results: The metrics so far (the caption metrics' bars are drawn when present).
        out: Folder of the PNG files.
        n_examples: Episodes shown (the first of each task first).
        n_passes: Passes of the stochastic forward pass.
        seed: Seed of the stochastic forward pass.
        **decoding: ``generate_ids`` arguments of the evaluation (strategy, beam_size, off).

    Returns:
        ``{figure: path}``; ``results`` gains ``stochastic_forward``, the per-word numbers of Fig. 4.7.
    """
    from robodesc import figures

    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, str] = {}
    if all(k in results for k in METRIC_KEYS):
        paths["caption_metrics"] = str(figures.caption_metric_bars(results, out / "caption_metrics.png"))
    positions = example_positions(dataset, n_examples)
    if not positions:
        return paths
    device = next(model.parameters()).device
    batch = to_device(collate([dataset[k] for k in positions]), device)
    gen = model.generate_ids(batch, return_attention=True, **decoding)
    torch.manual_seed(seed)
    sfp = model.stochastic_forward(batch, n_passes=n_passes, tokens=gen.tokens)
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
    paths["word_variance"] = str(figures.word_variance_figure(examples, n_passes, out / "word_variance.png"))
    results["stochastic_forward"] = examples
    return paths
