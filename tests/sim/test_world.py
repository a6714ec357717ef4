import hashlib
import json

import mujoco
import numpy as np
import pytest

from dataset_builder.language.schema import Agent, Color, Task, validate_tags

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def world():
    from dataset_builder.world.sim import World

    w = World()
    yield w
    w.close()


def test_state_is_left_arm_first_with_named_gripper_opening(world):
    from dataset_builder.world.sim import STATE_NAMES

    world.reset()
    s = world.state()
    assert s.shape == (14,) and s.dtype == np.float32
    assert STATE_NAMES[0] == "left_shoulder_pan" and STATE_NAMES[7] == "right_shoulder_pan"
    np.testing.assert_allclose(s[:6], world.d.qpos[world.arms[Agent.LEFT].qpos], atol=1e-6)
    np.testing.assert_allclose(s[7:13], world.d.qpos[world.arms[Agent.RIGHT].qpos], atol=1e-6)
    assert s[6] == pytest.approx(1.0, abs=0.05) and s[13] == pytest.approx(1.0, abs=0.05)  # open at reset


def test_left_robot_is_at_plus_y(world):
    world.reset()
    left, _ = world.site_pose(Agent.LEFT)
    right, _ = world.site_pose(Agent.RIGHT)
    assert left[1] > 0.2 and right[1] < -0.2


def test_every_thesis_object_is_in_the_model(world):
    names = set(world.bodies)
    for kind in (
        "mug",
        "soda_can",
        "jar",
        "glass",
        "bottle",
        "big_circular_bowl",
        "small_circular_bowl",
        "big_square_bowl",
        "small_square_bowl",
        "twist_jar",
        "saucepan",
        "saucepan_lid",
    ):
        assert kind in names
    assert world.particles, "pour needs particles"


def test_place_color_and_park(world):
    from dataset_builder.world.sim import COLOR_RGBA

    world.reset()
    assert world.pose("mug")[0][2] < 0  # parked below the floor
    world.place("mug", (0.0, 0.1), 0.0, Color.BLUE)
    world.step(world.state(), n=5)
    pos, _ = world.pose("mug")
    assert pos[2] > 0.8 and abs(pos[1] - 0.1) < 0.01  # resting on the table
    vis = world.body("mug").visual_geoms
    np.testing.assert_allclose(world.m.geom_rgba[vis[0]], COLOR_RGBA[Color.BLUE])
    world.reset()
    assert world.pose("mug")[0][2] < 0


def test_carried_particles_follow_their_carrier_reset_drops_them_and_a_world_may_refuse(world):
    world.reset()
    assert world.particles, "the default world holds Pour's particles"
    world.place("mug", (0.0, 0.1), 0.0)
    for i, p in enumerate(world.particles[:3]):
        world.place(p.name, (0.0, 0.1, 0.95 + 0.02 * i), on_table=False)
    with pytest.raises(ValueError, match=r"1\.\."):
        world.carry_particles("mug", 0)
    world.carry_particles("mug", 3)
    assert world.carrying
    with pytest.raises(ValueError, match="carried already"):
        world.carry_particles("mug", 3)
    mug = world.body("mug")

    def in_mug() -> np.ndarray:  # particle positions in the mug's frame, from the free joints
        q = world.d.qpos[mug.qpos : mug.qpos + 7]
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, q[3:])
        rel = np.array([world.d.qpos[p.qpos : p.qpos + 3] - q[:3] for p in world.particles[:3]])
        return rel @ R.reshape(3, 3)

    before = in_mug()
    world.d.qvel[mug.dof : mug.dof + 3] = (1.0, 0.0, 0.0)  # the mug slides and tips; they go with it
    world.step(world.state(), n=3)
    assert world.d.qpos[mug.qpos] > 0.01
    np.testing.assert_allclose(in_mug(), before, atol=1e-9)  # put back after the step
    world.reset()
    assert not world.carrying
    world.release_particles()  # nothing carried: a no-op
    assert not world.carrying
    world.carry_enabled = False  # a World(carry_particles=False): left to the physics
    try:
        world.carry_particles("mug", 3)
        assert not world.carrying
    finally:
        world.carry_enabled = True


def test_render_shows_a_placed_object(world):
    world.reset()
    empty = world.render().astype(int)
    world.place("mug", (0.0, 0.0), 0.0, Color.RED)
    world.step(world.state(), n=2)
    img = world.render().astype(int)
    assert img.shape == (128, 128, 3)
    changed = np.abs(img - empty).sum(-1) > 60
    assert changed.sum() > 10, "the red mug should change some pixels"
    redish = (img[..., 0] > 120) & (img[..., 1] < 80) & (img[..., 2] < 80)
    assert redish.sum() > 5


def test_visual_meshes_are_decimated_collision_meshes_untouched(world):
    from dataset_builder.world.lowpoly import visual_mesh_names
    from dataset_builder.world.scene import BimanualTable

    full = BimanualTable(lowpoly=False)
    try:
        m_full = full.sim.model._model
        vis = visual_mesh_names(full.model.get_xml())
        assert vis, "the robots have visual-only meshes"

        def faces(m, names):
            return sum(int(m.mesh_facenum[i]) for i in range(m.nmesh) if m.mesh(i).name in names)

        col = {m_full.mesh(i).name for i in range(m_full.nmesh)} - vis
        assert faces(world.m, vis) < 0.5 * faces(m_full, vis)
        assert faces(world.m, col) == faces(m_full, col)  # physics geometry unchanged
    finally:
        full.close()


@pytest.mark.parametrize("task", [Task.PICK, Task.EXCHANGE])
def test_expert_succeeds_and_tags_are_valid(world, task):
    from dataset_builder.episode import run_episode

    for seed in (11, 12):
        ep = run_episode(world, task, seed, render=False)
        assert ep.success, ep.reason
        assert validate_tags(ep.tags) == ep.tags and ep.tags["task"] == task.value
        assert ep.states.shape == ep.actions.shape and ep.states.shape[1] == 14


def test_failure_is_detected_from_the_simulator(world, monkeypatch):
    """An expert whose gripper never closes must be reported as failed."""
    from dataset_builder.episode import run_episode
    from dataset_builder.tasks.pick import PickTask
    from policies_free_scripts import pick as pick_expert
    from policies_free_scripts.common import Motion

    def lazy(world, spec, steps=None, fault=None):
        mo = Motion(world, steps)
        yield from mo.hold(20)

    monkeypatch.setattr(pick_expert, "expert", lazy)
    ep = run_episode(world, Task.PICK, 11, render=False)
    assert not ep.success and "above its rest height" in ep.reason and ep.tags == {}
    assert PickTask().name is Task.PICK


def test_different_seeds_differ(world):
    from dataset_builder.episode import run_episode

    a = run_episode(world, Task.PICK, 1, render=False)
    b = run_episode(world, Task.PICK, 2, render=False)
    assert json.dumps(a.spec.to_dict()) != json.dumps(b.spec.to_dict())
    assert hashlib.sha1(a.states.tobytes()).digest() != hashlib.sha1(b.states.tobytes()).digest()


def test_each_task_steps_its_own_physics_timestep_in_a_shared_world(world):
    """Pick and Exchange share one compiled world; each episode runs at its task's substeps, whatever ran
    before, so a Pick episode is the same after an Exchange one as on its own."""
    from dataset_builder.episode import run_episode
    from dataset_builder.tasks import TASKS
    from dataset_builder.world.sim import CONTROL_HZ

    assert TASKS[Task.PICK].substeps == 16 and TASKS[Task.EXCHANGE].substeps == 25
    first = run_episode(world, Task.PICK, 5, render=False)
    assert world.substeps == 16 and world.m.opt.timestep == pytest.approx(1 / (CONTROL_HZ * 16))
    run_episode(world, Task.EXCHANGE, 6, render=False)
    assert world.substeps == 25 and world.m.opt.timestep == pytest.approx(0.002)
    again = run_episode(world, Task.PICK, 5, render=False)
    assert np.array_equal(first.states, again.states) and first.success and again.success
    with pytest.raises(ValueError, match="substeps"):
        world.set_substeps(0)


def test_the_servos_track_the_same_under_euler_as_under_robosuites_implicitfast(world):
    """The arms' servo damping is far inside explicit Euler's stability bound: a 0.6 rad step of every
    joint of both arms ends at the same place under both integrators, at both physics steps in use."""
    from dataset_builder.world.sim import INTEGRATOR, World

    assert INTEGRATOR == "euler" and world.m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    step = np.array([0.4, -0.3, 0.3, -0.5, 0.5, 0.6])
    for substeps in (16, 25):
        traj = {}
        for integrator in ("euler", "implicitfast"):
            w = World(include=("soda_can",), n_particles=0, integrator=integrator)
            w.set_substeps(substeps)
            action = w.state().copy()
            action[:6] += step
            action[7:13] -= step
            action[[6, 13]] = 0.0  # the grippers close meanwhile
            rows = []
            for _ in range(40):
                w.step(action)
                rows.append(w.state())
            assert not w.unstable
            traj[integrator] = np.array(rows)
            w.close()
        euler, implicit = traj["euler"], traj["implicitfast"]
        arms = np.r_[0:6, 7:13]
        assert np.abs(euler[:, arms] - implicit[:, arms]).max() < 0.04  # along the way (rad)
        np.testing.assert_allclose(euler[-1, arms], implicit[-1, arms], atol=1e-4)  # where they end
        assert np.abs(euler[-1, arms] - action[arms]).max() < 0.01  # on target
    with pytest.raises(ValueError, match="integrator"):
        World(include=("soda_can",), n_particles=0, integrator="rk4")


def test_an_episode_through_a_simulator_blow_up_is_a_failure(world, monkeypatch):
    """MuJoCo resets the state by itself after a NaN acceleration; the episode must not count as done."""
    import mujoco

    from dataset_builder.episode import run_episode
    from policies_free_scripts import pick as pick_expert

    real = pick_expert.expert

    def blows_up(world, spec, steps=None, fault=None):
        for t, action in enumerate(real(world, spec, steps, fault)):
            if t == 5:
                world.d.qacc_warmstart[:] = np.nan  # what an unstable contact leaves behind
                world.d.qvel[0] = np.inf
            yield action

    assert not world.unstable
    monkeypatch.setattr(pick_expert, "expert", blows_up)
    ep = run_episode(world, Task.PICK, 11, render=False)
    assert world.d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0
    assert not ep.success and "unstable" in ep.reason and ep.tags == {}
    world.reset()
    assert not world.unstable
