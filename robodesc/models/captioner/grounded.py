"""Grounded role heads: what was held, its colour, the bowl, who, where and how much, from grounded inputs.

Each role of `dataset_builder.language.roles` (held object, held colour, target object and colour, agent,
receiver, direction, quantity, action) gets one classifier shared by every task, over every value the
role takes in some task; a task's inadmissible values are masked in the loss and at decoding, so what
limits a value is the schema, never which (task, value) pairs the training set held together.

What was held and its colour are read from a crop of the start frame where the first grasp happened
(`robodesc.data.grounding`), the bowl and its colour from the crop under the largest turn: the object's
own pixels, whatever the task. The crops are white-balanced against the table's colour in the same frame,
and in training they are re-lit at random (`relight`), so a tinted or dimmed light changes little of
what the classifiers see. Who acted and where come from the joint/Cartesian trace encoding and the
events' geometry; each of those heads reads the geometry itself beside the trunk's hidden layer. How much
was poured is read from the geometry alone: it is a matter of how far and how fast the object tilted, and
a head that also reads the trace encoding fits the training pours through it and names fewer on val.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from dataset_builder.language.roles import OUTCOME_ROLES, ROLES, TAG_ROLES, Role, admissible, role_values
from dataset_builder.language.schema import Task

ACTIONS = tuple(t.value for t in Task)  # order of the action role's values
# Roles read from the crops; the rest from the trace encoding and the geometry.
HELD_ROLES = (Role.HELD_OBJECT, Role.HELD_COLOR)
TARGET_ROLES = (Role.TARGET_OBJECT, Role.TARGET_COLOR)
GEOMETRY_ROLES = (Role.QUANTITY,)  # read from the event geometry alone (the trace encoding memorises)


def admissible_masks() -> dict[Role, Tensor]:
    """Per role, a (n_actions, n_values) bool mask: values the schema admits for each action."""
    masks = {}
    for role in ROLES:
        values = role_values(role)
        masks[role] = torch.tensor(
            [[v in admissible(task, role) for v in values] for task in ACTIONS], dtype=torch.bool
        )
    return masks


def white_balance(crops: Tensor, white: Tensor) -> Tensor:
    """(B, 3, h, w) uint8 or float crops divided by the table's white (B, 3): ~[0, 1] under any light."""
    return crops.float() / white.clamp(min=8.0)[:, :, None, None]


def relight(crops: Tensor, white: Tensor, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """Random light for training: per-channel tint, intensity, an ambient floor and contrast.

    The same change is applied to the crops and the frame's white (both are lit by the same light) and the
    result is clipped to what a camera records, so after `white_balance` only what the light does
    non-linearly (saturation, the ambient floor) is left for the classifiers to learn to ignore.

    Args:
        crops: (B, 3, h, w) uint8 or float in [0, 255].
        white: (B, 3) the frame's white.
        generator: Random source (None: torch's global one).

    Returns:
        The re-lit crops (float, [0, 255]) and whites.
    """
    b = crops.shape[0]

    def u(lo: float, hi: float, *shape: int) -> Tensor:
        return torch.empty(b, *shape).uniform_(lo, hi, generator=generator)

    gain = u(0.3, 1.0, 3) * u(0.45, 1.7, 1)  # (B, 3)
    ambient = u(0.0, 40.0, 1)  # (B, 1)
    contrast = u(0.8, 1.2, 1)  # (B, 1)

    def light(x: Tensor, g: Tensor, a: Tensor, c: Tensor) -> Tensor:
        mid = 128.0
        return ((x * g + a - mid) * c + mid).clamp(0.0, 255.0)

    lit = light(crops.float(), gain[:, :, None, None], ambient[:, :, None, None], contrast[:, :, None, None])
    return lit, light(white.float(), gain, ambient, contrast)


class CropEncoder(nn.Module):
    """A small CNN from a white-balanced crop to one vector (max-pooled: the object may sit anywhere).

    Args:
        channels: Output channels of the 3x3 conv blocks; each block but the last halves the resolution.
        out_dim: Size of the output vector.
    """

    def __init__(self, channels: tuple[int, ...] = (32, 64, 96, 128), out_dim: int = 128) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for i, c_out in enumerate(channels):
            layers += [nn.Conv2d(c_in, c_out, 3, padding=1), nn.GroupNorm(min(8, c_out), c_out), nn.ReLU()]
            if i < len(channels) - 1:
                layers.append(nn.MaxPool2d(2))
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        self.proj = nn.Linear(c_in, out_dim)
        self.out_dim = out_dim

    def forward(self, crops: Tensor) -> Tensor:
        """(B, 3, h, w) white-balanced crops -> (B, out_dim)."""
        x = self.convs(crops - 0.5)  # (B, C, h/8, w/8)
        return torch.relu(self.proj(x.amax(dim=(2, 3))))  # (B, out_dim)


class RoleHeads(nn.Module):
    """One classifier per role, shared by every task (module docstring).

    Args:
        trunk_dim: Size of the encoding the trace roles read (the trace encoding and the geometry).
        crop_dim: Size of each crop's encoding.
        crops: Whether the held and target roles read crops; without them they read the trunk too.
        geometry_dim: Size of the event geometry standardised here (0: none).
        hidden: Width of the trunk's hidden layer.
        dropout: Dropout before every classifier.
        outcome: Heads for the outcome, failure phase and result too (`OUTCOME_ROLES`, from the trunk).
    """

    def __init__(self, trunk_dim: int, crop_dim: int = 128, crops: bool = True, geometry_dim: int = 0,
                 hidden: int = 128, dropout: float = 0.1, outcome: bool = False) -> None:  # fmt: skip
        super().__init__()
        self.roles = TAG_ROLES + (OUTCOME_ROLES if outcome else ())
        self.held = CropEncoder(out_dim=crop_dim) if crops else None
        self.target = CropEncoder(out_dim=crop_dim) if crops else None
        self.trunk = nn.Sequential(nn.Linear(trunk_dim, hidden), nn.ReLU(), nn.Dropout(dropout))
        self.drop = nn.Dropout(dropout)
        self.heads = nn.ModuleDict()
        self.geometry_dim = geometry_dim
        for role in self.roles:  # a trace role reads the trunk's hidden layer and the geometry itself
            width = crop_dim if crops and role in HELD_ROLES + TARGET_ROLES else hidden + geometry_dim
            if role in GEOMETRY_ROLES and geometry_dim:
                width = geometry_dim
            self.heads[role.value] = nn.Linear(width, len(role_values(role)))
        for role, mask in admissible_masks().items():
            self.register_buffer(f"admissible_{role.value}", mask, persistent=False)
        self.register_buffer("geometry_mean", torch.zeros(geometry_dim))
        self.register_buffer("geometry_std", torch.ones(geometry_dim))

    @torch.no_grad()
    def fit_geometry(self, geometry: Tensor) -> None:
        """Standardisation of the event geometry from the training episodes' (N, G)."""
        self.geometry_mean.copy_(geometry.mean(0))
        self.geometry_std.copy_(geometry.std(0, unbiased=False).clamp_min(1e-3))

    def standardise_geometry(self, geometry: Tensor) -> Tensor:
        """(B, G) event geometry -> standardised (identity before ``fit_geometry``)."""
        return (geometry - self.geometry_mean) / self.geometry_std

    def mask(self, role: Role) -> Tensor:
        """(n_actions, n_values) admissible values of `role` per action."""
        return getattr(self, f"admissible_{role.value}")

    def forward(self, trunk: Tensor, held: Tensor | None = None, target: Tensor | None = None) -> dict:
        """Role logits ``{role: (B, n_values)}``, before any admissibility mask.

        Args:
            trunk: (B, trunk_dim) trace encoding and standardised geometry.
            held: (B, 3, h, w) white-balanced held-object crops (with ``crops``).
            target: (B, 3, h', w') white-balanced crops under the largest turn (with ``crops``).
        """
        z = self.trunk(trunk)  # (B, hidden)
        if self.geometry_dim:  # the standardised geometry, the trunk's last columns, straight to the heads
            z = torch.cat([z, trunk[:, -self.geometry_dim :]], dim=1)  # (B, hidden + G)
        feats: dict[Role, Tensor] = {}
        if self.held is not None:
            h = self.drop(self.held(held))  # (B, crop_dim)
            t = self.drop(self.target(target))  # (B, crop_dim)
            feats = dict.fromkeys(HELD_ROLES, h) | dict.fromkeys(TARGET_ROLES, t)
        if self.geometry_dim:
            feats |= dict.fromkeys(GEOMETRY_ROLES, z[:, -self.geometry_dim :])
        return {r: self.heads[r.value](feats.get(r, z)) for r in self.roles}

    def masked(self, logits: dict[Role, Tensor], action: Tensor) -> dict[Role, Tensor]:
        """Logits with each example's inadmissible values at -inf, for actions `action` (B,) (ids in ACTIONS).

        The action role itself is never masked; a role its action lacks is masked whole (all -inf).
        """
        out = {}
        for role, x in logits.items():
            out[role] = x if role is Role.ACTION else x.masked_fill(~self.mask(role)[action], float("-inf"))
        return out

    def loss(self, logits: dict[Role, Tensor], targets: Tensor) -> tuple[Tensor, dict[str, float]]:
        """Mean cross-entropy over the roles each example has, among its action's admissible values.

        Args:
            logits: From `forward`.
            targets: (B, len(ROLES)) long value ids per role (column order of ROLES), -1 where absent;
                column 0 is the action.

        Returns:
            The loss and its per-role parts (for logging).
        """
        action = targets[:, ROLES.index(Role.ACTION)]
        masked = self.masked(logits, action)
        total, parts, n = logits[Role.ACTION].new_zeros(()), {}, 0
        for role in self.roles:
            j = ROLES.index(role)
            keep = targets[:, j] >= 0
            if not keep.any():
                continue
            x = masked[role][keep]  # (b, V)
            single = torch.isfinite(x).sum(dim=1) <= 1  # one admissible value: nothing to learn
            if single.all():
                continue
            ce = nn.functional.cross_entropy(x[~single], targets[keep, j][~single])
            total, n = total + ce, n + 1
            parts[f"role_{role.value}"] = float(ce.detach())
        # Every head in the graph even when the batch gives it nothing to learn (DDP needs every gradient).
        unused = sum(x.sum() for x in logits.values()) * 0.0
        return total / max(n, 1) + unused, parts
