"""Pour: one robot picks a container holding particles and pours into a bowl at a named table location.

Every tag but the quantity is a choice of the episode (agent, container + color, bowl + color, the bowl's
location, measured back with `locate` to be safe); the quantity is *measured*: the fraction of the
particles that lie in the bowl at the end (`particle_counts`, `quantity`; thresholds below).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset_builder.language.schema import Agent, Bowl, Color, GraspObject, Location, Quantity, Task
from dataset_builder.tasks.base import Choices, EpisodeSpec, TaskBase, locate, location_xy, pick_agent
from dataset_builder.world.objects import CupShape
from dataset_builder.world.pour_objects import pour_cavity
from dataset_builder.world.scene import object_name, pour_container_name
from policies_free_scripts import pour as pour_expert

N_PARTICLES = 16  # Newton's cost grows ~n^3 with touching particles: 24 cost 90 ms/step, 16 35, 12 16
PARTICLE_RADIUS = 0.006  # pour_objects.make_particle's default
BOWL_WALL, BOWL_FLOOR = 0.006, 0.008  # objects.make_bowl
# Quantity from the measured fractions of the particles in the bowl (f_bowl) and still in the container:
#   "fully":     f_bowl >= FULL_MIN (13 of 16)
#   "partially": PARTIAL_MIN <= f_bowl <= PARTIAL_MAX (3..12 of 16) and >= PARTIAL_KEPT still in the container
#   anything else fails (nothing poured, or an emptied container whose particles mostly missed the bowl);
#   every success also needs at most MAX_SPILL of the particles outside both bowl and container.
FULL_MIN = 0.80
PARTIAL_MIN, PARTIAL_MAX = 0.15, 0.75
PARTIAL_KEPT = 0.25
MAX_SPILL = 0.20

# Container start spots (world x; y towards the agent's side, a few on the other half) and the side-grasp
# corridor kept clear of the bowl: the open hand comes radially from the agent's base, reaching 20 cm
# behind the container's centre and 6.5 cm either side, below the bowls' rims. x = -0.10 is too close
# to the bases for a side grasp (IK). Every agent x location x bowl x jitter keeps at least 4 spots.
SPOT_X = (-0.04, 0.02, 0.08, 0.14)
SPOT_Y = (-0.12, -0.04, 0.04, 0.12, 0.20, 0.28)
SPOT_JITTER = 0.01
CORRIDOR = (0.20, 0.065, 0.045)  # back, half width, front (from the container's centre)
BASE_XY = {Agent.LEFT: (-0.56, 0.30), Agent.RIGHT: (-0.56, -0.30)}  # robot bases (scene.py; tested)
# A bowl in the back corner in front of the pouring robot's own base puts the pour pose where the arm cannot
# carry the container upright (14 of the 22 failures in 422 recorded pours were this case): a robot never
# pours into that corner (the other robot does). Pick's UNREACHABLE is the mirror image of this.
BOWL_UNREACHABLE = {Agent.RIGHT: Location.BOTTOM_RIGHT, Agent.LEFT: Location.BOTTOM_LEFT}

CONTAINERS = tuple(pour_container_name(o.value) for o in GraspObject)
BOWLS = tuple(object_name(b.value) for b in Bowl)


@dataclass
class PourSpec(EpisodeSpec):
    """One Pour episode (`plan` = the pour the expert attempts; the quantity tag is measured).

    `approach_yaw` turns the side grasp's approach from radial (from the agent's base) about z (motion
    variation). The container's dimensions are the world's (`cup`): object variation changes them.
    """

    agent: Agent
    object: GraspObject
    color: Color
    bowl: Bowl
    bowl_color: Color
    location: Location
    plan: str = "partial"
    bowl_xy: tuple[float, float] = (0.0, 0.0)
    xy: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0
    approach_yaw: float = 0.0

    @property
    def body(self) -> str:
        return pour_container_name(self.object.value)

    @property
    def bowl_body(self) -> str:
        return object_name(self.bowl.value)

    def cup(self, world) -> CupShape:
        """The container's outer shape in `world` (`World.shapes`)."""
        return world.shapes.grasp[self.object]

    @property
    def necked(self) -> bool:
        return self.object is GraspObject.BOTTLE  # the one container with a neck (objects.GRASP_SHAPES)

    @property
    def n_particles(self) -> int:
        return N_PARTICLES


def _turn(v: np.ndarray, angle: float) -> np.ndarray:
    """A plan-view vector turned by `angle` (rad) about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def in_bowl(world, spec: PourSpec, p: np.ndarray) -> bool:
    """Whether a particle centre `p` lies inside the bowl: within its walls, between floor and rim."""
    pos, R = world.pose(spec.bowl_body)
    local = R.T @ (p - pos)
    half, h = world.shapes.bowls[spec.bowl]
    inner = half - BOWL_WALL
    if spec.bowl in (Bowl.BIG_CIRCULAR, Bowl.SMALL_CIRCULAR):
        inside = np.hypot(local[0], local[1]) < inner
    else:
        inside = max(abs(local[0]), abs(local[1])) < inner
    return bool(inside and -h / 2 + BOWL_FLOOR - 0.002 < local[2] < h / 2 + PARTICLE_RADIUS)


def in_container(world, spec: PourSpec, p: np.ndarray) -> bool:
    """Whether a particle centre `p` lies within the container's outline (its cavity, in practice)."""
    pos, R = world.pose(spec.body)
    local = R.T @ (p - pos)
    shape = spec.cup(world)
    return bool(np.hypot(local[0], local[1]) < shape.radius and abs(local[2]) < shape.height / 2 + 0.003)


def particle_counts(world, spec: PourSpec) -> dict[str, int]:
    """How many particles lie in the bowl, in the container, and elsewhere (spilled), measured."""
    out = {"bowl": 0, "container": 0, "spilled": 0}
    for p in world.particles[:N_PARTICLES]:
        x = world.d.xpos[p.body]
        if in_bowl(world, spec, x):
            out["bowl"] += 1
        elif in_container(world, spec, x):
            out["container"] += 1
        else:
            out["spilled"] += 1
    return out


def lattice_layer(radius: float, pitch: float) -> list[tuple[float, float]]:
    """Points of a triangular lattice (spacing `pitch`) within `radius`, the origin at a triangle's centre."""
    pts = []
    n = int(radius / pitch) + 2
    for i in range(-n, n + 1):
        for j in range(-n, n + 1):
            x = pitch * (i + 0.5 * j) - pitch / 2
            y = pitch * (np.sqrt(3) / 2) * j - pitch / (2 * np.sqrt(3))
            if np.hypot(x, y) <= radius:
                pts.append((float(x), float(y)))
    return sorted(pts, key=lambda p: np.hypot(*p))


def quantity(counts: dict[str, int]) -> Quantity | None:
    """The quantity tag of measured particle counts (None: nothing poured, ambiguous, or spilled)."""
    n = sum(counts.values())
    f_bowl, f_kept, f_spill = counts["bowl"] / n, counts["container"] / n, counts["spilled"] / n
    if f_spill > MAX_SPILL:
        return None
    if f_bowl >= FULL_MIN:
        return Quantity.FULLY
    if PARTIAL_MIN <= f_bowl <= PARTIAL_MAX and f_kept >= PARTIAL_KEPT:
        return Quantity.PARTIALLY
    return None


class PourTask(TaskBase):
    """Pour (Table 4.1: action, agent, color1, object1, color2, object2, direction, quantity)."""

    name = Task.POUR
    max_steps = 450
    objects = CONTAINERS + BOWLS
    n_particles = N_PARTICLES

    def sample(self, rng: np.random.Generator, choices: Choices) -> PourSpec:
        agent = pick_agent(rng)
        loc = list(Location)[int(rng.integers(len(Location)))]
        if loc is BOWL_UNREACHABLE[agent]:  # redrawn: only these episodes differ from before
            others = [x for x in Location if x is not loc]
            loc = others[int(rng.integers(len(others)))]
        bowl = list(Bowl)[int(rng.integers(len(Bowl)))]
        obj = choices.pick_object(rng)
        color = choices.pick_color(rng)
        bowl_color = choices.pick_color(rng, exclude=(color,))
        plan = ("partial", "full")[int(rng.integers(2))]
        bowl_xy = location_xy(loc, rng)
        xy = self._container_xy(agent, bowl, bowl_xy, obj, rng)
        yaw = float(rng.uniform(-0.6, 0.6)) if obj is GraspObject.MUG else float(rng.uniform(-np.pi, np.pi))
        yaw = self.turned(yaw)  # with the approach (`approach_yaw`): the mug's handle stays clear
        return PourSpec(
            seed=-1,
            agent=agent,
            object=obj,
            color=color,
            bowl=bowl,
            bowl_color=bowl_color,
            location=loc,
            plan=plan,
            bowl_xy=(float(bowl_xy[0]), float(bowl_xy[1])),
            xy=(float(xy[0]), float(xy[1])),
            yaw=yaw,
            approach_yaw=self.yaw_offset,
        )

    def _container_xy(
        self, agent: Agent, bowl: Bowl, bowl_xy: np.ndarray, obj: GraspObject, rng: np.random.Generator
    ) -> np.ndarray:
        """A start spot whose side-grasp corridor stays clear of the bowl.

        The corridor runs radially from the agent's base, turned by the motion variation's offset.
        """
        sign = 1.0 if agent is Agent.LEFT else -1.0
        base = np.array(BASE_XY[agent])
        round_bowl = bowl in (Bowl.BIG_CIRCULAR, Bowl.SMALL_CIRCULAR)
        rb = self.shapes.bowls[bowl][0] * (1.0 if round_bowl else np.sqrt(2))
        rc = self.shapes.grasp[obj].radius
        ok = []
        for x in SPOT_X:
            for y in SPOT_Y:
                spot = np.array([x, sign * y])
                a = (spot - base) / np.linalg.norm(spot - base)
                if self.yaw_offset:
                    a = _turn(a, self.yaw_offset)
                rel = bowl_xy - spot
                u, v = rel @ a, rel @ np.array([-a[1], a[0]])  # bowl centre along / across the approach
                du = u - np.clip(u, -CORRIDOR[0], CORRIDOR[2])
                dv = v - np.clip(v, -CORRIDOR[1], CORRIDOR[1])
                gap = np.hypot(du, dv)
                if gap > rb + 0.012 and np.linalg.norm(rel) > rb + rc + 0.03:
                    ok.append(spot)
        if not ok:  # never with this grid: every agent x location x bowl x jitter keeps >= 4 spots
            raise ValueError(f"no start spot clear of a {bowl.value} at {bowl_xy}")
        return ok[int(rng.integers(len(ok)))] + rng.uniform(-SPOT_JITTER, SPOT_JITTER, 2)

    def reset_internal(self, world, spec: PourSpec, rng: np.random.Generator) -> None:
        world.place(spec.bowl_body, spec.bowl_xy, 0.0, spec.bowl_color)
        world.place(spec.body, spec.xy, spec.yaw, spec.color)
        self._fill(world, spec)

    def _fill(self, world, spec: PourSpec) -> None:
        """Stacks the particles in the cavity: layers of a triangular lattice, centred on a triangle."""
        from dataset_builder.world.scene import TABLE_TOP_Z

        _, floor, r_cavity = pour_cavity(spec.cup(world))
        pitch = 2 * PARTICLE_RADIUS + 0.0008
        layer = lattice_layer(r_cavity - PARTICLE_RADIUS - 0.0005, pitch)
        cx, cy = spec.xy
        for i in range(N_PARTICLES):
            k, j = divmod(i, len(layer))
            z = TABLE_TOP_Z + floor + PARTICLE_RADIUS + 0.0005 + k * pitch
            world.place(f"particle{i}", (cx + layer[j][0], cy + layer[j][1], z), on_table=False)

    def expert(self, world, spec: PourSpec, steps=None, fault=None):
        return pour_expert.expert(world, spec, steps, fault)

    def check_success(self, world, spec: PourSpec) -> tuple[bool, str]:
        n = particle_counts(world, spec)
        if not world.holds(spec.agent, spec.body):
            return False, f"the {spec.agent.value} dropped the {spec.object.value} ({n})"
        if n["spilled"] / N_PARTICLES > MAX_SPILL:
            return False, f"{n['spilled']}/{N_PARTICLES} particles spilled outside the bowl ({n})"
        q = quantity(n)
        if q is None:
            return False, f"{n['bowl']}/{N_PARTICLES} particles in the bowl: neither partial nor full ({n})"
        return True, f"{n['bowl']}/{N_PARTICLES} particles in the bowl ({q.value}; {n})"

    def aimed_tags(self, spec: PourSpec) -> dict:
        return {"quantity": Quantity.FULLY if spec.plan == "full" else Quantity.PARTIALLY}

    def raw_tags(self, world, spec: PourSpec) -> dict[str, str]:
        q = quantity(particle_counts(world, spec))
        return {
            "agent": spec.agent,
            "color1": spec.color,
            "object1": spec.object,
            "color2": spec.bowl_color,
            "object2": spec.bowl,
            "direction": locate(world.pose(spec.bowl_body)[0]),
            "quantity": q,
        }

    def debug(self, world, spec):
        return particle_counts(world, spec)
