"""Limit-aware damped-least-squares IK for one UR5e, on a scratch MjData (the live state is untouched).

DLS restricted to the 6 arm dofs, joint-limit clamping, a null-space pull towards a posture (the previous
waypoint's solution, which keeps successive waypoints on one IK branch), and multi-seed restarts with a
collision check for poses where plain DLS lands on a branch that puts the wrist into the table. About 2 ms
per solve.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dataset_builder.language.schema import Agent


@dataclass
class IKResult:
    """Outcome of one IK solve."""

    q: np.ndarray  # (6,) joint angles
    pos_err: float  # meters
    rot_err: float  # radians
    ok: bool


def grip_rotation(approach, close) -> np.ndarray:
    """Grip-site rotation with site z along `approach` and site x (finger closing) along `close`."""
    z = np.asarray(approach, float)
    z = z / np.linalg.norm(z)
    x = np.asarray(close, float)
    x = x - z * (x @ z)
    x = x / np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _rot_err(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, (R_target @ R.T).reshape(-1))
    v = np.empty(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


class ArmIK:
    """IK for one arm of a `World`.

    Args:
        world: The world (its model and a scratch MjData are used).
        side: Which arm.
    """

    def __init__(self, world, side: Agent):
        self.w = world
        self.arm = world.arms[side]
        self.d = world.scratch
        self.jacp = np.zeros((3, world.m.nv))
        self.jacr = np.zeros((3, world.m.nv))

    def _fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.d.qpos[self.arm.qpos] = q
        mujoco.mj_kinematics(self.w.m, self.d)
        mujoco.mj_comPos(self.w.m, self.d)
        s = self.arm.site
        return self.d.site_xpos[s].copy(), self.d.site_xmat[s].reshape(3, 3).copy()

    def solve(self, pos, R, q0: np.ndarray, posture: np.ndarray | None = None, iters: int = 200) -> IKResult:
        """Solves for a grip-site pose from initial guess `q0` (6,), pulled towards `posture`."""
        self.d.qpos[:] = self.w.d.qpos  # other bodies where they are now (for collision checks)
        q = np.clip(q0.astype(float), self.arm.lo + 0.02, self.arm.hi - 0.02)
        posture = q.copy() if posture is None else posture
        pos = np.asarray(pos, float)
        eye = np.eye(6)
        for _ in range(iters):
            p, Rc = self._fk(q)
            e = np.concatenate([pos - p, _rot_err(R, Rc)])
            if np.linalg.norm(e[:3]) < 1e-4 and np.linalg.norm(e[3:]) < 1e-3:
                break
            mujoco.mj_jacSite(self.w.m, self.d, self.jacp, self.jacr, self.arm.site)
            J = np.vstack([self.jacp[:, self.arm.dof], self.jacr[:, self.arm.dof]])
            Jp = J.T @ np.linalg.inv(J @ J.T + 1e-4 * eye)
            dq = Jp @ e + (eye - Jp @ J) @ (0.05 * (posture - q))
            q = np.clip(q + np.clip(dq, -0.3, 0.3), self.arm.lo + 0.02, self.arm.hi - 0.02)
        p, Rc = self._fk(q)
        pe, re = float(np.linalg.norm(pos - p)), float(np.linalg.norm(_rot_err(R, Rc)))
        return IKResult(q, pe, re, pe < 2e-3 and re < 1e-2)

    def in_collision(self, q: np.ndarray, ignore: np.ndarray | None = None, tol: float = 0.002) -> bool:
        """True if the arm at `q` penetrates anything but itself (and the `ignore` geoms) by > tol."""
        self.d.qpos[:] = self.w.d.qpos
        self.d.qpos[self.arm.qpos] = q
        mujoco.mj_forward(self.w.m, self.d)
        own = set(self.arm.geoms.tolist())
        skip = set() if ignore is None else set(np.asarray(ignore).tolist())
        for i in range(self.d.ncon):
            c = self.d.contact[i]
            a, b = c.geom1 in own, c.geom2 in own
            if a == b or c.dist > -tol:
                continue
            other = c.geom2 if a else c.geom1
            if other not in skip:
                return True
        return False

    def solve_best(self, pos, R, q_prev: np.ndarray, ignore=None, n_seeds: int = 12) -> IKResult:
        """Multi-seed IK: the collision-free solution closest to `q_prev` (fixed, deterministic seeds)."""
        seeds = [q_prev]
        rng = np.random.default_rng(12345)  # fixed: the seed set is part of the algorithm, not the episode
        for _ in range(n_seeds):
            s = q_prev.copy()
            s[:3] += rng.uniform(-0.5, 0.5, 3)
            s[3:] += rng.choice([-np.pi, 0.0, np.pi], 3)
            seeds.append(s)
        best = None
        for s in seeds:
            r = self.solve(pos, R, s, posture=s)
            if not r.ok or self.in_collision(r.q, ignore):
                continue
            r_cost = float(np.abs(r.q - q_prev).sum())
            if best is None or r_cost < best[0]:
                best = (r_cost, r)
        if best is None:
            return IKResult(q_prev.copy(), np.inf, np.inf, False)
        return best[1]
