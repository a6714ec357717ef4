"""Where things are in the front camera's image: forward kinematics of the grip sites and projection.

Both the recorder (grounded language: keypoints and boxes in pixel coordinates of the stored frames) and
the captioner (where the gripper closed, so where the held object stood in the start frame) need the same
two facts about the fixed scene: where each arm's grip site is for a 14-d state, and where a world point
lands in a `camera_size` frame of the front camera. `SceneGeometry` answers both from the compiled model,
with MuJoCo's own kinematics (`mj_kinematics`) on a scratch state, so it cannot drift from what the
simulator renders. Given the poses the simulator rendered a frame from (`Poses`) it also renders which
geom every pixel of that frame shows (`segment`, occlusion included), the source of bounding boxes
(`mask_box`).

Pixel convention: (u, v) with u to the right and v down, (0, 0) the top-left corner of the top-left pixel,
so pixel (i, j) of an image array covers u in [j, j + 1) and v in [i, i + 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dataset_builder.language.schema import Agent
from dataset_builder.world.scene import FRONT_CAMERA

RENDER_MSAA = 0  # offscreen multisamples (see `World.render`)


def camera_options() -> mujoco.MjvOption:
    """What the front camera shows: visual geoms only (collision geoms render as coloured robots)."""
    opt = mujoco.MjvOption()
    opt.geomgroup[0] = 0
    opt.sitegroup[:] = 0
    return opt


# State layout (`World.state`): left arm first, 6 joint angles + 1 gripper opening per arm.
STATE_ARMS = (Agent.LEFT, Agent.RIGHT)
ARM_DOF = 6
STATE_PER_ARM = ARM_DOF + 1


@dataclass(frozen=True)
class Poses:
    """Where everything was when a frame was rendered: what the camera drew it from.

    After `mj_step` the simulator's geom and body poses are those of the last substep's start, not of its
    final `qpos`, and a frame is rendered from them; so these are kept, not recomputed from `qpos`.

    Attributes:
        geom_xpos: (ngeom, 3) geom positions.
        geom_xmat: (ngeom, 9) geom rotations.
        body_xpos: (nbody, 3) body positions.
    """

    geom_xpos: np.ndarray
    geom_xmat: np.ndarray
    body_xpos: np.ndarray

    @classmethod
    def of(cls, d: mujoco.MjData) -> Poses:
        """A copy of the poses in `d` now."""
        return cls(d.geom_xpos.copy(), d.geom_xmat.copy(), d.xpos.copy())


class SceneGeometry:
    """Grip-site kinematics and the front camera's projection of one compiled world.

    Args:
        world: A `dataset_builder.world.sim.World`; only its model and arm indices are read (a scratch
            `MjData` is used, the world's own state is never touched).
        camera_size: Side (pixels) of the square frames the projection is for.
    """

    def __init__(self, world, camera_size: int):
        self.m = world.m
        self.d = mujoco.MjData(self.m)
        self.camera_size = camera_size
        self._renderer: mujoco.Renderer | None = None
        self._arm_qpos = [world.arms[side].qpos for side in STATE_ARMS]
        self._sites = [world.arms[side].site for side in STATE_ARMS]
        cam = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_CAMERA, FRONT_CAMERA)
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_camlight(self.m, self.d)
        self.cam_pos = self.d.cam_xpos[cam].copy()
        self.cam_rot = self.d.cam_xmat[cam].reshape(3, 3).copy()  # columns: camera x, y, z in the world
        fovy = np.deg2rad(self.m.cam_fovy[cam])
        self.focal = 0.5 * camera_size / np.tan(0.5 * fovy)  # pixels (square pixels, fovy = fovx)

    def grip_poses(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of both grip sites for each 14-d state.

        Args:
            states: (T, 14) states, left arm first (`World.state`).

        Returns:
            positions (T, 2, 3) and rotation matrices (T, 2, 3, 3), arm 0 the left robot; the site's z axis
            is the approach direction and its x axis the closing direction.
        """
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != STATE_PER_ARM * len(STATE_ARMS):
            raise ValueError(f"states must be (T, 14); got {states.shape}")
        pos = np.empty((len(states), 2, 3))
        rot = np.empty((len(states), 2, 3, 3))
        for t, s in enumerate(states):
            for a, qpos in enumerate(self._arm_qpos):
                self.d.qpos[qpos] = s[a * STATE_PER_ARM : a * STATE_PER_ARM + ARM_DOF]
            mujoco.mj_kinematics(self.m, self.d)
            for a, site in enumerate(self._sites):
                pos[t, a] = self.d.site_xpos[site]
                rot[t, a] = self.d.site_xmat[site].reshape(3, 3)
        return pos, rot

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates of world points in a `camera_size` frame of the front camera.

        Args:
            points: (..., 3) world positions (m).

        Returns:
            uv (..., 2) pixel coordinates (module docstring) and depth (...) along the viewing axis (m);
            points behind the camera have depth <= 0 and meaningless uv.
        """
        local = (np.asarray(points, dtype=np.float64) - self.cam_pos) @ self.cam_rot  # (..., 3) camera frame
        depth = -local[..., 2]  # MuJoCo cameras look along their -z axis
        safe = np.where(depth > 1e-9, depth, np.nan)
        half = 0.5 * self.camera_size
        u = half + self.focal * local[..., 0] / safe
        v = half - self.focal * local[..., 1] / safe  # camera y is up, image v is down
        return np.stack([u, v], axis=-1), depth

    def segment(self, poses: Poses) -> np.ndarray:
        """(H, W) id of the geom each pixel of a frame rendered from `poses` shows; -1 where none.

        The same camera, size and visible geom groups as `World.render` (without multisampling, which would
        blend ids at the edges), so a mask is exactly the object's pixels in the stored frame.
        """
        if self._renderer is None:
            self.m.vis.quality.offsamples = RENDER_MSAA
            self._renderer = mujoco.Renderer(self.m, self.camera_size, self.camera_size)
            self._renderer.enable_segmentation_rendering()
            self._options = camera_options()
        self.d.geom_xpos[:] = poses.geom_xpos
        self.d.geom_xmat[:] = poses.geom_xmat
        self._renderer.update_scene(self.d, camera=FRONT_CAMERA, scene_option=self._options)
        seg = self._renderer.render()
        return np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1)

    def close(self) -> None:
        """Frees the segmentation renderer's GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """The box (x_min, y_min, x_max, y_max) around a pixel mask, in the pixel convention above.

    Pixel (i, j) covers u in [j, j + 1), v in [i, i + 1), so the box's maxima are one past the last column
    and row; None for an empty mask.
    """
    rows, cols = np.nonzero(mask)
    if not len(rows):
        return None
    return int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1
