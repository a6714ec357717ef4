"""Twist: one robot holds the jar from the side, the other grasps the jar lid and turns it.

Success is read from the simulator: the lid's hinge (relative to the jar by construction) turned by at
least `MIN_TURN`, the holder still holds the jar with both fingers, the jar itself did not turn in its
grasp by more than `MAX_JAR_YAW` and stands roughly upright.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset_builder.language.schema import Agent, Lid, Task
from dataset_builder.tasks.base import Choices, EpisodeSpec, TaskBase, pick_agent
from policies_free_scripts import twist as twist_expert
from policies_free_scripts.common import other

JAR = "twist_jar"
MIN_TURN = np.deg2rad(60.0)  # lid turned relative to the jar by at least this much
MAX_JAR_YAW = np.deg2rad(10.0)  # the jar's own heading change (it is held, so it must not spin)
MAX_JAR_TILT = np.deg2rad(25.0)
# Jar spawn region (world frame) per holder. The two UR5e are identical copies, not mirror images, so the
# regions are not mirrored either: with the right robot holding, the left twister's forearm passes over
# the holder's upper arm unless the jar stands at y >~ 0.02 (IK + collision map over x, y in 2 cm steps;
# the corners are checked by test_twist_spawn_regions_are_collision_free in tests/sim).
SPAWN: dict[Agent, tuple[tuple[float, float], tuple[float, float]]] = {  # holder -> (x range, y range)
    Agent.LEFT: ((0.0, 0.10), (0.0, 0.10)),
    Agent.RIGHT: ((0.03, 0.11), (0.03, 0.11)),
}


@dataclass
class TwistSpec(EpisodeSpec):
    """One Twist episode (agent = the robot turning the lid; the other one holds the jar).

    `approach_yaw` turns the holder's side approach (standard: along +x) and the twister's wrist
    (standard: fingers along y) about z (motion variation).
    """

    agent: Agent
    xy: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0
    approach_yaw: float = 0.0

    @property
    def holder(self) -> Agent:
        return other(self.agent)

    @property
    def body(self) -> str:
        return JAR


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _tilt(R: np.ndarray) -> float:
    return float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))


class TwistTask(TaskBase):
    """Twist (Table 4.1: action, agent, object = jar lid)."""

    name = Task.TWIST
    max_steps = 330
    objects = (JAR,)

    def sample(self, rng: np.random.Generator, choices: Choices) -> TwistSpec:
        agent = pick_agent(rng)
        x_range, y_range = SPAWN[other(agent)]
        x, y = rng.uniform(*x_range), rng.uniform(*y_range)
        yaw = self.turned(float(rng.uniform(-np.pi, np.pi)))
        # The holder's approach turns towards its own side (its pre-grasp moves towards its own base):
        # turned the other way, the arm reaches across the table and IK finds no pose (2/2 failures).
        approach = 0.0
        if self.yaw_offset:
            approach = abs(self.yaw_offset) * (-1.0 if other(agent) is Agent.LEFT else 1.0)
        return TwistSpec(seed=-1, agent=agent, xy=(float(x), float(y)), yaw=yaw, approach_yaw=approach)

    def reset_internal(self, world, spec: TwistSpec, rng: np.random.Generator) -> None:
        world.place(JAR, spec.xy, spec.yaw)
        world.d.qpos[world.lid_hinge_qpos] = 0.0
        self._yaw0 = None

    def expert(self, world, spec: TwistSpec, steps=None, fault=None):
        self._yaw0 = _yaw(world.pose(JAR)[1])
        return twist_expert.expert(world, spec, steps, fault)

    def lid_angle(self, world) -> float:
        """The lid's turn relative to the jar (rad), the hinge's angle."""
        return float(world.d.qpos[world.lid_hinge_qpos])

    def check_success(self, world, spec: TwistSpec) -> tuple[bool, str]:
        turn = abs(self.lid_angle(world))
        _, R = world.pose(JAR)
        jar_turn = abs((_yaw(R) - (self._yaw0 or 0.0) + np.pi) % (2 * np.pi) - np.pi)
        if turn < MIN_TURN:
            return False, f"lid turned only {np.rad2deg(turn):.0f} deg relative to the jar"
        if not world.holds(spec.holder, JAR):
            return False, f"the holder ({spec.holder.value}) no longer holds the jar"
        if jar_turn > MAX_JAR_YAW:
            return False, f"the jar itself turned {np.rad2deg(jar_turn):.0f} deg in the holder's grasp"
        if _tilt(R) > MAX_JAR_TILT:
            return False, f"the jar tilted {np.rad2deg(_tilt(R)):.0f} deg in the holder's grasp"
        return True, f"lid turned {np.rad2deg(turn):.0f} deg while the jar stayed held"

    def debug(self, world, spec):
        _, R = world.pose(JAR)
        return (
            round(np.rad2deg(self.lid_angle(world)), 1),
            world.holds(spec.holder, JAR),
            round(np.rad2deg(_tilt(R)), 1),
            world.pose(JAR)[0].round(3).tolist(),
        )

    def raw_tags(self, world, spec: TwistSpec) -> dict[str, str]:
        return {"agent": spec.agent, "object": Lid.JAR_LID}
