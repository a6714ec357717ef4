"""Open: one robot lifts the saucepan lid off the saucepan and puts it down at its left or right.

The direction tag is *measured*: where the lid actually rests relative to the saucepan at the end (left =
+y, the robots' own left), not the side the expert aimed for. An episode only succeeds when that side is
unambiguous: the lid lies flat on the table, fully off the pan, released, and its offset from the pan
points within `MAX_SIDE_ANGLE` of the pan's left or right.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset_builder.language.schema import Agent, Lid, Location, Task
from dataset_builder.tasks.base import Choices, EpisodeSpec, TaskBase, pick_agent
from policies_free_scripts import open as open_expert

PAN, LID = "saucepan", "saucepan_lid"
PAN_RADIUS, LID_RADIUS = 0.075, 0.082  # objects.PanShape (the standard pan; a world's own: World.shapes)
PLACE_DISTANCE = 0.20  # lid centre beside the pan centre (rims 4 cm apart)
# Pan spawn region (its centre) and heading: the handle (local -y) points away from the robots (+x), so
# it is never under the lid's path to either side.
PAN_X = (-0.07, 0.05)
PAN_Y = (-0.05, 0.05)
PAN_YAW_JITTER = 0.35
# Success thresholds (measured state at the end of the episode)
MIN_OFF_PAN = LID_RADIUS + PAN_RADIUS  # lid centre at least this far from the pan's axis (no overlap)
MAX_SIDE_ANGLE = np.deg2rad(35.0)  # the lid's offset within this angle of the pan's left or right
MAX_LID_TILT = np.deg2rad(10.0)
# Motion variation turns the pan and the knob grasp by the full offset, the placement direction by this
# share of it: at 40 deg x 0.5 the lid still lands well within MAX_SIDE_ANGLE of left or right.
PLACE_TURN = 0.5


@dataclass
class OpenSpec(EpisodeSpec):
    """One Open episode (`side` = where the expert aims to put the lid; the tag is measured)."""

    agent: Agent
    side: Location
    pan_xy: tuple[float, float] = (0.0, 0.0)
    pan_yaw: float = 0.0
    grip_yaw: float = 0.0
    target_xy: tuple[float, float] = (0.0, 0.0)

    lid: str = LID


def measured_side(world) -> tuple[Location | None, float, float]:
    """(side, distance, angle from the pan's left/right axis) of the lid relative to the pan, measured."""
    lid, _ = world.pose(LID)
    pan, _ = world.pose(PAN)
    dx, dy = float(lid[0] - pan[0]), float(lid[1] - pan[1])
    side = Location.LEFT if dy > 0 else Location.RIGHT
    angle = float(np.arctan2(abs(dx), abs(dy)))
    return side, float(np.hypot(dx, dy)), angle


class OpenTask(TaskBase):
    """Open (Table 4.1: action, agent, object = saucepan lid, direction = lid's side of the pan)."""

    name = Task.OPEN
    max_steps = 300
    objects = (PAN, LID)
    # 3.125 ms physics steps: 199/200 over seeds 0-199, as at 2 ms (one IK planning failure).
    substeps = 16

    def sample(self, rng: np.random.Generator, choices: Choices) -> OpenSpec:
        agent = pick_agent(rng)
        side = (Location.LEFT, Location.RIGHT)[int(rng.integers(2))]
        pan_xy = np.array([rng.uniform(*PAN_X), rng.uniform(*PAN_Y)])
        sign = 1.0 if side is Location.LEFT else -1.0
        target = pan_xy + (0.0, sign * PLACE_DISTANCE)
        spec = OpenSpec(
            seed=-1,
            agent=agent,
            side=side,
            pan_xy=(float(pan_xy[0]), float(pan_xy[1])),
            pan_yaw=float(np.pi / 2 + rng.uniform(-PAN_YAW_JITTER, PAN_YAW_JITTER)),
            grip_yaw=float(rng.uniform(-np.pi, np.pi)),
            target_xy=(float(target[0]), float(target[1])),
        )
        if self.yaw_offset:  # motion variation: pan, knob grasp and placement direction turn
            spec.pan_yaw = self.turned(spec.pan_yaw)
            spec.grip_yaw = self.turned(spec.grip_yaw)
            a = PLACE_TURN * self.yaw_offset
            c, s = np.cos(a), np.sin(a)
            off = np.array([0.0, sign * PLACE_DISTANCE])
            t = pan_xy + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1]])
            spec.target_xy = (float(t[0]), float(t[1]))
        return spec

    def reset_internal(self, world, spec: OpenSpec, rng: np.random.Generator) -> None:
        from dataset_builder.world.scene import TABLE_TOP_Z

        world.place(PAN, spec.pan_xy, spec.pan_yaw)
        pan_top = TABLE_TOP_Z + 2 * world.body(PAN).half_height + 0.001
        lid_half = world.body(LID).half_height
        world.place(LID, (*spec.pan_xy, pan_top + lid_half + 0.001), spec.pan_yaw, on_table=False)

    def expert(self, world, spec: OpenSpec, steps=None, fault=None):
        return open_expert.expert(world, spec, steps, fault)

    def check_success(self, world, spec: OpenSpec) -> tuple[bool, str]:
        lid, pan = world.body(LID), world.body(PAN)
        _, R = world.pose(LID)
        side, dist, angle = measured_side(world)
        tilt = float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))
        if world.contacts(lid.geoms, pan.geoms):
            return False, "the lid still touches the saucepan"
        if not world.contacts(lid.geoms, np.array([world.table_geom])):
            return False, "the lid does not rest on the table"
        if world.contacts(world.arms[spec.agent].gripper_geoms, lid.geoms):
            return False, f"the {spec.agent.value} still touches the lid"
        if tilt > MAX_LID_TILT:
            return False, f"the lid lies tilted by {np.rad2deg(tilt):.0f} deg"
        pan_shape = self.shapes.pan
        if dist < pan_shape.lid_radius + pan_shape.radius:  # MIN_OFF_PAN for the standard pan
            return False, f"the lid lies only {dist:.3f} m from the pan's axis (overlaps it)"
        if angle > MAX_SIDE_ANGLE:
            return (
                False,
                f"the lid lies {np.rad2deg(angle):.0f} deg off the pan's left/right axis (ambiguous)",
            )
        return True, f"lid put down at the {side.value} of the saucepan, {dist:.3f} m from its axis"

    def aimed_tags(self, spec: OpenSpec) -> dict:
        return {"direction": spec.side}

    def raw_tags(self, world, spec: OpenSpec) -> dict[str, str]:
        side, _, _ = measured_side(world)
        return {"agent": spec.agent, "object": Lid.SAUCEPAN_LID, "direction": side}
