"""Figures of the evaluation, drawn with matplotlib (Agg, no display needed) and saved as PNG.

* ``attention_figure``: image attention over the regions for every generated word (thesis Fig. 4.2);
* ``word_variance_figure``: per-word mean and variance of the token probability over the passes of the
  stochastic (MC-dropout) forward pass (Fig. 4.7);
* ``caption_metric_bars``: BLEU-1..4, METEOR, ROUGE-L and CIDEr-D as bars (Fig. 4.4);
* ``error_heatmap``: the error (100 - accuracy, %) of every tag metric and task per evaluation set, where a
  model falls and on what.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # before pyplot: never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch.nn.functional as F  # noqa: E402, N812
from torch import Tensor  # noqa: E402

FRAME_TITLES = ("start", "end")


def attention_figure(
    frames: Tensor, words: Sequence[str], attention: Tensor, grid: int, path: str | Path
) -> Path:
    """Start and end frame with the attention weights of each generated word overlaid.

    Args:
        frames: (2, 3, H, W) uint8 start and end frame.
        words: The generated tokens (words, then ``<eos>``), one column each.
        attention: (len(words), 2 * grid**2) weights over the start-image regions then the end-image ones.
        grid: Regions per image side.
        path: Output PNG.

    Returns:
        ``path``.
    """
    n = len(words)
    att = attention.detach().float().cpu().reshape(n * 2, 1, grid, grid)  # (2n, 1, g, g)
    images = frames.permute(0, 2, 3, 1).cpu().numpy()  # (2, H, W, 3)
    H, W = images.shape[1:3]
    # Smooth, full-resolution maps; opacity follows the weight, so unattended regions stay visible.
    att = F.interpolate(att, size=(H, W), mode="bilinear", align_corners=False).reshape(n, 2, H, W).numpy()
    level = np.clip(att / (float(att.max()) or 1.0), 0.0, 1.0)  # (n, 2, H, W)
    overlay = plt.get_cmap("inferno")(level)  # (n, 2, H, W, 4)
    overlay[..., 3] = 0.75 * level
    fig, axes = plt.subplots(2, n, figsize=(1.6 * n, 3.6), squeeze=False)
    for j, word in enumerate(words):
        for r in range(2):
            ax = axes[r, j]
            ax.imshow(images[r])
            ax.imshow(overlay[j, r])
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(word, fontsize=9)
            if j == 0:
                ax.set_ylabel(FRAME_TITLES[r], fontsize=9)
    fig.suptitle(f"Image attention over the 2 x {grid * grid} regions per generated word", fontsize=10)
    return _save(fig, path)


def word_variance_figure(examples: Sequence[dict], n_passes: int, path: str | Path) -> Path:
    """Per-word variance (bars) and mean probability (line) of the stochastic forward pass.

    Args:
        examples: Dicts with ``episode``, ``words``, ``mean_prob`` and ``var_prob`` (one value per word).
        n_passes: Number of passes (for the title).
        path: Output PNG.

    Returns:
        ``path``.
    """
    fig, axes = plt.subplots(len(examples), 1, figsize=(9, 2.6 * max(1, len(examples))), squeeze=False)
    for ax, ex in zip(axes[:, 0], examples, strict=True):
        x = np.arange(len(ex["words"]))
        ax.bar(x, ex["var_prob"], color="tab:red", alpha=0.7, label="variance")
        ax.set_ylabel("variance")
        ax.set_xticks(x, ex["words"], rotation=45, ha="right", fontsize=8)
        ax.set_title(f"episode {ex['episode']}", fontsize=9)
        twin = ax.twinx()
        twin.plot(x, ex["mean_prob"], "o-", color="tab:blue", label="mean probability")
        twin.set_ylim(0.0, 1.05)
        twin.set_ylabel("mean p")
    fig.suptitle(f"Per-word confidence over {n_passes} stochastic forward passes", fontsize=10)
    return _save(fig, path)


def caption_metric_bars(results: dict, path: str | Path) -> Path:
    """Bar chart of the caption metrics (CIDEr-D on its own axis: its scale is x10).

    Args:
        results: Holds ``bleu1..bleu4, meteor, rouge_l, cider``.
        path: Output PNG.

    Returns:
        ``path``.
    """
    names = ["BLEU-1", "BLEU-2", "BLEU-3", "BLEU-4", "METEOR", "ROUGE-L"]
    values = [results[k] for k in ("bleu1", "bleu2", "bleu3", "bleu4", "meteor", "rouge_l")]
    fig, (ax, ax_c) = plt.subplots(1, 2, figsize=(8, 3.2), gridspec_kw={"width_ratios": [6, 1]})
    bars = ax.bar(names, values, color="tab:blue")
    ax.bar_label(bars, fmt="%.3f", fontsize=8)
    ax.set_ylim(0.0, 1.1)
    ax.tick_params(axis="x", labelsize=8)
    bar_c = ax_c.bar(["CIDEr-D"], [results["cider"]], color="tab:orange")
    ax_c.bar_label(bar_c, fmt="%.2f", fontsize=8)
    ax_c.set_ylim(0.0, max(10.0, results["cider"] * 1.1))
    fig.suptitle("Caption metrics", fontsize=10)
    return _save(fig, path)


def error_heatmap(rows: dict[str, dict[str, float | None]], path: str | Path, title: str) -> Path:
    """One row per evaluation set, one column per metric or task; each cell the error 100 - accuracy (%).

    Args:
        rows: ``{set label: {column label: accuracy % or None}}``; every row must have the same columns.
            None (a metric with no episode behind it) is drawn blank.
        path: Output PNG.
        title: Figure title.

    Returns:
        ``path``.
    """
    labels = list(rows)
    columns = list(rows[labels[0]])
    errors = np.array(
        [[np.nan if rows[r][c] is None else 100.0 - rows[r][c] for c in columns] for r in labels]
    )
    fig, ax = plt.subplots(figsize=(1.0 + 0.75 * len(columns), 0.9 + 0.45 * len(labels)))
    image = ax.imshow(np.ma.masked_invalid(errors), cmap="Reds", vmin=0.0, vmax=max(10.0, np.nanmax(errors)))
    for (i, j), e in np.ndenumerate(errors):
        if not np.isnan(e):
            ax.text(j, i, f"{e:.1f}", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(columns)), columns, rotation=40, ha="right", fontsize=8)
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    fig.colorbar(image, ax=ax, fraction=0.03, label="error (%)")
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
