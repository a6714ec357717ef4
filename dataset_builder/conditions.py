"""Recording conditions: the standard splits and the generalization sets of the thesis' Table 4.3.

- ``standard``: the train and test splits. The cogent-action pairs (`COGENT_ACTION`) are held out.
- ``cogent_action``: only the held-out pairs (the glass in Exchange, the jar in Pour), never seen in training.
- ``lighting``, ``object_variation``, ``motion_variation``: the standard episodes under a changed light,
  object geometry, or object yaw and approach (see `draw_perturbation`); the held-out pairs stay held
  out, so each set changes one factor.

How a condition changes an episode (`Perturbation`, drawn by `draw_perturbation` from its own generator
`np.random.default_rng([seed, 1])`, so the episode's own draws from `default_rng(seed)` are those of
the standard episode of that seed):

- lighting: the light and headlight get a random RGB tint and intensity (`World.set_lighting`, run-time
  model fields, restored on `World.reset`); the physics is the standard episode's, bit for bit.
- object_variation: one of the geometric variants of `dataset_builder.world.variants` (a world compiled
  per variant; `WorldPool.get(task, variant)`); the experts plan on the variant's dimensions.
- motion_variation: the object of interest turns by `yaw` (10..40 deg either way) from its standard
  heading and the expert's approach turns with it (`TaskBase.sample` reads it): the top-down wrist angle
  (Pick, Exchange, the Twist lid, the Open knob), the side-grasp direction (Twist holder, Pour), and the
  lid's placement direction (Open, by half the angle: the direction tag needs it near left/right).

Validation conditions: an episode of the val split (its seed's block, `dataset_builder.seeding`) draws from
ranges of its own (`VAL_LIGHT_*`, `VAL_MOTION_YAW`, the variants `VAL_VARIANT_NAMES`), so that choices made
on a validation condition are never made on the ranges a generalization test set was drawn from.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dataset_builder import seeding
from dataset_builder.language.schema import GraspObject, Task
from dataset_builder.tasks.base import Choices
from dataset_builder.world.sim import Lighting
from dataset_builder.world.variants import PROPORTIONS, VAL_PROPORTIONS, VAL_VARIANT_NAMES, VARIANT_NAMES

STANDARD = "standard"
COGENT = "cogent_action"
LIGHTING, OBJECT_VARIATION, MOTION_VARIATION = "lighting", "object_variation", "motion_variation"
CONDITIONS = (STANDARD, COGENT, LIGHTING, OBJECT_VARIATION, MOTION_VARIATION)
# What each condition's dataset is, in one line (the dataset card shows it).
ABOUT: dict[str, str] = {
    STANDARD: "the standard episodes; the cogent-action pairs (exchange + glass, pour + jar) are held out",
    COGENT: "only the held-out cogent-action pairs (exchange + glass, pour + jar), never in training",
    LIGHTING: "standard episodes under a random RGB tint and intensity of the lights, drawn per episode",
    OBJECT_VARIATION: "standard episodes with geometric variants of the objects (wider, narrower, "
    "taller, shorter containers, bowls, jar and saucepan)",
    MOTION_VARIATION: "standard episodes with the object turned 10-40 degrees from its standard heading "
    "and the robot's approach (wrist angle, grasp direction, lid placement) turned with it",
}
# (task, object) pairs that never appear in the standard splits and are the whole cogent-action set.
COGENT_ACTION: tuple[tuple[Task, GraspObject], ...] = (
    (Task.EXCHANGE, GraspObject.GLASS),
    (Task.POUR, GraspObject.JAR),
)


def check_condition(condition: str) -> str:
    """`condition` if known, else ValueError naming the valid ones."""
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; valid: {list(CONDITIONS)}")
    return condition


def condition_tasks(condition: str, tasks: list[Task]) -> list[Task]:
    """The tasks a condition records out of `tasks` (the cogent-action set only has Exchange and Pour)."""
    if check_condition(condition) != COGENT:
        return tasks
    kept = [t for t in tasks if any(t is pt for pt, _ in COGENT_ACTION)]
    if not kept:
        raise ValueError(
            f"condition {COGENT!r} records only {sorted({t.value for t, _ in COGENT_ACTION})}; "
            f"none of them is in the tasks {[t.value for t in tasks]}"
        )
    return kept


def condition_choices(condition: str, choices: Choices) -> Choices:
    """`choices` with the held-out pairs excluded (every condition) or made the only ones (cogent action)."""
    if check_condition(condition) == COGENT:
        return replace(choices, only=COGENT_ACTION)
    return replace(choices, exclude=COGENT_ACTION)


# Lighting draws: per-channel tint, overall intensity, ambient share (thesis: "random values across the
# three rgb channels"). The low end still shows the scene (a black frame describes nothing).
LIGHT_TINT = (0.35, 1.0)
LIGHT_INTENSITY = (0.5, 1.6)
LIGHT_AMBIENT = (0.0, 0.3)
# Motion variation: yaw offset magnitude (rad), either sign. At least 10 deg so every episode differs.
MOTION_YAW = (np.deg2rad(10.0), np.deg2rad(40.0))
# The val split's ranges (module docstring).
VAL_LIGHT_TINT = (0.45, 0.95)
VAL_LIGHT_INTENSITY = (0.55, 1.45)
VAL_LIGHT_AMBIENT = (0.05, 0.25)
VAL_MOTION_YAW = (np.deg2rad(5.0), np.deg2rad(30.0))


@dataclass(frozen=True)
class Perturbation:
    """What a condition changes in one episode (the standard condition: nothing).

    Attributes:
        condition: The recording condition it was drawn for.
        light: Lighting of the scene (None: the compiled default).
        variant: Object-geometry variant the episode's world compiles ("standard" or a variant name).
        yaw: Turn (rad) of the object of interest and of the expert's approach, from the standard.
    """

    condition: str = STANDARD
    light: Lighting | None = None
    variant: str = STANDARD
    yaw: float = 0.0

    def to_dict(self) -> dict:
        """JSON-able form."""
        light = None if self.light is None else {k: getattr(self.light, k) for k in ("color", "intensity")}
        return {"condition": self.condition, "light": light, "variant": self.variant, "yaw": self.yaw}


def draw_perturbation(condition: str, seed: int) -> Perturbation:
    """The perturbation of the episode of `seed` under `condition`, from `default_rng([seed, 1])`."""
    check_condition(condition)
    if condition in (STANDARD, COGENT):
        return Perturbation(condition=condition)
    rng = np.random.default_rng([seed, 1])
    val = 0 <= seed < seeding.SEED_LIMIT and seeding.block_of(seed)[0] == "val"
    if condition == LIGHTING:
        tint, intensity, ambient = (
            (VAL_LIGHT_TINT, VAL_LIGHT_INTENSITY, VAL_LIGHT_AMBIENT)
            if val
            else (LIGHT_TINT, LIGHT_INTENSITY, LIGHT_AMBIENT)
        )
        light = Lighting(
            color=tuple(float(c) for c in rng.uniform(*tint, 3)),
            intensity=float(rng.uniform(*intensity)),
            ambient=float(rng.uniform(*ambient)),
        )
        return Perturbation(condition=condition, light=light)
    if condition == OBJECT_VARIATION:
        names = VAL_VARIANT_NAMES if val else VARIANT_NAMES
        return Perturbation(condition=condition, variant=names[int(rng.integers(len(names)))])
    sign = (-1.0, 1.0)[int(rng.integers(2))]
    return Perturbation(
        condition=condition, yaw=sign * float(rng.uniform(*(VAL_MOTION_YAW if val else MOTION_YAW)))
    )


def describe(condition: str, split: str) -> dict:
    """The condition and the ranges its episodes of `split` are drawn from (for the provenance)."""
    val = split == "val"
    tint, intensity, ambient = (
        (VAL_LIGHT_TINT, VAL_LIGHT_INTENSITY, VAL_LIGHT_AMBIENT)
        if val
        else (LIGHT_TINT, LIGHT_INTENSITY, LIGHT_AMBIENT)
    )
    return {
        "name": check_condition(condition),
        "held_out_pairs": [[t.value, o.value] for t, o in COGENT_ACTION],
        "perturbation_rng": "numpy.random.default_rng([episode_seed, 1])",
        "lighting": {"tint": tint, "intensity": intensity, "ambient": ambient},
        "object_variants": {k: vars(v) for k, v in (VAL_PROPORTIONS if val else PROPORTIONS).items()},
        "motion_yaw_deg": [float(np.rad2deg(a)) for a in (VAL_MOTION_YAW if val else MOTION_YAW)],
    }
