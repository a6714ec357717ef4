"""A model run over a ``CaptionDataset``: one sentence, or the model's own tag answers, per item.

Shared by validation during training (``robodesc.train``) and by ``robodesc.evaluate``.
"""

from __future__ import annotations

from collections.abc import Collection

import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from robodesc.data import CaptionDataset, collate, to_device
from robodesc.models import RobodescModel


@torch.no_grad()
def predict(
    model: RobodescModel,
    dataset: CaptionDataset,
    strategy: str = "beam",
    batch_size: int = 64,
    beam_size: int | None = None,
    progress: bool = True,
    off: Collection[str] = (),
) -> list[str]:
    """Generate one sentence per item of ``dataset`` (in order).

    Args:
        model: The model (put in eval mode).
        dataset: Items prepared for it.
        strategy: "beam" or "greedy".
        batch_size: Items per decoding batch.
        beam_size: Beam width (default: the model's).
        progress: Show a progress bar.
        off: Names of the model's ``decoding_options()`` to leave out.
    """
    model.eval()
    device = next(model.parameters()).device
    loader = DataLoader(dataset, batch_size=batch_size, collate_fn=collate)
    out: list[str] = []
    for batch in tqdm(loader, desc=f"decoding ({strategy})", unit="batch", disable=not progress):
        out += model.generate(to_device(batch, device), strategy=strategy, beam_size=beam_size, off=off)
    return out


@torch.no_grad()
def predict_tags(
    model: RobodescModel, dataset: CaptionDataset, batch_size: int = 64, off: Collection[str] = ()
) -> list[dict[str, str]] | None:
    """The model's own tag answers per item of ``dataset`` (None for a model that has none)."""
    model.eval()
    device = next(model.parameters()).device
    predicted: list[dict[str, str]] = []
    for batch in DataLoader(dataset, batch_size=batch_size, collate_fn=collate):
        answers = model.predict_tags(to_device(batch, device), off=off)
        if answers is None:
            return None
        predicted += answers
    return predicted
