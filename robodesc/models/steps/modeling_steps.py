"""Step segmenter: which steps an unlabeled episode went through, and when, from its joint trace alone.

Each frame of a (T, 14) trace, with its velocity, goes through a linear projection and a bidirectional GRU
to log-probabilities over frame classes (template, step), a template being one task's step sequence with
its main robot (`dataset_builder.language.steps.task_steps`: 5 tasks x 2 robots). Decoding aligns the
frames to each template in order by Viterbi (every step at least one frame, the first one on frame 0)
and keeps the best template: the answer is always a sequence the experts can take, with each step's
first frame.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from huggingface_hub import PyTorchModelHubMixin
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from dataset_builder.language.schema import Agent, Task
from dataset_builder.language.steps import Step, task_steps
from robodesc.models.steps.configuration_steps import StepsConfig

IGNORE = -100  # label of padded frames
N_INPUTS = 28  # the 14 joint values and their velocities


@dataclass(frozen=True)
class Template:
    """One task's step sequence with its main robot; its steps are frame classes `offset + k`."""

    task: Task
    main: str
    steps: tuple[Step, ...]
    offset: int


@functools.cache
def templates() -> tuple[Template, ...]:
    """Every (task, main robot) step sequence, with its frame classes."""
    out, offset = [], 0
    for task in Task:
        for main in Agent:
            steps = tuple(task_steps(task, main))
            out.append(Template(task, main.value, steps, offset))
            offset += len(steps)
    return tuple(out)


def n_classes() -> int:
    """Number of frame classes."""
    last = templates()[-1]
    return last.offset + len(last.steps)


def template_of(task: str, main: str) -> Template:
    """The template of a task and its main robot."""
    return next(t for t in templates() if t.task.value == task and t.main == main)


def frame_labels(template: Template, starts: list[int], length: int) -> np.ndarray:
    """(length,) frame classes of an episode whose steps start at frames `starts`."""
    k = np.searchsorted(np.asarray(starts), np.arange(length), side="right") - 1
    return template.offset + k


@dataclass
class Segmentation:
    """A decoded episode: its template, the first frame of each step and the alignment's log-probability."""

    template: Template
    starts: list[int]
    score: float


def align(log_probs: np.ndarray, template: Template) -> Segmentation | None:
    """Viterbi alignment of (T, C) frame log-probabilities to a template's steps (None if T < its steps)."""
    lp = log_probs[:, template.offset : template.offset + len(template.steps)]  # (T, K)
    length, k = lp.shape
    if length < k:
        return None
    score = np.full((length, k), -np.inf)
    moved = np.zeros((length, k), dtype=bool)  # step k began at frame t
    score[0, 0] = lp[0, 0]
    for t in range(1, length):
        stay, move = score[t - 1], np.concatenate([[-np.inf], score[t - 1, :-1]])
        moved[t] = move > stay
        score[t] = np.maximum(stay, move) + lp[t]
    starts, step = [], k - 1
    for t in range(length - 1, 0, -1):
        if moved[t, step]:
            starts.append(t)
            step -= 1
    return Segmentation(template, [0, *starts[::-1]], float(score[-1, -1]))


class StepSegmenter(nn.Module, PyTorchModelHubMixin, library_name="robodesc", tags=["robotics", "robodesc"]):
    """The model (module docstring); `save_pretrained` / `from_pretrained` keep config and weights.

    Args:
        config: Its settings (a dict when `from_pretrained` reads config.json); `n_classes` is filled in,
            and checked against a loaded checkpoint's.
    """

    def __init__(self, config: StepsConfig | dict):
        super().__init__()
        if isinstance(config, dict):
            config = StepsConfig(**config)
        if config.n_classes not in (0, n_classes()):
            raise ValueError(
                f"This checkpoint has {config.n_classes} step classes; the experts' steps now give "
                f"{n_classes()}. Train it again."
            )
        config.n_classes = n_classes()
        self.config = config
        self.register_buffer("mean", torch.zeros(N_INPUTS))
        self.register_buffer("std", torch.ones(N_INPUTS))
        self.proj = nn.Linear(N_INPUTS, config.hidden)
        self.gru = nn.GRU(
            config.hidden,
            config.hidden,
            config.layers,
            batch_first=True,
            bidirectional=True,
            dropout=config.dropout if config.layers > 1 else 0.0,
        )
        self.drop = nn.Dropout(config.dropout)
        self.head = nn.Linear(2 * config.hidden, config.n_classes)

    def inputs(self, traces: Tensor) -> Tensor:
        """(B, T, 14) traces -> (B, T, 28) raw inputs: the values and their velocities (per second)."""
        vel = torch.diff(traces, dim=1, prepend=traces[:, :1]) * self.config.fps  # (B, T, 14)
        return torch.cat([traces, vel], dim=-1)  # (B, T, 28)

    def fit_normalization(self, traces: list[Tensor]) -> None:
        """Sets the input mean and spread from training traces (each (T, 14))."""
        x = torch.cat([self.inputs(t[None])[0] for t in traces])  # (N, 28)
        self.mean.copy_(x.mean(0))
        self.std.copy_(x.std(0).clamp_min(1e-3))

    def log_probs(self, traces: Tensor, lengths: Tensor) -> Tensor:
        """(B, T, C) frame log-probabilities of padded (B, T, 14) traces of `lengths` frames."""
        x = self.proj((self.inputs(traces) - self.mean) / self.std)  # (B, T, H)
        packed = pack_padded_sequence(x, lengths.cpu(), batch_first=True, enforce_sorted=False)
        h, _ = pad_packed_sequence(
            self.gru(packed)[0], batch_first=True, total_length=x.shape[1]
        )  # (B, T, 2H)
        return F.log_softmax(self.head(self.drop(h)), dim=-1)  # (B, T, C)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Frame cross-entropy of a batch {"joints": (B, T, 14), "lengths": (B,), "labels": (B, T)}."""
        lp = self.log_probs(batch["joints"], batch["lengths"])  # (B, T, C)
        loss = F.nll_loss(lp.flatten(0, 1), batch["labels"].flatten(), ignore_index=IGNORE)
        mask = batch["labels"] != IGNORE
        acc = (lp.argmax(-1) == batch["labels"])[mask].float().mean()
        return loss, {"loss": float(loss.detach()), "frame_accuracy": float(acc)}

    @torch.no_grad()
    def segment(self, trace: Tensor) -> Segmentation:
        """The steps of one (T, 14) trace: the best template and each step's first frame."""
        lp = self.log_probs(trace[None].float(), torch.tensor([len(trace)]))[0].cpu().numpy()  # (T, C)
        found = [s for s in (align(lp, t) for t in templates()) if s is not None]
        if not found:
            raise ValueError(f"A trace of {len(trace)} frames is shorter than every task's steps.")
        return max(found, key=lambda s: s.score)
