"""Grounding read off the joint trace: the first grasp is where the held object stood, the largest turn is
over the bowl, the crops show the object's pixels; nothing in it depends on the task's name."""

import numpy as np
import pytest

from dataset_builder.episode import WorldPool, run_episode
from dataset_builder.world.sim import scene_geometry
from robodesc.data.grounding import GEOMETRY_NAMES, HELD_CROP, episode_grounding

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def worlds():
    pool = WorldPool(camera_size=128)
    yield pool
    pool.close()


def _grounding(worlds, task, seed):
    ep = run_episode(worlds.for_episode(task, seed, "standard"), task, seed, record_every=4)
    assert ep.success, ep.reason
    g = episode_grounding(ep.states, ep.frames[0], 5.0, scene_geometry(128))
    return ep, g, dict(zip(GEOMETRY_NAMES, g["geometry"], strict=True))


@pytest.mark.parametrize("task,seed", [("pick", 3), ("exchange", 4), ("pour", 5)])
def test_first_grasp_is_at_the_held_object(worlds, task, seed):
    ep, g, geo = _grounding(worlds, task, seed)
    xy = np.array(ep.spec.xy)
    assert np.hypot(geo["grasp_x"] - xy[0], geo["grasp_y"] - xy[1]) < 0.06  # within the object's reach
    # the crop's centre shows the object: it differs from the plain table around it
    crop = g["held"].astype(float)
    centre = crop[HELD_CROP // 2 - 4 : HELD_CROP // 2 + 4, HELD_CROP // 2 - 4 : HELD_CROP // 2 + 4]
    assert np.abs(centre - g["white"]).mean() > 40
    assert g["cartesian"].shape == (len(ep.states), 14)


def test_largest_turn_of_a_pour_is_over_its_bowl(worlds):
    ep, g, geo = _grounding(worlds, "pour", 7)
    assert geo["turn_deg"] * 180 > 70
    bowl = np.array(ep.spec.bowl_xy)
    assert np.hypot(geo["turn_target_x"] - bowl[0], geo["turn_target_y"] - bowl[1]) < 0.1
    target = g["target"].astype(float)
    assert np.abs(target - g["white"]).mean(axis=2).max() > 60  # the bowl's pixels are in the crop


def test_a_pick_turns_little_and_the_left_robot_is_arm_0(worlds):
    ep, _, geo = _grounding(worlds, "pick", 3)
    assert geo["turn_deg"] * 180 < 60
    assert geo["grasp_arm"] == (0.0 if ep.tags["agent"] == "left robot" else 1.0)
