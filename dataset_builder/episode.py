"""Running one seeded episode: reset, place, drive the expert, record, check success.

The episode's only source of randomness is `np.random.default_rng(seed)` (and the global `np.random`,
seeded too, for anything robosuite might draw), so the same seed gives a bitwise identical episode. A
generalization condition (`dataset_builder.conditions`) draws its perturbation from its own generator,
`default_rng([seed, 1])`: the standard episode's draws are left exactly as they are.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dataset_builder.conditions import STANDARD, Perturbation, draw_perturbation
from dataset_builder.failure_reading import Trace, read_failure, watched_body
from dataset_builder.faults import Fault
from dataset_builder.language.schema import FailurePhase, Result, Task
from dataset_builder.language.steps import Step, StepLog
from dataset_builder.tasks import TASKS, Choices, EpisodeSpec
from dataset_builder.world.camera import Poses
from policies_free_scripts.common import PlanningError

SETTLE_STEPS = 5  # objects settle on the table before the expert looks at them
# An episode with a fault ends with the robots holding still this many control steps (recorded), so a
# dropped object has come to rest when its state is read (`dataset_builder.failure_reading`).
AFTER_FAULT = 10


class WorldPool:
    """One compiled world per distinct task scene (and object variant), built on first use and kept.

    Args:
        camera_size: Front-camera image side.
        carry_particles: Pour's particles ride with their container until the tilt
            (`World.carry_particles`); False simulates them throughout.
        integrator: MuJoCo integrator of every world (`dataset_builder.world.sim.INTEGRATOR` by
            default, None; "implicitfast" for the A/B in bench/experts.py).
    """

    def __init__(self, camera_size: int = 128, carry_particles: bool = True, integrator: str | None = None):
        self.camera_size = camera_size
        self.carry_particles = carry_particles
        self.integrator = integrator
        self._worlds: dict[tuple, object] = {}

    def get(self, task: Task | str, variant: str = STANDARD):
        """The world for `task` (its objects and particles only), with the objects of `variant`."""
        from dataset_builder.world.sim import INTEGRATOR, World
        from dataset_builder.world.variants import shapes_of

        impl = TASKS[Task(task)]
        key = (tuple(sorted(impl.objects)), impl.n_particles, variant)
        if key not in self._worlds:
            shapes = None if variant == STANDARD else shapes_of(variant)
            self._worlds[key] = World(
                camera_size=self.camera_size,
                include=key[0] or None,
                n_particles=key[1],
                shapes=shapes,
                carry_particles=self.carry_particles,
                integrator=self.integrator or INTEGRATOR,
            )
        return self._worlds[key]

    def for_episode(self, task: Task | str, seed: int, condition: str = STANDARD):
        """The world that the episode of `seed` under `condition` runs in (object variation: its variant)."""
        return self.get(task, draw_perturbation(condition, seed).variant)

    def close(self) -> None:
        """Frees every world's renderer."""
        for w in self._worlds.values():
            w.close()
        self._worlds.clear()


@dataclass
class Episode:
    """What one episode produced.

    Attributes:
        task: The task.
        spec: Its random choices (with `seed`).
        states: (T, 14) float32 observation.state per recorded frame.
        actions: (T, 14) float32 action per recorded frame.
        frames: (T, H, W, 3) uint8 front-camera frames (empty when not rendered).
        success: Whether the simulator state shows the task done.
        reason: Why (or why not).
        tags: Table 4.1 tags of what happened (only for successes).
        timings: Seconds spent in simulation and rendering.
        perturbation: What the recording condition changed (nothing for the standard condition).
        steps: The expert's steps, each with the control step of its first action (`StepLog.marks`).
        step_states: (len(steps), 14) the state each step starts from.
        poses: The simulator's poses each recorded frame was rendered from (what grounded language renders).
        record_every: Control steps per recorded frame.
        fault: The fault the expert was given (None: none).
        failure: (phase, result) read from the simulator for a failed episode with a fault, where it
            names one (`failure_reading.read_failure`); None for successes and unnamed failures.
    """

    task: Task
    spec: EpisodeSpec
    states: np.ndarray
    actions: np.ndarray
    frames: np.ndarray
    success: bool
    reason: str
    tags: dict[str, str] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    perturbation: Perturbation = field(default_factory=Perturbation)
    steps: list[tuple[int, Step]] = field(default_factory=list)
    step_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 14), np.float32))
    poses: list[Poses] = field(default_factory=list)
    record_every: int = 1
    fault: Fault | None = None
    failure: tuple[FailurePhase, Result] | None = None

    @property
    def usable(self) -> bool:
        """Whether the episode can be recorded: a success, or a failure the simulator names."""
        return self.success or self.failure is not None

    @property
    def seed(self) -> int:
        """The episode seed."""
        return self.spec.seed

    def step_frames(self) -> list[tuple[int, Step, np.ndarray]]:
        """Each step with its first recorded frame and start state; a step no frame falls in is left out."""
        out: list[tuple[int, Step, np.ndarray]] = []
        for (t, step), state in zip(self.steps, self.step_states, strict=True):
            frame = -(-t // self.record_every)  # the first frame recorded at or after control step t
            if frame >= len(self.states):
                continue
            if out and out[-1][0] == frame:
                out[-1] = (frame, step, state)  # the earlier step ended before any frame was recorded
            else:
                out.append((frame, step, state))
        return out


def run_episode(
    world,
    task: Task | str,
    seed: int,
    choices: Choices | None = None,
    record_every: int = 1,
    render: bool = True,
    condition: str = STANDARD,
    fault: Fault | None = None,
) -> Episode:
    """Runs one seeded episode of `task` in `world` and records every `record_every`-th control step.

    Args:
        world: A `dataset_builder.world.sim.World`.
        task: The task key.
        seed: Episode seed.
        choices: Allowed objects and colors.
        record_every: Keep every k-th 20 Hz step (dataset fps = 20 / k).
        render: Render the front camera at each recorded step.
        condition: Recording condition (`dataset_builder.conditions.CONDITIONS`); its perturbation is
            drawn from `default_rng([seed, 1])`. Object variation needs the variant's world: get it with
            `WorldPool.for_episode(task, seed, condition)`.
        fault: A fault for the expert to make (`dataset_builder.faults`); the episode is then traced,
            ends with `AFTER_FAULT` steps of holding still, and a failure is read from the simulator.
            None: the episode exactly as without faults.

    Returns:
        The recorded `Episode` (failed ones included, flagged).

    Raises:
        ValueError: `world` holds other objects than the condition's variant for this seed.
    """
    task = Task(task)
    impl, spec, perturbation = _set_up(world, task, seed, choices, condition)
    t0 = time.perf_counter()
    world.step(world.state(), n=SETTLE_STEPS)
    rec = _Recording()
    success, reason, planned = False, "", True
    log = StepLog()
    trace = None if fault is None else Trace(watched_body(task, spec))
    expert = impl.expert(world, spec, log, fault)
    limit = impl.max_steps
    if fault is not None:
        expert, limit = _then_hold(expert, AFTER_FAULT), limit + AFTER_FAULT
    try:
        _step_through(world, expert, log, trace, rec, limit, record_every, render)
        success, reason = impl.check_success(world, spec)
        if world.unstable:  # MuJoCo reset the state mid-episode: whatever the check saw, it is no episode
            success, reason, planned = False, "simulation unstable (NaN or huge joint acceleration)", False
    except PlanningError as e:
        reason, planned = f"planning failed: {e}", False
    failure = None
    if trace is not None and planned and not success:
        failure = read_failure(task, impl, world, spec, trace, log.marks)
    t_sim = time.perf_counter() - t0 - rec.render_s
    if success:
        tags = impl.tags(world, spec)
    else:
        tags = impl.failure_tags(world, spec, *failure) if failure is not None else {}
    return Episode(
        task=task,
        spec=spec,
        states=np.asarray(rec.states, np.float32).reshape(-1, 14),
        actions=np.asarray(rec.actions, np.float32).reshape(-1, 14),
        frames=np.asarray(rec.frames, np.uint8) if rec.frames else np.zeros((0, 0, 0, 3), np.uint8),
        success=success,
        reason=reason,
        tags=tags,
        timings={"sim_s": t_sim, "render_s": rec.render_s},
        perturbation=perturbation,
        steps=log.marks,
        step_states=np.asarray(log.states, np.float32).reshape(-1, 14),
        poses=rec.poses,
        record_every=record_every,
        fault=fault,
        failure=failure,
    )


def _set_up(world, task: Task, seed: int, choices: Choices | None, condition: str):
    """The task, spec and perturbation of `seed`, with `world` reset to them."""
    perturbation = draw_perturbation(condition, seed)
    if world.shapes.name != perturbation.variant:
        raise ValueError(
            f"seed {seed} under {condition!r} runs with the {perturbation.variant!r} objects, but this world "
            f"has the {world.shapes.name!r} ones; use WorldPool.for_episode(task, seed, condition)"
        )
    rng = np.random.default_rng(seed)
    np.random.seed(seed % 2**32)
    impl = TASKS[task]()
    impl.shapes = world.shapes
    impl.yaw_offset = perturbation.yaw
    spec = impl.sample(rng, (choices or Choices()).for_task(task))
    spec.seed = seed
    world.set_substeps(impl.substeps)  # Pick and Exchange share a world but not their timestep
    world.reset()  # restores the default lighting too
    if perturbation.light is not None:
        world.set_lighting(perturbation.light)
    impl.reset_internal(world, spec, rng)
    return impl, spec, perturbation


@dataclass
class _Recording:
    """What an episode recorded so far (kept when the expert fails mid-way)."""

    states: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    poses: list[Poses] = field(default_factory=list)
    render_s: float = 0.0


def _step_through(world, expert, log: StepLog, trace, rec: _Recording, limit, record_every, render) -> None:
    """Steps `world` through the expert's actions into `rec`; PlanningError past `limit` steps."""
    for t, action in enumerate(expert):
        log.stamp(t, world.state)
        if t >= limit:
            raise PlanningError(f"expert exceeded {limit} steps")
        if t % record_every == 0:
            rec.states.append(world.state())
            rec.poses.append(Poses.of(world.d))
            rec.actions.append(np.asarray(action, dtype=np.float32))
            if render:
                t1 = time.perf_counter()
                rec.frames.append(world.render())
                rec.render_s += time.perf_counter() - t1
        world.step(action)
        if trace is not None:
            trace.record(t, world)


def _then_hold(actions, n: int):
    """The expert's actions, then its last one `n` times more (the robots hold still)."""
    last = None
    for last in actions:
        yield last
    for _ in range(n if last is not None else 0):
        yield last
