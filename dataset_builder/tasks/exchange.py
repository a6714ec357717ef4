"""Exchange: one robot grasps the object and hands it to the other, which ends up holding it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset_builder.language.schema import Agent, Location, Task
from dataset_builder.tasks.base import Choices, ObjectSpec, ObjectTask, pick_agent, sample_object_fields
from policies_free_scripts import exchange as exchange_expert
from policies_free_scripts.common import other

ABOVE_TABLE = 0.10  # success: the object's bottom ends at least this far above the table


@dataclass
class ExchangeSpec(ObjectSpec):
    """One Exchange episode (agent1 = giver, agent2 = receiver)."""

    giver: Agent = Agent.LEFT

    @property
    def receiver(self) -> Agent:
        """The robot that ends up holding the object."""
        return other(self.giver)


class ExchangeTask(ObjectTask):
    """Exchange (Table 4.1: action, agent1, agent2, color, object)."""

    name = Task.EXCHANGE
    max_steps = 420

    def sample(self, rng: np.random.Generator, choices: Choices) -> ExchangeSpec:
        giver = pick_agent(rng)
        # the object starts on the giver's half of the table, not in the back corner under the giver's parked
        # gripper (the failures of a 200-episode bench clustered there; Exchange has no direction tag)
        if giver is Agent.LEFT:
            side = [Location.LEFT, Location.TOP_LEFT]
        else:
            side = [Location.RIGHT, Location.TOP_RIGHT]
        spec = ExchangeSpec(seed=-1, giver=giver, **sample_object_fields(rng, choices, side))
        spec.yaw = self.turned(spec.yaw)  # both grippers close across the measured heading
        return spec

    def expert(self, world, spec: ExchangeSpec, steps=None, fault=None):
        return exchange_expert.expert(world, spec, steps, fault)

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

    def raw_tags(self, world, spec: ExchangeSpec) -> dict[str, str]:
        return {"agent1": spec.giver, "agent2": spec.receiver, "color": spec.color, "object": spec.object}
