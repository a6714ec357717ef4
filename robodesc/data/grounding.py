"""Grounding: where in the frames the episode happened, read off the joint trace by forward kinematics.

The camera and the arms are fixed and calibrated (`dataset_builder.world.camera.SceneGeometry`), so the
trace says where each gripper was in the image at every step. From it, per episode:

- events: the first grasp (the first gripper to close, where and when), the held object's largest
  turn from its grasp orientation (a pour's tilt: how far, how fast, when, and where the object's top then
  points), its release;
- a crop of the start frame around where the held object stood (at the first grasp, before anything
  moved) and one around the table point under the largest turn (a pour's bowl);
- a Cartesian trace: both grip sites' positions and approach axes and how far each gripper has turned
  since the start, per step; it barely moves when the objects are turned and the arms approach them
  otherwise, where the joint angles do;
- the table's white in the start frame, a reference for the light's colour and intensity.

Everything is task-agnostic: no event or crop knows the task, so a model reading them cannot tie what was
held to the task it was held in. Computed once per dataset and cached beside it (`load_grounding`).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from dataset_builder.features import OBS_IMAGE
from robodesc.data.episodes import EpisodeIndex

CLOSED_BELOW = 0.9  # gripper opening (1 = open) under which a gripper counts as closed
HELD_CROP = 40  # pixels of the held-object crop (objects are ~10 x 20 px at 128 px)
TARGET_CROP = 48  # pixels of the crop under the largest turn (a bowl is ~25 px wide)
HELD_REACH = 0.08  # m from the grasp to the held object's top (a container's mouth), along its axis
CARTESIAN_DIM = 14  # per step: 2 x (position 3, approach axis 3, turn since the start 1)
GEOMETRY_NAMES = (
    *(f"grasp_{c}" for c in "xyz"),
    "grasp_time",
    "grasp_arm",
    "grasp_opening",
    "turn_target_x",
    "turn_target_y",
    "turn_top_z",
    "turn_deg",
    "turn_rate",
    "turn_time",
    "turned_over_45",
    "turned_over_90",
    *(f"release_{c}" for c in "xyz"),
    "release_time",
    *(f"other_{c}" for c in "xyz"),
    "other_time",
    "duration_s",
)


def _turn_deg(rot_from: np.ndarray, rots: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) from `rot_from` (3, 3) to each of `rots` (T, 3, 3)."""
    cos = (np.einsum("ij,tij->t", rot_from, rots) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _first(mask: np.ndarray, default: int) -> int:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else default


def crop(image: np.ndarray, uv: np.ndarray, size: int) -> np.ndarray:
    """A `size` x `size` crop of an (H, W, 3) image centred at pixel `uv`, edges repeated outside it."""
    h = size // 2
    padded = np.pad(image, ((h, h), (h, h), (0, 0)), mode="edge")
    u = int(np.clip(round(float(uv[0])), 0, image.shape[1]))
    v = int(np.clip(round(float(uv[1])), 0, image.shape[0]))
    return padded[v : v + size, u : u + size]


def table_white(image: np.ndarray) -> np.ndarray:
    """The table's colour in an (H, W, 3) frame: the 95th percentile of the lower half, per channel."""
    lower = image[image.shape[0] // 2 :].reshape(-1, 3).astype(np.float32)
    return np.percentile(lower, 95, axis=0).astype(np.float32)


def episode_grounding(
    states: np.ndarray, start: np.ndarray | None, fps: float, geometry
) -> dict[str, np.ndarray | None]:
    """The grounding of one episode (module docstring).

    Args:
        states: (T, 14) joint trace, left arm first.
        start: (H, W, 3) uint8 start frame, or None (no crops then).
        fps: The dataset's frame rate (times in the geometry are fractions of the episode, plus its length).
        geometry: A `SceneGeometry` for the frame's size.

    Returns:
        held (HELD_CROP, HELD_CROP, 3) and target (TARGET_CROP, TARGET_CROP, 3) uint8 crops and white (3,)
        (None without a start frame), geometry (len(GEOMETRY_NAMES),) and cartesian (T, CARTESIAN_DIM).
    """
    from dataset_builder.world.scene import TABLE_TOP_Z

    n = len(states)
    pos, rot = geometry.grip_poses(states)  # (T, 2, 3), (T, 2, 3, 3)
    opening = states[:, [6, 13]]
    closed = opening < CLOSED_BELOW
    t_g = _first(closed.any(axis=1), int(np.argmin(opening.min(axis=1))))
    arm = int(np.argmin(opening[t_g]))
    grasp = pos[t_g, arm]
    turn = _turn_deg(rot[t_g, arm], rot[:, arm])
    turn[:t_g] = 0.0
    t_turn = int(np.argmax(turn))
    # how fast the largest turn was made, from half of it to all of it (a full pour tilts faster)
    t_half = min(_first(turn >= turn[t_turn] / 2, t_turn), t_turn)
    rate = (turn[t_turn] - turn[t_half]) * fps / max(t_turn - t_half, 1) / 180.0
    t_rel = t_g + _first(~closed[t_g:, arm], n - 1 - t_g)
    t_other = _first(closed[:, 1 - arm], n - 1)
    held_at = np.array([grasp[0], grasp[1], 0.5 * (grasp[2] + TABLE_TOP_Z)])
    # the held object's top at its largest turn: its upright axis at the grasp, carried by the gripper
    up = rot[t_turn, arm] @ rot[t_g, arm].T @ np.array([0.0, 0.0, 1.0])
    mouth = pos[t_turn, arm] + HELD_REACH * up
    target_at = np.array([mouth[0], mouth[1], TABLE_TOP_Z])
    feats = [
        *grasp, t_g / n, float(arm), opening[t_g, arm],
        *target_at[:2], mouth[2], turn[t_turn] / 180.0, rate, t_turn / n,
        float(np.mean(turn > 45)), float(np.mean(turn > 90)),
        *pos[t_rel, arm], t_rel / n,
        *pos[t_other, 1 - arm], t_other / n,
        n / fps,
    ]  # fmt: skip
    turned = np.stack([_turn_deg(rot[0, a], rot[:, a]) / 180.0 for a in range(2)], axis=1)  # (T, 2)
    cartesian = np.concatenate([pos, rot[..., :, 2], turned[..., None]], axis=2)  # (T, 2, 7)
    return {
        "held": None if start is None else crop(start, geometry.project(held_at)[0], HELD_CROP),
        "target": None if start is None else crop(start, geometry.project(target_at)[0], TARGET_CROP),
        "white": None if start is None else table_white(start),
        "geometry": np.asarray(feats, dtype=np.float32),
        "cartesian": cartesian.reshape(n, CARTESIAN_DIM).astype(np.float32),
    }


def build_grounding(index: EpisodeIndex, frames: Tensor, progress: bool = True) -> dict[str, Tensor]:
    """The grounding of every episode of `index` (positions as in `frames`, (N, 2, 3, S, S) uint8).

    The Cartesian traces have each episode's own length; they are returned concatenated with their
    offsets (`cartesian`, `cartesian_offsets`), as the cache stores them.
    """
    from dataset_builder.world.sim import scene_geometry

    geometry = scene_geometry(int(frames.shape[-1]))
    out: dict[str, list] = {k: [] for k in ("held", "target", "white", "geometry", "cartesian")}
    for i in tqdm(range(len(index)), desc="grounding", unit="ep", disable=not progress):
        start = frames[i, 0].permute(1, 2, 0).numpy()
        g = episode_grounding(index.joints(i).numpy(), start, index.fps, geometry)
        for k, v in g.items():
            out[k].append(torch.from_numpy(np.ascontiguousarray(v)))
    lengths = torch.tensor([len(c) for c in out["cartesian"]], dtype=torch.long)
    return {
        "held": torch.stack(out["held"]).permute(0, 3, 1, 2).contiguous(),  # (N, 3, 40, 40) uint8
        "target": torch.stack(out["target"]).permute(0, 3, 1, 2).contiguous(),  # (N, 3, 48, 48) uint8
        "white": torch.stack(out["white"]),  # (N, 3)
        "geometry": torch.stack(out["geometry"]),  # (N, G)
        "cartesian": torch.cat(out["cartesian"]),  # (sum T, 14)
        "cartesian_offsets": torch.cat([torch.zeros(1, dtype=torch.long), lengths.cumsum(0)]),
    }


GROUNDING_VERSION = "2"  # bump when what `episode_grounding` computes changes


class Grounding:
    """The grounding of a dataset's selected episodes (cached beside the dataset; `load`).

    Attributes:
        held, target: (N, 3, h, w) uint8 crops; white: (N, 3); geometry: (N, len(GEOMETRY_NAMES)).
    """

    def __init__(self, data: dict[str, Tensor], rows: Tensor) -> None:
        self.held = data["held"].index_select(0, rows)
        self.target = data["target"].index_select(0, rows)
        self.white = data["white"].index_select(0, rows)
        self.geometry = data["geometry"].index_select(0, rows)
        offsets = data["cartesian_offsets"]
        self._cartesian = [data["cartesian"][offsets[r] : offsets[r + 1]] for r in rows.tolist()]

    def cartesian(self, i: int) -> Tensor:
        """(T, CARTESIAN_DIM) Cartesian trace of position `i`, at the dataset's rate."""
        return self._cartesian[i]

    @classmethod
    def load(cls, index: EpisodeIndex, progress: bool = True) -> Grounding:
        """The grounding of `index`'s episodes, from the cache (built on first use from the frames cache)."""
        from robodesc.data.cache import cache_rows, load_frames, load_or_build

        def build(full: EpisodeIndex, progress: bool) -> dict[str, Tensor]:
            return build_grounding(full, load_frames(full, progress=progress), progress)

        side = int(index.features[OBS_IMAGE]["shape"][0])
        data = load_or_build(index, f"grounding_v{GROUNDING_VERSION}_{side}px", None, build, progress)
        return cls(data, cache_rows(data, index, "grounding"))


def example_grounding(
    states: Tensor, start: Tensor | None, fps: float, camera_size: int
) -> dict[str, Tensor]:
    """The grounding of one episode given as tensors, as ``Grounding`` holds it (for a batch of one).

    Args:
        states: (T, 14) joint trace.
        start: (3, H, W) uint8 start frame, or None.
        fps: Frame rate of the trace.
        camera_size: Side of the frames the projection is for (the start frame's, when given).
    """
    from dataset_builder.world.sim import scene_geometry

    frame = None if start is None else start.permute(1, 2, 0).numpy()
    g = episode_grounding(states.numpy(), frame, fps, scene_geometry(camera_size))
    out = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in g.items() if v is not None}
    for k in ("held", "target"):
        if k in out:
            out[k] = out[k].permute(2, 0, 1).contiguous()  # (3, h, w)
    return out
