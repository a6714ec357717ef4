"""Pick: the named robot picks the named object from its table location and lifts it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset_builder.language.schema import Agent, Location, Task
from dataset_builder.tasks.base import Choices, ObjectSpec, ObjectTask, pick_agent, sample_object_fields
from policies_free_scripts import pick as pick_expert

LIFTED = 0.10  # success: the object's centre ends at least this far above where it rested
# The back corner on the other robot's side lies under that robot's parked gripper: a robot never picks
# from there (measured: 3/40 failures, all of them this case).
UNREACHABLE = {Agent.LEFT: Location.BOTTOM_RIGHT, Agent.RIGHT: Location.BOTTOM_LEFT}


@dataclass
class PickSpec(ObjectSpec):
    """One Pick episode: `agent` picks `object` (in `color`) from `location`."""

    agent: Agent = Agent.LEFT


class PickTask(ObjectTask):
    """Pick (Table 4.1: action, agent, color, object, direction = where it was picked from)."""

    name = Task.PICK
    max_steps = 200
    # 3.125 ms physics steps: 200/200 over seeds 0-199 (bench/experts.py), 1.6x faster than 2 ms.
    substeps = 16

    def sample(self, rng: np.random.Generator, choices: Choices) -> PickSpec:
        agent = pick_agent(rng)
        locs = [loc for loc in Location if loc is not UNREACHABLE[agent]]
        spec = PickSpec(seed=-1, agent=agent, **sample_object_fields(rng, choices, locs))
        spec.yaw = self.turned(spec.yaw)  # the top-down grasp's wrist follows the measured heading
        return spec

    def reset_internal(self, world, spec: PickSpec, rng: np.random.Generator) -> None:
        super().reset_internal(world, spec, rng)
        self._rest_z = None

    def expert(self, world, spec: PickSpec, steps=None, fault=None):
        self._rest_z = float(world.pose(spec.body)[0][2])
        return pick_expert.expert(world, spec, steps, fault)

    def check_success(self, world, spec: PickSpec) -> tuple[bool, str]:
        z = float(world.pose(spec.body)[0][2])
        rise = z - (self._rest_z if self._rest_z is not None else z)
        if rise < LIFTED:
            return False, f"{spec.object.value} only {rise:.3f} m above its rest height"
        if not world.holds(spec.agent, spec.body):
            return False, f"{spec.object.value} is not between both fingers of the {spec.agent.value}"
        if world.contacts(world.body(spec.body).geoms, np.array([world.table_geom])):
            return False, f"{spec.object.value} still touches the table"
        return True, "lifted and held"

    def raw_tags(self, world, spec: PickSpec) -> dict[str, str]:
        return {"agent": spec.agent, "color": spec.color, "object": spec.object, "direction": spec.location}
