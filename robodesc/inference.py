"""A model's inputs from raw episodes (first/last frame and joint trace), and its captions for them.

``describe`` (one episode) and ``annotate`` (many at a time) build their batches here, so a model reads
the inputs the training loader gives it however many episodes it sees at once: frozen-backbone regions
rounded through float16 as the cache stores them, a grounded model's grounding
(``robodesc.data.grounding``) computed from the trace and the start frame, frames resized for the CNN
backbone. The frozen backbone is loaded once per process (``shared_backbone``) and runs on every frame of
a batch in one call.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from robodesc.constants import (
    BATCH_GEOMETRY,
    BATCH_HELD,
    BATCH_IMAGES,
    BATCH_JOINTS,
    BATCH_REGIONS,
    BATCH_TARGET,
    BATCH_WHITE,
)
from robodesc.data import JointSampling, resample_joints
from robodesc.data.grounding import example_grounding
from robodesc.data.vocab import PAD_ID
from robodesc.models import RobodescModel


@functools.lru_cache(maxsize=2)
def shared_backbone(image_size: int):
    """The frozen EfficientNet-Lite0 at ``image_size``, loaded (and optimised) once per process."""
    from robodesc.data.regions import EfficientNetLite0Regions

    return EfficientNetLite0Regions(image_size=image_size)


def _episode_part(
    model: RobodescModel, frames: Tensor | None, joints: Tensor, sampling: JointSampling, fps: float
) -> dict[str, Tensor]:
    """Every input of one episode but the backbone's regions, each with a batch dimension of one."""
    cfg = model.config
    part = {BATCH_JOINTS: resample_joints(joints, cfg.n_joint_steps, sampling)[None]}  # (1, T, D)
    if getattr(cfg, "cartesian_trace", False):
        size = int(frames.shape[-1]) if frames is not None else 128
        g = example_grounding(joints, None if frames is None else frames[0], fps, size)
        cart = resample_joints(g["cartesian"], cfg.n_joint_steps, sampling)
        part[BATCH_JOINTS] = torch.cat([part[BATCH_JOINTS], cart[None]], dim=2)  # (1, T, 28)
        part[BATCH_GEOMETRY] = g["geometry"][None]
        if BATCH_HELD in cfg.input_keys:
            part[BATCH_HELD], part[BATCH_TARGET] = g["held"][None], g["target"][None]
            part[BATCH_WHITE] = g["white"][None]
    if BATCH_IMAGES in cfg.input_keys:
        images = frames.float()
        if images.shape[-2:] != (cfg.image_size, cfg.image_size):
            images = F.interpolate(
                images, size=(cfg.image_size, cfg.image_size), mode="bilinear", antialias=True
            )
            images = images.round().clamp(0, 255)
        part[BATCH_IMAGES] = (images / 255.0)[None]  # (1, 2, 3, S, S)
    return part


def make_batch(
    model: RobodescModel,
    episodes: Sequence[tuple[Tensor | None, Tensor]],
    sampling: JointSampling,
    fps: float,
) -> dict[str, Tensor]:
    """A batch for ``model`` from episodes given as (frames (2, 3, H, W) uint8 or None, (T, D) trace).

    Raises:
        ValueError: If the model reads images and an episode has no frames.
    """
    cfg = model.config
    if (BATCH_REGIONS in cfg.input_keys or BATCH_IMAGES in cfg.input_keys) and any(
        f is None for f, _ in episodes
    ):
        raise ValueError(f"The model reads images ({cfg.input_keys}): give --start_image and --end_image.")
    parts = [_episode_part(model, frames, joints, sampling, fps) for frames, joints in episodes]
    batch = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
    if BATCH_REGIONS in cfg.input_keys:
        net = shared_backbone(cfg.efficientnet_image_size)
        regions = net.extract(torch.cat([f for f, _ in episodes])).half().float()  # (2B, 25, 1280)
        batch[BATCH_REGIONS] = regions.reshape(len(episodes), -1, regions.shape[-1])  # (B, 50, 1280)
    return batch


def make_inputs(
    model: RobodescModel, frames: Tensor | None, joints: Tensor, sampling: JointSampling, fps: float
) -> dict[str, Tensor]:
    """A batch of one example for ``model`` from raw frames (2, 3, H, W) uint8 and a (T, D) trace."""
    return make_batch(model, [(frames, joints)], sampling, fps)


@dataclass
class Captions:
    """A batch's decoded captions.

    Attributes:
        tokens: (B, L) generated ids (``GenerationOutput.tokens``).
        sentences: The sentences as the model gives them out (open slots filled).
        confidence: Per sentence, the geometric mean of its tokens' probabilities (``<eos>`` included)
            under the decoder: exp(beam score / tokens), in (0, 1].
    """

    tokens: Tensor
    sentences: list[str]
    confidence: list[float]


def caption_batch(
    model: RobodescModel, batch: dict[str, Tensor], strategy: str = "beam", beam_size: int | None = None
) -> Captions:
    """Decode one sentence per example of ``batch`` (beam search by default, the model's width)."""
    gen = model.generate_ids(batch, strategy=strategy, beam_size=beam_size)
    sentences = model.finish_sentences(model.vocab.decode_batch(gen.tokens.tolist()), batch, gen.memory)
    n = (gen.tokens != PAD_ID).sum(dim=1).clamp(min=1)
    return Captions(gen.tokens, sentences, (gen.scores / n).exp().tolist())
