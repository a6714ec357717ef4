"""The experts' steps and the grounded answers, against what the simulator does and renders live."""

import json

import mujoco
import numpy as np
import pytest

from dataset_builder.grounding import MIN_PIXELS, things, vqa_rows
from dataset_builder.language.schema import Task
from dataset_builder.language.steps import TASK_STEPS, Role
from dataset_builder.language.tagsets import other_agent
from dataset_builder.world.camera import RENDER_MSAA, camera_options, mask_box

pytestmark = [pytest.mark.sim, pytest.mark.slow]
EVERY = 4  # 5 fps


@pytest.fixture(scope="module")
def pool():
    from dataset_builder.episode import WorldPool

    p = WorldPool()
    yield p
    p.close()


@pytest.mark.parametrize("task", list(Task), ids=lambda t: t.value)
def test_each_expert_takes_its_tasks_steps_in_order(pool, task):
    from dataset_builder.episode import run_episode

    ep = run_episode(pool.get(task), task, 21, record_every=EVERY, render=False)
    assert ep.success, ep.reason
    who = {r: ep.tags.get(r.value) for r in (Role.AGENT, Role.GIVER, Role.RECEIVER)}
    who[Role.HOLDER] = other_agent(ep.tags["agent"]) if "agent" in ep.tags else None
    assert [(s.kind, s.agent) for _, s in ep.steps] == [(k, who[r]) for k, r in TASK_STEPS[task]]
    assert [t for t, _ in ep.steps][0] == 0 and len(ep.step_states) == len(ep.steps)
    frames = [f for f, _, _ in ep.step_frames()]
    assert frames[0] == 0 and frames == sorted(set(frames)) and frames[-1] < len(ep.states)
    np.testing.assert_array_equal(ep.step_states[0], ep.states[0])  # the first step starts at frame 0


def test_vqa_boxes_and_keypoints_match_the_live_render(pool, monkeypatch):
    """Boxes from the segmentation render of each frame's recorded positions equal those of a segmentation
    rendered live at that frame (a renderer of the test's own), and the keypoint is the grip site there."""
    from dataset_builder.episode import run_episode

    world = pool.get(Task.OPEN)
    live, sites = [], []
    world.m.vis.quality.offsamples = RENDER_MSAA  # as the camera frames are rendered
    renderer = mujoco.Renderer(world.m, world.camera_size, world.camera_size)
    renderer.enable_segmentation_rendering()
    original = world.render

    def render():
        renderer.update_scene(world.d, camera="front", scene_option=camera_options())
        seg = renderer.render()
        live.append(np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1))
        sites.append({side.value: world.site_pose(side)[0] for side in world.arms})
        return original()

    monkeypatch.setattr(world, "render", render)
    ep = run_episode(world, Task.OPEN, 8, record_every=EVERY)
    renderer.close()
    assert ep.success and len(live) == len(ep.states)
    objects = things(world, ep)
    rows, centres = vqa_rows(world, ep, [(f, s) for f, s, _ in ep.step_frames()], fps=20 // EVERY)
    answers = {round(r["timestamp"] * 5): json.loads(r["content"]) for r in rows if r["role"] == "assistant"}
    boxes = {f: a for f, a in answers.items() if "detections" in a}
    assert set(boxes) == {0, len(ep.states) - 1} and set(centres) == {str(f) for f in boxes}
    for frame, answer in boxes.items():
        np.testing.assert_array_equal(world.geometry.segment(ep.poses[frame]), live[frame])
        want = {
            t.label: list(mask_box(np.isin(live[frame], t.geoms)))
            for t in objects
            if np.isin(live[frame], t.geoms).sum() >= MIN_PIXELS
        }
        assert {d["label"]: d["bbox"] for d in answer["detections"]} == want
        assert len(want) == 2  # the saucepan and its lid
    ((frame, point),) = [(f, a) for f, a in answers.items() if "point" in a]
    (u, v), _ = world.geometry.project(sites[frame][ep.tags["agent"]])
    assert point["label"] == ep.tags["agent"].split()[0] + " gripper"
    np.testing.assert_allclose(point["point"], [u, v], atol=0.051)
    count = next(a for a in answers.values() if "count" in a)
    assert count == {"label": "object", "count": 2}
    held = next(a for a in answers.values() if "attribute" in a)
    assert held == {"label": "saucepan lid", "attribute": "held by", "value": ep.tags["agent"]}
