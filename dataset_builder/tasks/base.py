"""What every task shares: named table locations, episode specs, the task interface.

A task follows robosuite's hook skeleton (`two_arm_lift.py`), adapted to one shared compiled world:
`sample` draws an episode spec from the episode's generator, `reset_internal` places the objects,
`expert` is the scripted policy, `check_success` reads the simulator state, `tags` gives Table 4.1's
tags of what actually happened. Shared constructor arguments are documented here once.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from dataset_builder.language.schema import (
    FAILURE_TAGS,
    Agent,
    Color,
    FailurePhase,
    GraspObject,
    Location,
    Outcome,
    Result,
    Task,
    validate_tags,
)
from dataset_builder.world.objects import STANDARD_SHAPES, SceneShapes

GRASPABLE = tuple(o.value.replace(" ", "_") for o in GraspObject)  # model names of the five containers

# Centre of each named location on the table (world frame, meters), from the robots' point of view:
# front = away from the robots (+x), left = the robots' left (+y). See dataset_builder.language.schema.
_X = {"back": -0.13, "mid": -0.03, "front": 0.08}
_Y = {"right": -0.21, "mid": 0.0, "left": 0.21}
LOCATION_XY: dict[Location, tuple[float, float]] = {
    Location.CENTER: (_X["mid"], _Y["mid"]),
    Location.FRONT: (_X["front"], _Y["mid"]),
    Location.BACK: (_X["back"], _Y["mid"]),
    Location.LEFT: (_X["mid"], _Y["left"]),
    Location.RIGHT: (_X["mid"], _Y["right"]),
    Location.TOP_LEFT: (_X["front"], _Y["left"]),
    Location.TOP_RIGHT: (_X["front"], _Y["right"]),
    Location.BOTTOM_LEFT: (_X["back"], _Y["left"]),
    Location.BOTTOM_RIGHT: (_X["back"], _Y["right"]),
}
JITTER = 0.025  # uniform +- jitter around a location centre (cells are 0.11 / 0.22 m apart)
YAW_RANGE = np.pi  # object headings are uniform over a full turn unless a condition narrows them


def location_xy(loc: Location, rng: np.random.Generator, jitter: float = JITTER) -> np.ndarray:
    """A random point of a named table location."""
    x, y = LOCATION_XY[Location(loc)]
    return np.array([x, y]) + rng.uniform(-jitter, jitter, 2)


def locate(xy) -> Location:
    """The named location whose centre is nearest to a table point (used to tag what was measured)."""
    xy = np.asarray(xy)[:2]
    return min(LOCATION_XY, key=lambda loc: float(np.sum((np.array(LOCATION_XY[loc]) - xy) ** 2)))


@dataclass
class EpisodeSpec:
    """The random choices of one episode (subclassed per task).

    Attributes:
        seed: The episode seed; everything else was drawn from `np.random.default_rng(seed)`.
    """

    seed: int

    def to_dict(self) -> dict:
        """JSON-able form (enums as their values), stored as the episode's scene config."""
        return {k: (v.value if hasattr(v, "value") else v) for k, v in asdict(self).items()}


@dataclass
class ObjectSpec(EpisodeSpec):
    """An episode about one graspable object placed at a named table location (Pick, Exchange)."""

    object: GraspObject = GraspObject.MUG
    color: Color = Color.RED
    location: Location = Location.CENTER
    xy: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0

    @property
    def body(self) -> str:
        """Model name of the object."""
        return self.object.value.replace(" ", "_")

    def place(self, world) -> None:
        """Puts the object, in its color, on the table."""
        world.place(self.body, self.xy, self.yaw, self.color)


def sample_object_fields(rng: np.random.Generator, choices: Choices, locations) -> dict:
    """Draws object, color, location (from `locations`), position and heading, in a fixed order."""
    locations = list(locations)
    loc = locations[int(rng.integers(len(locations)))]
    xy = location_xy(loc, rng)
    return {
        "object": choices.pick_object(rng),
        "color": choices.pick_color(rng),
        "location": loc,
        "xy": (float(xy[0]), float(xy[1])),
        "yaw": float(rng.uniform(-YAW_RANGE, YAW_RANGE)),
    }


@dataclass
class Choices:
    """Which objects and colors a recording may use (all by default; narrowed by CLI flags or splits).

    Attributes:
        objects: Graspable objects allowed.
        colors: Colors allowed.
        exclude: (task, object) pairs never drawn (the standard splits hold out the cogent-action pairs).
        only: If set, the (task, object) pairs that are the only ones drawn (the cogent-action set).
    """

    objects: tuple[GraspObject, ...] = tuple(GraspObject)
    colors: tuple[Color, ...] = tuple(Color)
    exclude: tuple[tuple[Task, GraspObject], ...] = ()
    only: tuple[tuple[Task, GraspObject], ...] | None = None

    def for_task(self, task: Task) -> Choices:
        """These choices narrowed to the objects `task` may draw (raises ValueError if none is left)."""
        objects = [o for o in self.objects if (task, o) not in self.exclude]
        if self.only is not None:
            objects = [o for o in objects if (task, o) in self.only]
        if not objects:
            raise ValueError(f"no graspable object is left for task {task.value!r} under these choices")
        return replace(self, objects=tuple(objects), exclude=(), only=None)

    def pick_object(self, rng: np.random.Generator) -> GraspObject:
        """A uniformly random allowed object."""
        return self.objects[int(rng.integers(len(self.objects)))]

    def pick_color(self, rng: np.random.Generator, exclude: tuple[Color, ...] = ()) -> Color:
        """A uniformly random allowed color, avoiding `exclude` when possible."""
        pool = [c for c in self.colors if c not in exclude] or list(self.colors)
        return pool[int(rng.integers(len(pool)))]


def pick_agent(rng: np.random.Generator) -> Agent:
    """Left or right robot, uniformly."""
    return (Agent.LEFT, Agent.RIGHT)[int(rng.integers(2))]


class TaskBase:
    """Interface of a task. Subclasses set `name` and implement the hooks.

    `run_episode` sets two attributes before `sample`, from the recording condition
    (`dataset_builder.conditions`): `shapes`, the object dimensions of the episode's world (object
    variation), and `yaw_offset`, the turn of the object of interest and of the expert's approach
    (motion variation). Their defaults are the standard condition's, under which `sample` draws exactly
    what it always drew.
    """

    name: Task
    max_steps: int = 600
    # Model names of the objects the task's world compiles (World(include=...)), and its particles.
    objects: tuple[str, ...] = ()
    n_particles: int = 0
    # Physics steps per 20 Hz control step (25: the 2 ms default). Fewer, longer steps are faster; a task
    # takes them only where its expert was measured as reliable with them (bench/experts.py).
    substeps: int = 25
    shapes: SceneShapes = STANDARD_SHAPES
    yaw_offset: float = 0.0

    def turned(self, yaw: float) -> float:
        """A standard heading turned by the motion-variation offset (unchanged when there is none)."""
        return yaw + self.yaw_offset if self.yaw_offset else yaw

    def sample(self, rng: np.random.Generator, choices: Choices) -> EpisodeSpec:
        """Draws the episode's random choices."""
        raise NotImplementedError

    def reset_internal(self, world, spec: EpisodeSpec, rng: np.random.Generator) -> None:
        """Places the episode's objects in the (already reset) world."""
        raise NotImplementedError

    def expert(self, world, spec: EpisodeSpec, steps=None, fault=None):
        """The scripted expert: a generator of 14-d actions, marking its steps in `steps` (a `StepLog`).

        `fault`: a `dataset_builder.faults.Fault` the expert makes (None: the expert as it is).
        """
        raise NotImplementedError

    def check_success(self, world, spec: EpisodeSpec) -> tuple[bool, str]:
        """(success, reason) read from the simulator state at the end of the episode."""
        raise NotImplementedError

    def raw_tags(self, world, spec: EpisodeSpec) -> dict:
        """Table 4.1's tags of the episode but task and action, as measured (not checked)."""
        raise NotImplementedError

    def aimed_tags(self, spec: EpisodeSpec) -> dict:
        """The tags only a success measures (not in `FAILURE_TAGS`), as the expert aimed them.

        What a failed episode's intended instruction names beside its other tags (`dataset_builder.rollout`).
        """
        return {}

    def tags(self, world, spec: EpisodeSpec) -> dict[str, str]:
        """Table 4.1's tags of the (successful) episode, as measured."""
        return self._validated(self.raw_tags(world, spec))

    def failure_tags(self, world, spec: EpisodeSpec, phase: FailurePhase, result: Result) -> dict[str, str]:
        """The tags of a failed episode: those of `FAILURE_TAGS`, with where it failed and its result."""
        keep = {t.value for t in FAILURE_TAGS[self.name]}
        raw = {k: v for k, v in self.raw_tags(world, spec).items() if k in keep}
        return self._validated(raw | {"outcome": Outcome.FAILED, "failure": phase, "result": result})

    def _validated(self, tags: dict) -> dict[str, str]:
        return validate_tags({"task": self.name.value, "action": self.name.value, **tags})


class ObjectTask(TaskBase):
    """A task about one graspable object at a named table location (Pick, Exchange).

    Its world compiles the five graspable containers; `reset_internal` places the episode's object.
    """

    objects = GRASPABLE

    def reset_internal(self, world, spec: ObjectSpec, rng: np.random.Generator) -> None:
        spec.place(world)
