"""Twist, Open and Pour: experts succeed, tags are measured from the simulator (determinism: its own file).

Each task runs in its own world (`WorldPool`: only the task's objects and particles are compiled).
"""

import mujoco
import numpy as np
import pytest

from dataset_builder.language.schema import Agent, Location, Quantity, Task, validate_tags

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def pool():
    from dataset_builder.episode import WorldPool

    p = WorldPool()
    yield p
    p.close()


def _run(pool, task, seed, **kw):
    from dataset_builder.episode import run_episode

    return run_episode(pool.get(task), task, seed, render=False, **kw)


# ----------------------------------------------------------------------------------------------- twist
def test_twist_turns_the_lid_while_the_jar_is_held(pool):
    from dataset_builder.tasks.twist import JAR, MIN_TURN

    agents = set()
    for seed in (0, 1):
        ep = _run(pool, Task.TWIST, seed)
        assert ep.success, ep.reason
        w = pool.get(Task.TWIST)
        assert abs(w.d.qpos[w.lid_hinge_qpos]) >= MIN_TURN
        assert w.holds(ep.spec.holder, JAR)
        assert ep.tags == validate_tags(ep.tags)
        assert ep.tags["object"] == "jar lid" and ep.tags["agent"] == ep.spec.agent.value
        agents.add(ep.spec.agent)
    assert agents == {Agent.LEFT, Agent.RIGHT}


def test_twist_spawn_regions_are_collision_free(pool):
    """At the corners of each spawn region both arms reach their grasps without touching anything."""
    from dataset_builder.tasks.twist import SPAWN
    from dataset_builder.world.ik import grip_rotation
    from policies_free_scripts.common import Motion, other
    from policies_free_scripts.twist import LID_GRIP_DEPTH, TWIST_ANGLE

    w = pool.get(Task.TWIST)
    for holder, ((x0, x1), (y0, y1)) in SPAWN.items():
        twister = other(holder)
        for x in (x0, x1):
            for y in (y0, y1):
                w.reset()
                w.place("twist_jar", (x, y))
                w.step(w.state(), n=5)
                mo = Motion(w)
                pos, _ = w.pose("twist_jar")
                R = grip_rotation((1, 0, 0), (0, 1, 0))
                mo.q[holder] = mo.solve(holder, pos + (-0.13, 0, 0.05), R, best=True)
                q_hold = mo.solve(holder, pos, R)
                assert not mo.ik[holder].in_collision(q_hold, ignore=w.body("twist_jar").geoms)
                w.d.qpos[w.arms[holder].qpos] = q_hold  # the twister plans around the holding arm
                lid = pos + (0, 0, 0.07)
                qa = mo.solve(twister, lid + (0, 0, 0.10), mo.top_down(0.0), best=True)
                mo.q[twister] = qa
                qg = mo.solve(twister, lid - (0, 0, LID_GRIP_DEPTH), mo.top_down(0.0))
                qt = qg.copy()
                qt[5] += TWIST_ANGLE
                jar = w.body("twist_jar").geoms
                for q in (qa, qg, qt):
                    assert not mo.ik[twister].in_collision(q, ignore=jar), (holder, x, y)


# ------------------------------------------------------------------------------------------------ open
def test_open_puts_the_lid_beside_the_pan(pool):
    from dataset_builder.tasks.open import measured_side

    sides = set()
    for seed in (0, 2):
        ep = _run(pool, Task.OPEN, seed)
        assert ep.success, ep.reason
        assert ep.tags == validate_tags(ep.tags) and ep.tags["object"] == "saucepan lid"
        side, _, _ = measured_side(pool.get(Task.OPEN))
        assert ep.tags["direction"] == side.value == ep.spec.side.value
        sides.add(side)
    assert sides == {Location.LEFT, Location.RIGHT}


def test_open_direction_is_where_the_lid_landed_not_the_command(pool, monkeypatch):
    """The expert aims at the other side than the spec says: the tag follows the landing."""
    from dataset_builder.tasks.open import PLACE_DISTANCE, OpenTask

    sample = OpenTask.sample

    def mirrored(self, rng, choices):
        spec = sample(self, rng, choices)
        sign = -1.0 if spec.side is Location.LEFT else 1.0  # opposite of spec.side
        spec.target_xy = (spec.pan_xy[0], spec.pan_xy[1] + sign * PLACE_DISTANCE)
        return spec

    monkeypatch.setattr(OpenTask, "sample", mirrored)
    ep = _run(pool, Task.OPEN, 0)
    assert ep.success, ep.reason
    assert ep.tags["direction"] != ep.spec.side.value


# ------------------------------------------------------------------------------------------------ pour
def test_pour_quantity_thresholds():
    from dataset_builder.tasks.pour import quantity

    assert quantity({"bowl": 16, "container": 0, "spilled": 0}) is Quantity.FULLY
    assert quantity({"bowl": 13, "container": 0, "spilled": 3}) is Quantity.FULLY
    assert quantity({"bowl": 12, "container": 4, "spilled": 0}) is Quantity.PARTIALLY  # a quarter kept
    assert quantity({"bowl": 12, "container": 1, "spilled": 3}) is None  # emptied, yet not "fully"
    assert quantity({"bowl": 6, "container": 10, "spilled": 0}) is Quantity.PARTIALLY
    assert quantity({"bowl": 3, "container": 13, "spilled": 0}) is Quantity.PARTIALLY
    assert quantity({"bowl": 2, "container": 14, "spilled": 0}) is None  # nothing to speak of
    assert quantity({"bowl": 8, "container": 3, "spilled": 5}) is None  # mostly spilled
    assert quantity({"bowl": 11, "container": 2, "spilled": 3}) is None  # emptied: not "partially"


def test_pour_never_puts_the_bowl_before_the_pouring_robots_base():
    from dataset_builder.tasks import Choices
    from dataset_builder.tasks.pour import BOWL_UNREACHABLE, PourTask

    pairs = set()
    for seed in range(400):
        spec = PourTask().sample(np.random.default_rng(seed), Choices().for_task(Task.POUR))
        pairs.add((spec.agent, spec.location))
    assert not pairs & set(BOWL_UNREACHABLE.items())
    assert len(pairs) == 2 * len(Location) - 2  # every other (agent, location) pair still occurs
    # the corner is still poured into, by the other robot
    assert {(Agent.LEFT, Location.BOTTOM_RIGHT), (Agent.RIGHT, Location.BOTTOM_LEFT)} <= pairs


def test_line_planned_whole_before_moving(pool):
    """An unreachable line raises before a single step, so the arm's target is left where it was."""
    from policies_free_scripts.common import Motion, PlanningError

    mo = Motion(pool.get(Task.POUR))
    q = mo.q[Agent.RIGHT].copy()
    _, R = mo.ik[Agent.RIGHT]._fk(q)
    with pytest.raises(PlanningError, match="no IK solution on the line"):
        list(mo.line(Agent.RIGHT, (3.0, 0.0, 1.0), R, 10))
    np.testing.assert_array_equal(mo.q[Agent.RIGHT], q)


def test_pour_robot_bases_match_the_model(pool):
    from dataset_builder.tasks.pour import BASE_XY
    from policies_free_scripts.pour import base_xy

    w = pool.get(Task.POUR)
    for side, xy in BASE_XY.items():
        np.testing.assert_allclose(base_xy(w, side), xy, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1031, 1157])
def test_pour_keeps_the_bottle_in_the_hand(pool, seed):
    """Bottles that slid out of the fingertips when grasped with the grip site on their axis (a full and a
    partial pour, both lost in the final rise) are still held at the end, not far out along the approach."""
    ep = _run(pool, Task.POUR, seed)
    assert ep.spec.object.value == "bottle"
    assert ep.success, ep.reason
    w = pool.get(Task.POUR)
    site, R = w.site_pose(ep.spec.agent)
    pos, _ = w.pose(ep.spec.body)
    # the axis along the approach, from the grip site: 10 and 2 mm measured; the drops had crept past 33 mm
    assert (R.T @ (pos - site))[2] < 0.015


@pytest.mark.slow
@pytest.mark.parametrize("plan", ["partial", "full"])
def test_pour_quantity_tag_follows_the_measured_fraction(pool, monkeypatch, plan):
    from dataset_builder.tasks.pour import (
        PARTICLE_RADIUS,
        PourTask,
        in_bowl,
        lattice_layer,
        particle_counts,
        quantity,
    )
    from dataset_builder.world.objects import GRASP_SHAPES
    from dataset_builder.world.pour_objects import pour_cavity

    sample = PourTask.sample

    def forced(self, rng, choices):
        spec = sample(self, rng, choices)
        spec.plan = plan
        return spec

    monkeypatch.setattr(PourTask, "sample", forced)
    ep = _run(pool, Task.POUR, 0)
    assert ep.success, ep.reason
    w = pool.get(Task.POUR)
    counts = particle_counts(w, ep.spec)
    assert ep.tags == validate_tags(ep.tags)
    assert ep.tags["quantity"] == quantity(counts).value == {"partial": "partially", "full": "fully"}[plan]
    assert ep.tags["object1"] == ep.spec.object.value and ep.tags["object2"] == ep.spec.bowl.value

    # The tag is read from where the particles are, whatever the plan was: move them and it changes.
    bowl, _ = w.pose(ep.spec.bowl_body)
    if plan == "partial":  # tip everything into the bowl: now it is "fully"
        for i, p in enumerate(w.particles):
            w.place(p.name, bowl + (0.015 * (i % 4 - 1.5), 0.015 * (i // 4 - 1.5), 0.0), on_table=False)
        want = "fully"
    else:  # put six back into the held container: now it is "partially"
        pos, R = w.pose(ep.spec.body)
        _, floor, r_cavity = pour_cavity(GRASP_SHAPES[ep.spec.object])
        layer = lattice_layer(r_cavity - PARTICLE_RADIUS - 0.0005, 2 * PARTICLE_RADIUS + 0.0008)
        z = -GRASP_SHAPES[ep.spec.object].height / 2 + floor + PARTICLE_RADIUS + 0.001
        inside = [p for p in w.particles if in_bowl(w, ep.spec, w.d.xpos[p.body])]
        for p, (x, y) in zip(inside[:6], layer, strict=False):
            w.place(p.name, pos + R @ np.array([x, y, z]), on_table=False)
        want = "partially"
    w.step(ep.actions[-1], n=20)  # the expert's last command keeps the container gripped and upright
    assert PourTask().tags(w, ep.spec)["quantity"] == want, particle_counts(w, ep.spec)


def test_pour_particles_ride_with_the_container_until_the_tilt(pool):
    """Carried from the settle to the tilt (collisions off), the particles are at their places in the lifted
    container after every control step and are handed back to the contact physics there, before the tilt;
    the pour still gives its tag."""
    from dataset_builder.episode import SETTLE_STEPS
    from dataset_builder.tasks import TASKS, Choices

    w = pool.get(Task.POUR)
    impl = TASKS[Task.POUR]()
    rng = np.random.default_rng(3)
    spec = impl.sample(rng, Choices().for_task(Task.POUR))
    w.set_substeps(impl.substeps)
    w.reset()
    impl.reset_internal(w, spec, rng)
    w.step(w.state(), n=SETTLE_STEPS)
    parts = w.particles[: spec.n_particles]
    geoms = np.concatenate([p.geoms for p in parts])

    c = w.body(spec.body)

    def local() -> np.ndarray:  # particle positions in the container's frame, from the free joints
        q, R = w.d.qpos[c.qpos : c.qpos + 7], np.empty(9)
        mujoco.mju_quat2Mat(R, q[3:])
        return np.array([w.d.qpos[p.qpos : p.qpos + 3] - q[:3] for p in parts]) @ R.reshape(3, 3)

    ref, z0, carried, worst, at_release = None, w.pose(spec.body)[0][2], [], 0.0, None
    for action in impl.expert(w, spec):
        carried.append(w.carrying)
        if w.carrying:
            ref = local() if ref is None else ref
            worst = max(worst, float(np.abs(local() - ref).max()))
            assert not (w.m.geom_contype[geoms] | w.m.geom_conaffinity[geoms]).any()
            lifted = w.pose(spec.body)[0][2] - z0
        elif ref is not None and at_release is None:
            at_release = float(np.abs(local() - ref).max())
            np.testing.assert_array_equal(w.m.geom_contype[geoms], np.concatenate([p.contype for p in parts]))
            assert not w.d.xfrc_applied[[p.body for p in parts]].any()
        w.step(action)
    first, last = carried.index(True), len(carried) - carried[::-1].index(True)
    assert 0 < first < last < len(carried) and all(carried[first:last])  # one stretch, not to the end
    assert lifted > 0.08  # carried up and over, not only at rest
    assert worst < 1e-9 and at_release < 1e-9, (worst, at_release)
    ok, reason = impl.check_success(w, spec)
    assert ok, reason
    assert impl.tags(w, spec)["quantity"] in {q.value for q in Quantity}
