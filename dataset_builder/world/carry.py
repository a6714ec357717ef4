"""Particles that ride rigidly with a container (`World.carry_particles`): their poses in its frame.

Quaternions are (w, x, y, z), as MuJoCo stores them in `qpos`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dataset_builder.world.indexing import Body


def _quat_left(q: np.ndarray) -> np.ndarray:
    """The (4, 4) matrix L with L @ b = q * b (Hamilton product, quaternions as w, x, y, z)."""
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def _quat_mat(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion (w, x, y, z)."""
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, q / np.linalg.norm(q))
    return out.reshape(3, 3)


@dataclass
class Carried:
    """Particles fixed in a carrier's frame (`World.carry_particles`): poses relative to its free joint."""

    carrier: Body
    parts: list[Body]
    qpos: np.ndarray  # (n, 7) qpos addresses of the particles' free joints
    dof: np.ndarray  # (n, 6) dof addresses
    p_rel: np.ndarray  # (n, 3) positions in the carrier's frame
    q_rel: np.ndarray  # (n, 4) orientations relative to the carrier's
    R_rel: np.ndarray  # (n, 3, 3) the same as rotation matrices

    @classmethod
    def of(cls, d: mujoco.MjData, carrier: Body, parts: list[Body]) -> Carried:
        """The particles `parts` fixed where they are now in the frame of `carrier`."""
        qpos = np.array([np.arange(p.qpos, p.qpos + 7) for p in parts])
        dof = np.array([np.arange(p.dof, p.dof + 6) for p in parts])
        c = d.qpos[carrier.qpos : carrier.qpos + 7]
        q_inv = c[3:] * (1.0, -1.0, -1.0, -1.0) / np.dot(c[3:], c[3:])
        pq = d.qpos[qpos]
        p_rel = (pq[:, :3] - c[:3]) @ _quat_mat(c[3:])  # R^T (p - c), row-wise
        q_rel = pq[:, 3:] @ _quat_left(q_inv).T
        R_rel = np.array([_quat_mat(q) for q in q_rel])
        return cls(carrier, parts, qpos, dof, p_rel, q_rel, R_rel)

    def sync(self, d: mujoco.MjData) -> None:
        """Puts every particle at its place in the carrier's frame, moving with the carrier."""
        c = d.qpos[self.carrier.qpos : self.carrier.qpos + 7]
        v = d.qvel[self.carrier.dof : self.carrier.dof + 6]
        R = _quat_mat(c[3:])
        offset = self.p_rel @ R.T
        d.qpos[self.qpos[:, :3]] = c[:3] + offset
        d.qpos[self.qpos[:, 3:]] = self.q_rel @ _quat_left(c[3:]).T
        # free joints: linear velocity in the world frame, angular in the body's own
        d.qvel[self.dof[:, :3]] = v[:3] + np.cross(R @ v[3:], offset)
        d.qvel[self.dof[:, 3:]] = self.R_rel.transpose(0, 2, 1) @ v[3:]  # R_rel^T w: each particle's frame
