"""Generalization conditions (thesis Table 4.3) in the simulator: what each one changes, and what not.

Every test compares an episode under a condition with the standard episode of the same seed.
"""

import dataclasses

import numpy as np
import pytest

from dataset_builder.conditions import draw_perturbation
from dataset_builder.language.schema import Task

pytestmark = pytest.mark.sim

FAST_TASKS = [Task.PICK, Task.EXCHANGE, Task.TWIST, Task.OPEN]


@pytest.fixture(scope="module")
def pool():
    from dataset_builder.episode import WorldPool

    p = WorldPool(camera_size=48)
    yield p
    p.close()


def _run(pool, task, seed, condition, **kw):
    from dataset_builder.episode import run_episode

    kw.setdefault("render", False)
    return run_episode(pool.for_episode(task, seed, condition), task, seed, condition=condition, **kw)


def _spec(ep) -> dict:
    return dataclasses.asdict(ep.spec)


# ------------------------------------------------------------------------------------------- lighting
def test_lighting_changes_the_image_but_not_the_physics(pool):
    seed = 3
    std = _run(pool, Task.PICK, seed, "standard", render=True, record_every=20)
    lit = _run(pool, Task.PICK, seed, "lighting", render=True, record_every=20)
    assert lit.perturbation.light is not None and std.perturbation.light is None
    assert std.success and lit.success
    np.testing.assert_array_equal(lit.states, std.states)
    np.testing.assert_array_equal(lit.actions, std.actions)
    assert _spec(lit) == _spec(std)
    diff = np.abs(lit.frames.astype(int) - std.frames.astype(int)).mean()
    assert diff > 5.0, diff  # a visibly different picture
    # the next standard episode renders with the default lights again (World.reset restores them)
    again = _run(pool, Task.PICK, seed, "standard", render=True, record_every=20)
    np.testing.assert_array_equal(again.frames, std.frames)


def test_lighting_draws_differ_between_episodes():
    lights = {draw_perturbation("lighting", s).light for s in range(6)}
    assert len(lights) == 6
    for light in lights:
        assert all(0.0 < c <= 1.0 for c in light.color) and light.intensity > 0


# ----------------------------------------------------------------------------------- object variation
def _seed_with_variant(condition="object_variation", start=0) -> int:
    return next(s for s in range(start, start + 50) if draw_perturbation(condition, s).variant != "standard")


@pytest.mark.parametrize("task", FAST_TASKS)
def test_object_variation_changes_the_geometry_and_succeeds(pool, task):
    seed = _seed_with_variant()
    ep = _run(pool, task, seed, "object_variation")
    assert ep.success, ep.reason
    variant = ep.perturbation.variant
    world, std_world = pool.get(task, variant), pool.get(task)
    assert world.shapes.name == variant != "standard"
    name = getattr(ep.spec, "body", None) or getattr(ep.spec, "lid", None)
    if task is Task.OPEN:
        name = "saucepan"
    geoms, std_geoms = world.body(name).geoms, std_world.body(name).geoms
    # the compiled model itself differs: geom sizes, and the mass MuJoCo derived from them
    assert not np.allclose(world.m.geom_size[geoms], std_world.m.geom_size[std_geoms])
    b, std_b = world.body(name).body, std_world.body(name).body
    assert world.m.body_subtreemass[b] != pytest.approx(std_world.m.body_subtreemass[std_b], rel=1e-3)
    np.testing.assert_allclose(world.body(name).half_height * 2, _height(world, task, ep.spec), atol=2e-3)


def _height(world, task, spec) -> float:
    s = world.shapes
    if task is Task.TWIST:
        return 2 * s.jar.half_height  # the jar rests on its body (the lid sits on top)
    if task is Task.OPEN:
        return s.pan.height
    return s.grasp[spec.object].height


def test_every_variant_fits_the_gripper_and_holds_the_particles():
    from dataset_builder.tasks.pour import N_PARTICLES, PARTICLE_RADIUS, lattice_layer
    from dataset_builder.world.pour_objects import pour_cavity
    from dataset_builder.world.variants import MIN_POUR_SOLID, VARIANTS
    from policies_free_scripts.pour import GRASP_HEIGHT

    assert MIN_POUR_SOLID >= GRASP_HEIGHT + 0.015  # the pads reach ~15 mm above the grip site
    assert len(VARIANTS) >= 4
    for v in VARIANTS.values():
        for obj, shape in v.grasp.items():
            assert 2 * shape.radius <= 0.076, (v.name, obj)
            r_open, floor, r_cavity = pour_cavity(shape)
            layer = lattice_layer(r_cavity - PARTICLE_RADIUS - 0.0005, 2 * PARTICLE_RADIUS + 0.0008)
            layers = -(-N_PARTICLES // len(layer))
            top = floor + layers * (2 * PARTICLE_RADIUS + 0.0008) + 0.0005
            assert top <= shape.height - shape.neck_height, (v.name, obj, layers)  # filled below the rim
            assert floor >= MIN_POUR_SOLID - 1e-9, (v.name, obj)  # Pour grips the solid body
        assert 2 * v.jar.lid_radius <= 0.076
        assert v.pan.lid_radius > v.pan.radius


# ----------------------------------------------------------------------------------- motion variation
@pytest.mark.parametrize("task", FAST_TASKS)
def test_motion_variation_changes_the_joint_trace_and_succeeds(pool, task):
    seed = 4
    std = _run(pool, task, seed, "standard")
    mov = _run(pool, task, seed, "motion_variation")
    assert std.success and mov.success, mov.reason
    yaw = mov.perturbation.yaw
    assert np.deg2rad(10) <= abs(yaw) <= np.deg2rad(40)
    n = min(len(std.actions), len(mov.actions))
    assert float(np.abs(mov.actions[:n] - std.actions[:n]).max()) > 0.1  # a different motion (rad)
    # the object of interest is turned from its standard heading by the drawn offset
    a, b = _spec(std), _spec(mov)
    key = "pan_yaw" if task is Task.OPEN else "yaw"
    assert b[key] - a[key] == pytest.approx(yaw)
    # everything the episode's own generator drew is the standard episode's
    changed = {"yaw", "pan_yaw", "grip_yaw", "target_xy", "approach_yaw"}
    same = {k for k in a if k not in changed}
    assert {k: a[k] for k in same} == {k: b[k] for k in same}


# ----------------------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("condition", ["cogent_action", "lighting", "object_variation", "motion_variation"])
def test_every_condition_is_deterministic(pool, condition):
    from dataset_builder.conditions import condition_choices
    from dataset_builder.tasks import Choices

    task = Task.EXCHANGE if condition == "cogent_action" else Task.PICK
    choices = condition_choices(condition, Choices())
    seed = _seed_with_variant() if condition == "object_variation" else 7
    kw = {"choices": choices, "render": condition == "lighting", "record_every": 10}
    one = _run(pool, task, seed, condition, **kw)
    two = _run(pool, task, seed, condition, **kw)
    assert one.success, one.reason
    assert one.perturbation == two.perturbation
    np.testing.assert_array_equal(one.states, two.states)
    np.testing.assert_array_equal(one.actions, two.actions)
    np.testing.assert_array_equal(one.frames, two.frames)
    assert one.tags == two.tags


def test_a_world_of_the_wrong_variant_is_refused(pool):
    from dataset_builder.episode import run_episode

    seed = _seed_with_variant()
    with pytest.raises(ValueError, match="for_episode"):
        run_episode(pool.get(Task.PICK), Task.PICK, seed, render=False, condition="object_variation")


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["object_variation", "motion_variation"])
def test_pour_under_a_condition_succeeds(pool, condition):
    seed = _seed_with_variant(condition) if condition == "object_variation" else 0
    ep = _run(pool, Task.POUR, seed, condition)
    assert ep.success, ep.reason


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "variant"), [(5, "wide"), (7, "short")])
def test_pour_holds_the_wide_and_the_short_variant_bottle(pool, seed, variant):
    """These bottles were flung away when the pads closed on their chamber wall (before MIN_POUR_SOLID)."""
    assert draw_perturbation("object_variation", seed).variant == variant
    ep = _run(pool, Task.POUR, seed, "object_variation")
    assert ep.spec.object.value == "bottle"
    assert ep.success, ep.reason
