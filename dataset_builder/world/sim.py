"""The fast path: robosuite builds the model, MuJoCo steps it with the arms as position servos.

`World` owns one compiled `BimanualTable` model for the life of a process. A 20 Hz control step is one
C call, `mj_step(m, d, nstep)`, with the 12 arm motors turned into joint position servos (gravity
compensated) and the Robotiq fingers on their stock position actuators; robosuite's Python OSC controller
runs at every substep and made a control step 3-5x more expensive.

State and action are 14-vectors, left arm first: 6 joint angles + 1 normalized gripper
opening (1 = fully open, 0 = fully closed) per arm. Determinism: nothing here draws random numbers; all
randomness comes from the `numpy.random.Generator` an episode passes in, and `reset` restores the model
to one recorded initial state, so the same seed gives a bitwise identical episode.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass

import mujoco
import numpy as np

import dataset_builder.world  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from dataset_builder.language.schema import Agent, Color
from dataset_builder.world.camera import RENDER_MSAA, SceneGeometry, camera_options
from dataset_builder.world.carry import Carried
from dataset_builder.world.indexing import Body, collision_groups, index_arms, index_body, to_servos
from dataset_builder.world.objects import SceneShapes
from dataset_builder.world.scene import FRONT_CAMERA, TABLE_TOP_Z, BimanualTable

CONTROL_HZ = 20
TIMESTEP = 0.002  # the default physics step; a task may take fewer, longer ones (`World.set_substeps`)
N_SUBSTEPS = round(1.0 / (CONTROL_HZ * TIMESTEP))
# MuJoCo's semi-implicit Euler (its default), not robosuite's implicitfast. The servos' damping, the only
# stiff velocity term here, is far inside Euler's explicit bound: kv / armature <= 96 / s
# (`indexing.SERVO_KV`), so h * kv / I <= 0.3 at the longest step (3.125 ms) against the bound of 2.
# implicitfast's per-step linearisation and factorisation of the mass matrix bought nothing and cost 17% of
# the physics per episode over the five tasks (paired bench/experts.py; README, Design notes:
# "Integrator"). Recorded in the provenance; resuming or merging across integrators is refused.
INTEGRATOR = "euler"
INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


def timestep_of(substeps: int) -> float:
    """The physics timestep (s) of `substeps` MuJoCo steps per 20 Hz control step."""
    return 1.0 / (CONTROL_HZ * substeps)


GRIPPER_CLOSED_CTRL = 0.8  # Robotiq85 finger_joint range 0..0.8 (0 = open)
JOINT_NAMES = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3", "gripper")
STATE_NAMES = [f"{side}_{j}" for side in ("left", "right") for j in JOINT_NAMES]

COLOR_RGBA: dict[Color, tuple[float, float, float, float]] = {
    Color.RED: (0.85, 0.12, 0.10, 1.0),
    Color.TURQUOISE: (0.15, 0.80, 0.78, 1.0),
    Color.BLUE: (0.12, 0.25, 0.90, 1.0),
    Color.GREEN: (0.15, 0.70, 0.18, 1.0),
    Color.GRAY: (0.50, 0.50, 0.50, 1.0),
    Color.ORANGE: (1.00, 0.55, 0.05, 1.0),
}
PARK_Z = -2.0  # parked objects float (gravity-compensated, collisions off) under the floor, out of view


@dataclass(frozen=True)
class Lighting:
    """A lighting of the scene (the lighting condition draws one per episode).

    Attributes:
        color: RGB tint (0..1 per channel) multiplied into every light and the headlight.
        intensity: Brightness factor on top of the tint.
        ambient: Ambient share added to the scene light (as a fraction of the tinted colour).
    """

    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 1.0
    ambient: float = 0.0


class World:
    """One process's simulator: the compiled scene, the arms, the objects, a renderer.

    Args:
        camera_size: Side of the square front-camera images (pixels).
        lowpoly: Render decimated robot meshes (see `dataset_builder.world.lowpoly`).
        n_particles: Particles compiled into the model for Pour.
        include: Model names of the objects to compile (default all; see `BimanualTable`).
        shapes: Object dimensions (default the standard ones; `dataset_builder.world.variants`). Tasks and
            experts read them back from `World.shapes`.
        carry_particles: Let `carry_particles` carry Pour's particles with their container; False
            simulates their contacts throughout (slower; the A/B of that choice).
        integrator: MuJoCo integrator, "euler" (default, `INTEGRATOR`) or "implicitfast" (robosuite's;
            the A/B of that choice).
    """

    def __init__(
        self,
        camera_size: int = 128,
        lowpoly: bool = True,
        n_particles: int | None = None,
        include=None,
        shapes: SceneShapes | None = None,
        carry_particles: bool = True,
        integrator: str = INTEGRATOR,
    ):
        if integrator not in INTEGRATORS:
            raise ValueError(f"`integrator` must be one of {sorted(INTEGRATORS)}. Got {integrator!r}.")
        kwargs = {} if n_particles is None else {"n_particles": n_particles}
        self.env = BimanualTable(lowpoly=lowpoly, include=include, shapes=shapes, **kwargs)
        self.shapes: SceneShapes = self.env.shapes
        self.m: mujoco.MjModel = self.env.sim.model._model
        self.d: mujoco.MjData = self.env.sim.data._data
        self.m.opt.timestep = TIMESTEP
        self.substeps = N_SUBSTEPS
        self.m.opt.integrator = INTEGRATORS[integrator]
        self.integrator = integrator
        if self.env.particles:
            # Pour's particles in contact make Newton's dense Hessian the cost of a step (5.7 of 7.9 s of
            # a pour episode); conjugate gradient reached the same outcome in 5.3 s (bench/experts.py).
            self.m.opt.solver = mujoco.mjtSolver.mjSOL_CG
        self.camera_size = camera_size
        self.arms = {arm.side: arm for arm in index_arms(self.m, self.env.robots)}
        self.bodies = {name: index_body(self.m, name, obj) for name, obj in self.env.all_objects.items()}
        self.particles = [index_body(self.m, p.name, p) for p in self.env.particles]
        self._carried: Carried | None = None
        self.carry_enabled = carry_particles
        to_servos(self.m, list(self.arms.values()))
        collision_groups(self.m, self.arms)
        self.table_geom = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_GEOM, "table_collision")
        hinge = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, "twist_jar_lid_hinge")
        self.lid_hinge_qpos = int(self.m.jnt_qposadr[hinge]) if hinge >= 0 else -1  # -1: no twist jar
        self.home_qpos = self.d.qpos.copy()
        self._light_defaults = self._lighting_fields()
        self.scratch = mujoco.MjData(self.m)  # IK and collision checks never touch the live state
        self._renderer: mujoco.Renderer | None = None
        self.reset()

    # ----------------------------------------------------------------------------------------- build
    # ----------------------------------------------------------------------------------------- episode
    def reset(self) -> None:
        """Restores the initial state: arms at home, grippers open, every object parked."""
        mujoco.mj_resetData(self.m, self.d)
        self._carried = None
        self.d.qpos[:] = self.home_qpos
        self.set_lighting(None)
        for body in [*self.bodies.values(), *self.particles]:
            self.park(body.name)
        for arm in self.arms.values():
            self.d.ctrl[arm.act] = self.d.qpos[arm.qpos]
            self.d.ctrl[arm.grip_act] = 0.0
        mujoco.mj_forward(self.m, self.d)

    def body(self, name: str) -> Body:
        """Returns an object (or particle) by model name."""
        if name in self.bodies:
            return self.bodies[name]
        for p in self.particles:
            if p.name == name:
                return p
        raise KeyError(f"no object {name!r}; objects are {sorted(self.bodies)}")

    def park(self, name: str) -> None:
        """Removes an object from the scene: collisions off, gravity compensated, below the floor."""
        body = self.body(name)
        idx = list(self.bodies).index(name) if name in self.bodies else len(self.bodies) + int(name[8:])
        self.m.geom_contype[body.geoms] = 0
        self.m.geom_conaffinity[body.geoms] = 0
        self.m.body_gravcomp[body.body] = 1.0
        self.d.qpos[body.qpos : body.qpos + 7] = (3.0 + 0.3 * idx, 0.0, PARK_Z, 1, 0, 0, 0)
        self.d.qvel[body.dof : body.dof + 6] = 0.0

    def place(
        self, name: str, pos, yaw: float = 0.0, color: Color | str | None = None, on_table: bool = True
    ):
        """Puts an object into the scene at `pos` (x, y[, z]) with heading `yaw` (rad).

        With `on_table`, z is the table top plus the object's half height (its bottom rests on the table).
        """
        body = self.body(name)
        self.m.geom_contype[body.geoms] = body.contype
        self.m.geom_conaffinity[body.geoms] = body.conaffinity
        self.m.body_gravcomp[body.body] = 0.0
        z = TABLE_TOP_Z + body.half_height + 0.001 if on_table else pos[2]
        quat = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        self.d.qpos[body.qpos : body.qpos + 7] = (pos[0], pos[1], z, *quat)
        self.d.qvel[body.dof : body.dof + 6] = 0.0
        if color is not None:
            self.set_color(name, color)

    def set_color(self, name: str, color: Color | str) -> None:
        """Recolors an object's visual geoms (no recompilation needed)."""
        self.m.geom_rgba[self.body(name).visual_geoms] = COLOR_RGBA[Color(color)]

    # ----------------------------------------------------------------------------------------- lighting
    def _lighting_fields(self) -> dict[str, np.ndarray]:
        m, h = self.m, self.m.vis.headlight
        return {
            "light_diffuse": m.light_diffuse.copy(),
            "light_ambient": m.light_ambient.copy(),
            "light_specular": m.light_specular.copy(),
            "head_diffuse": h.diffuse.copy(),
            "head_ambient": h.ambient.copy(),
            "head_specular": h.specular.copy(),
        }

    def set_lighting(self, light: Lighting | None) -> None:
        """Tints and scales the scene's lights (None: the compiled defaults). Rendering only, no physics.

        MuJoCo's renderer reads `light_*` and `vis.headlight` at every `update_scene`, so changing them at
        run time needs no recompilation; `reset` restores the defaults.
        """
        m, h, d = self.m, self.m.vis.headlight, self._light_defaults
        if light is None:
            m.light_diffuse[:] = d["light_diffuse"]
            m.light_ambient[:] = d["light_ambient"]
            m.light_specular[:] = d["light_specular"]
            h.diffuse[:] = d["head_diffuse"]
            h.ambient[:] = d["head_ambient"]
            h.specular[:] = d["head_specular"]
            return
        rgb = np.asarray(light.color, float) * light.intensity
        m.light_diffuse[:] = np.clip(d["light_diffuse"] * rgb, 0.0, 1.0)
        m.light_ambient[:] = np.clip(d["light_ambient"] + light.ambient * rgb, 0.0, 1.0)
        m.light_specular[:] = np.clip(d["light_specular"] * rgb, 0.0, 1.0)
        h.diffuse[:] = np.clip(d["head_diffuse"] * rgb, 0.0, 1.0)
        h.ambient[:] = np.clip(d["head_ambient"] * rgb, 0.0, 1.0)
        h.specular[:] = np.clip(d["head_specular"] * rgb, 0.0, 1.0)

    # ----------------------------------------------------------------------------------------- stepping
    def set_substeps(self, substeps: int) -> None:
        """Physics steps per 20 Hz control step: the timestep becomes ``1 / (20 * substeps)`` seconds.

        Raises:
            ValueError: If ``substeps`` is not a positive integer.
        """
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"`substeps` must be a positive integer. Got {substeps!r}.")
        self.substeps = substeps
        self.m.opt.timestep = timestep_of(substeps)

    @property
    def unstable(self) -> bool:
        """Whether MuJoCo met a NaN or huge acceleration since the last `reset`.

        MuJoCo then resets the state by itself and carries on, so the episode must not be judged by what
        follows.
        """
        return self.d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0

    def step(self, action: np.ndarray, n: int = 1) -> None:
        """Runs `n` 20 Hz control steps towards a 14-d action (left arm first, gripper = opening 0..1)."""
        for side, off in ((Agent.LEFT, 0), (Agent.RIGHT, 7)):
            arm = self.arms[side]
            self.d.ctrl[arm.act] = action[off : off + 6]
            self.d.ctrl[arm.grip_act] = GRIPPER_CLOSED_CTRL * (
                1.0 - float(np.clip(action[off + 6], 0.0, 1.0))
            )
        if self._carried is None:
            mujoco.mj_step(self.m, self.d, nstep=self.substeps * n)
            return
        for _ in range(n):  # carried particles: put back in place after every control step
            mujoco.mj_step(self.m, self.d, nstep=self.substeps)
            self._carried.sync(self.d)

    # ----------------------------------------------------------------------------------------- carrying
    def carry_particles(self, name: str, n: int) -> None:
        """The first `n` particles ride rigidly with object `name` (a container) until `release_particles`.

        Resting in a container that is only reached for, grasped and carried, Pour's particles are most of
        a pour's physics: their stacked contacts keep the constraint solver at its iteration cap while
        nothing happens to them. Carried, their collisions are off, their weight is held up
        (`xfrc_applied`), and after every control step (and when carrying starts) each is put back at
        its pose in the container's frame with the container's velocity at that point. In between they
        drift from it by the container's change of velocity over the step: a few millimetres at most,
        when the fingers close on it (half a pixel at 128 px, inside the cavity). `release_particles`
        puts them back exactly, at rest in the container, and the expert releases them before the tilt,
        where they flow under the full contact physics again.

        A world made with `carry_particles=False` leaves them to the physics (this is then a no-op).

        Raises:
            ValueError: If particles are carried already or `n` is outside 1..len(particles).
        """
        if self._carried is not None:
            raise ValueError("the particles are carried already; release_particles first")
        if not 1 <= n <= len(self.particles):
            raise ValueError(f"can carry 1..{len(self.particles)} particles; got {n}")
        if not self.carry_enabled:
            return
        parts = self.particles[:n]
        for p in parts:
            self.m.geom_contype[p.geoms] = 0
            self.m.geom_conaffinity[p.geoms] = 0
            self.d.xfrc_applied[p.body, 2] = -self.m.opt.gravity[2] * self.m.body_subtreemass[p.body]
        self._carried = Carried.of(self.d, self.body(name), parts)
        self._carried.sync(self.d)  # moving with the container from the first step

    def release_particles(self) -> None:
        """Hands the carried particles back to the physics (collisions on), at rest in the container."""
        if self._carried is None:
            return
        self._carried.sync(self.d)
        for p in self._carried.parts:
            self.m.geom_contype[p.geoms] = p.contype
            self.m.geom_conaffinity[p.geoms] = p.conaffinity
            self.d.xfrc_applied[p.body] = 0.0
        self._carried = None

    @property
    def carrying(self) -> bool:
        """Whether particles ride with a container (`carry_particles`)."""
        return self._carried is not None

    def state(self) -> np.ndarray:
        """The 14-d observation: joint angles + gripper opening per arm, left arm first (float32)."""
        out = np.empty(14, dtype=np.float32)
        for side, off in ((Agent.LEFT, 0), (Agent.RIGHT, 7)):
            arm = self.arms[side]
            out[off : off + 6] = self.d.qpos[arm.qpos]
            out[off + 6] = 1.0 - self.d.qpos[arm.finger_qpos] / GRIPPER_CLOSED_CTRL
        return out

    def arm_q(self, side: Agent) -> np.ndarray:
        """Current joint angles (6,) of one arm."""
        return self.d.qpos[self.arms[side].qpos].copy()

    def site_pose(self, side: Agent) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of an arm's grip site."""
        s = self.arms[side].site
        return self.d.site_xpos[s].copy(), self.d.site_xmat[s].reshape(3, 3).copy()

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of an object's root body."""
        b = self.body(name).body
        return self.d.xpos[b].copy(), self.d.xmat[b].reshape(3, 3).copy()

    # ----------------------------------------------------------------------------------------- contacts
    def contacts(self, geoms_a: np.ndarray, geoms_b: np.ndarray) -> int:
        """Number of active contacts between two geom sets."""
        a, b = set(geoms_a.tolist()), set(geoms_b.tolist())
        n = 0
        for i in range(self.d.ncon):
            c = self.d.contact[i]
            if (c.geom1 in a and c.geom2 in b) or (c.geom1 in b and c.geom2 in a):
                n += 1
        return n

    def holds(self, side: Agent, name: str) -> bool:
        """True if both fingers of `side` touch object `name` (a two-sided grasp)."""
        arm, geoms = self.arms[side], self.body(name).geoms
        return all(self.contacts(arm.pad_geoms[s], geoms) > 0 for s in ("left", "right"))

    # ----------------------------------------------------------------------------------------- render
    def render(self) -> np.ndarray:
        """The front camera image, (H, W, 3) uint8."""
        if self._renderer is None:
            # No multisampling: on Mesa's CPU rasteriser 4x MSAA (MuJoCo's default) triples the cost of a
            # 128 px frame (23 vs 7 ms measured) for edges a 128 px policy or captioner cannot use.
            self.m.vis.quality.offsamples = RENDER_MSAA
            self._renderer = mujoco.Renderer(self.m, self.camera_size, self.camera_size)
            self._opt = camera_options()
        r = self._renderer
        r.update_scene(self.d, camera=FRONT_CAMERA, scene_option=self._opt)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        return r.render().copy()

    @functools.cached_property
    def geometry(self) -> SceneGeometry:
        """This world's `camera.SceneGeometry`: grip sites, projection and segmentation of its camera."""
        return SceneGeometry(self, self.camera_size)

    def close(self) -> None:
        """Frees the renderers' GL contexts."""
        if "geometry" in self.__dict__:
            self.geometry.close()
        if self._renderer is not None:
            with contextlib.suppress(Exception):
                self._renderer.close()
            self._renderer = None


@functools.cache
def scene_geometry(camera_size: int = 128) -> SceneGeometry:
    """This process's `SceneGeometry` of the standard scene, compiled on first use (~3 s).

    Only the arms and the camera are compiled: objects move neither the grip sites nor the camera.
    """
    return SceneGeometry(World(include=(), camera_size=camera_size), camera_size)
