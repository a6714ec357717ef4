"""Exchange: one robot grasps the object and hands it to the other, which ends up holding it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset_builder.language.schema import Agent, Color, GraspObject, Location, Task
from dataset_builder.tasks.base import (
    GRASPABLE,
    YAW_RANGE,
    Choices,
    EpisodeSpec,
    TaskBase,
    location_xy,
    pick_agent,
)
from dataset_builder.world.scene import object_name
from policies_free_scripts import exchange as exchange_expert
from policies_free_scripts.common import other

ABOVE_TABLE = 0.10  # success: the object's bottom ends at least this far above the table


@dataclass
class ExchangeSpec(EpisodeSpec):
    """One Exchange episode (agent1 = giver, agent2 = receiver)."""

    giver: Agent
    object: GraspObject
    color: Color
    location: Location
    xy: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0

    @property
    def receiver(self) -> Agent:
        return other(self.giver)

    @property
    def body(self) -> str:
        return object_name(self.object.value)


class ExchangeTask(TaskBase):
    """Exchange (Table 4.1: action, agent1, agent2, color, object)."""

    name = Task.EXCHANGE
    max_steps = 420
    objects = GRASPABLE

    def sample(self, rng: np.random.Generator, choices: Choices) -> ExchangeSpec:
        giver = pick_agent(rng)
        # the object starts on the giver's half of the table (the giver reaches it without crossing over)
        side_locs = [
            loc
            for loc in Location
            if ("left" in loc.value) == (giver is Agent.LEFT)
            and loc not in (Location.CENTER, Location.FRONT, Location.BACK)
        ]
        loc = side_locs[int(rng.integers(len(side_locs)))]
        xy = location_xy(loc, rng)
        return ExchangeSpec(
            seed=-1,
            giver=giver,
            object=choices.pick_object(rng),
            color=choices.pick_color(rng),
            location=loc,
            xy=(float(xy[0]), float(xy[1])),
            yaw=float(rng.uniform(-YAW_RANGE, YAW_RANGE)),
        )

    def reset_internal(self, world, spec: ExchangeSpec, rng: np.random.Generator) -> None:
        world.place(spec.body, spec.xy, spec.yaw, spec.color)

    def expert(self, world, spec: ExchangeSpec):
        return exchange_expert.expert(world, spec)

    def check_success(self, world, spec: ExchangeSpec) -> tuple[bool, str]:
        from dataset_builder.world.scene import TABLE_TOP_Z

        body = world.body(spec.body)
        bottom = float(world.pose(spec.body)[0][2]) - body.half_height
        if bottom - TABLE_TOP_Z < ABOVE_TABLE:
            return False, f"{spec.object.value} bottom only {bottom - TABLE_TOP_Z:.3f} m above the table"
        if not world.holds(spec.receiver, spec.body):
            return False, f"the receiver ({spec.receiver.value}) does not hold the {spec.object.value}"
        if world.contacts(world.arms[spec.giver].gripper_geoms, body.geoms):
            return False, f"the giver ({spec.giver.value}) still touches the {spec.object.value}"
        return True, "handed over and held by the receiver"

    def tags(self, world, spec: ExchangeSpec) -> dict[str, str]:
        return self._validated(
            {"agent1": spec.giver, "agent2": spec.receiver, "color": spec.color, "object": spec.object}
        )
