"""SceneGeometry: grip sites as MuJoCo puts them, and projections inside what the camera renders."""

import mujoco
import numpy as np
import pytest

from dataset_builder.world.camera import STATE_ARMS
from dataset_builder.world.sim import World, scene_geometry

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def world():
    w = World(camera_size=128, include=("mug",))
    yield w
    w.close()


def test_grip_poses_match_the_simulators_sites(world):
    rng = np.random.default_rng(0)
    geometry = scene_geometry(128)
    states = np.repeat(world.state()[None], 4, axis=0)
    states[:, [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]] += rng.normal(0, 0.3, (4, 12))
    pos, rot = geometry.grip_poses(states)
    for t, s in enumerate(states):
        for a, side in enumerate(STATE_ARMS):
            world.d.qpos[world.arms[side].qpos] = s[a * 7 : a * 7 + 6]
        mujoco.mj_kinematics(world.m, world.d)
        for a, side in enumerate(STATE_ARMS):
            site = world.arms[side].site
            np.testing.assert_allclose(pos[t, a], world.d.site_xpos[site], atol=1e-12)
            np.testing.assert_allclose(rot[t, a].ravel(), world.d.site_xmat[site], atol=1e-12)
    assert pos[:, 0, 1].mean() > pos[:, 1, 1].mean()  # the left robot is the one at +y
    world.reset()


@pytest.mark.parametrize("xy", [(0.0, 0.0), (0.15, 0.25), (-0.1, -0.25), (0.2, -0.3)])
def test_projection_lands_on_the_rendered_object(world, xy):
    geometry = scene_geometry(128)
    world.place("mug", xy)
    mujoco.mj_forward(world.m, world.d)
    renderer = mujoco.Renderer(world.m, 128, 128)
    renderer.enable_segmentation_rendering()
    opt = mujoco.MjvOption()
    opt.geomgroup[0] = 0
    renderer.update_scene(world.d, camera="front", scene_option=opt)
    seg = renderer.render()
    renderer.close()
    mask = np.isin(seg[..., 0], world.body("mug").visual_geoms) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)
    (u, v), depth = geometry.project(world.pose("mug")[0])
    assert depth > 0 and mask.sum() > 20
    assert mask[int(v), int(u)]  # the body's origin projects onto its own pixels
    other = geometry.project(world.pose("mug")[0] + np.array([0.0, 0.1, 0.0]))[0]
    assert not mask[int(other[1]), int(np.clip(other[0], 0, 127))]  # 10 cm aside is off the mug
