"""The robosuite scene: a table, two UR5e side by side, a front camera, and every object of the thesis.

`BimanualTable` is an ordinary robosuite environment (a `TwoArmEnv` built with the hooks of
`two_arm_lift.py`), so robosuite's own controllers can drive it (the stock OSC_POSE path measured by
`bench/sim_speed.py`). The recorder does not step it through `env.step`: `dataset_builder.world.sim.World`
takes the compiled MuJoCo model and runs the arms as position servos (ARCHITECTURE.md, "Speed").

Every object lives in the one compiled model; objects an episode does not use are parked off-table with
collisions off, so one model (compiled once per process) serves every task and episode.
"""

from __future__ import annotations

import logging

import numpy as np

logging.getLogger("robosuite_logs").addFilter(lambda r: r.levelno >= logging.ERROR)

from robosuite.environments.manipulation.two_arm_env import TwoArmEnv  # noqa: E402
from robosuite.models.arenas import TableArena  # noqa: E402
from robosuite.models.tasks import ManipulationTask  # noqa: E402

from dataset_builder.language.schema import Bowl, GraspObject  # noqa: E402
from dataset_builder.world import objects as objs  # noqa: E402
from dataset_builder.world import pour_objects  # noqa: E402
from dataset_builder.world.lowpoly import decimate_meshes  # noqa: E402

TABLE_SIZE = (0.8, 1.2, 0.05)
TABLE_TOP_Z = 0.8
ROBOT_Y = 0.30  # bases at y = -0.30 (robot0, the right robot) and +0.30 (robot1, the left robot)
FRONT_CAMERA = "front"
# The front camera: where it stands, what it looks at, its vertical field of view (degrees). Close enough
# that a container is ~10 x 20 px at 128 px (from (1.25, 0, 1.75) it was ~4 x 8 px, too few to tell a mug
# from a jar); the table cells of every task, the lids' landing spots and the arms' bases stay in view.
CAMERA_POS = (0.85, 0.0, 1.45)
CAMERA_TARGET = (-0.1, 0.0, 0.9)
CAMERA_FOVY = 52.0
N_PARTICLES = 24


def lookat_quat(pos, target) -> np.ndarray:
    """Returns the (w, x, y, z) quaternion of a MuJoCo camera at `pos` looking at `target` (z up)."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, (0.0, 0.0, 1.0))
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    R = np.stack([x, y, -f], axis=1)  # MuJoCo cameras look along their -z axis
    w = np.sqrt(max(1e-12, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    return np.array(
        [w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)]
    )


def object_name(kind: str) -> str:
    """Model name of an object kind ("mug", "soda can", "big circular bowl", ...)."""
    return kind.replace(" ", "_")


def pour_container_name(kind: str) -> str:
    """Model name of the cavity variant of a graspable kind that Pour uses ("pour_soda_can", ...)."""
    return "pour_" + object_name(kind)


class BimanualTable(TwoArmEnv):
    """Two UR5e arms in robosuite's "parallel" layout at one long edge of a 0.8 x 1.2 m table.

    Args:
        lowpoly: Decimate the robots' visual meshes (341k triangles) before compiling; the look at 128 px
            is unchanged and rendering is ~3.5x faster.
        n_particles: Pourable particles in the model (parked until a Pour episode uses them).
        include: Model names of the objects to compile (default: all). A task's world holds only what it
            uses: every parked free body still costs simulation time (24 particles double a step).
        shapes: Dimensions of the objects (default the standard ones; object variation compiles others).
        **kwargs: Passed to robosuite's `TwoArmEnv` (e.g. `controller_configs`, `camera_heights`).
    """

    def __init__(
        self,
        lowpoly: bool = True,
        n_particles: int = N_PARTICLES,
        include=None,
        shapes: objs.SceneShapes | None = None,
        **kwargs,
    ):
        self.include = None if include is None else set(include)
        self.shapes = objs.STANDARD_SHAPES if shapes is None else shapes
        self.table_full_size = TABLE_SIZE
        self.table_offset = np.array((0.0, 0.0, TABLE_TOP_Z))
        self.n_particles = n_particles
        self.lowpoly = lowpoly
        defaults = dict(  # noqa: C408  (robosuite keyword arguments)
            robots=["UR5e", "UR5e"],
            env_configuration="parallel",
            gripper_types="default",
            initialization_noise=None,
            use_camera_obs=False,
            has_renderer=False,
            has_offscreen_renderer=False,
            render_camera=FRONT_CAMERA,
            control_freq=20,
            lite_physics=True,
            horizon=100000,
            ignore_done=True,
            hard_reset=False,
            camera_names=FRONT_CAMERA,
            renderer="mujoco",
        )
        defaults.update(kwargs)
        super().__init__(**defaults)

    def _load_model(self):
        super()._load_model()
        # robot0 at -y is the right robot, robot1 at +y the left one (the robots' own left is +y).
        for robot, dy in zip(self.robots, (-ROBOT_Y, ROBOT_Y), strict=True):
            xpos = np.array(robot.robot_model.base_xpos_offset["table"](self.table_full_size[0])) + (0, dy, 0)
            robot.robot_model.set_base_xpos(xpos)
        arena = TableArena(
            table_full_size=self.table_full_size,
            table_friction=(1.0, 5e-3, 1e-4),
            table_offset=self.table_offset,
        )
        arena.set_origin([0, 0, 0])
        arena.set_camera(
            FRONT_CAMERA,
            pos=CAMERA_POS,
            quat=lookat_quat(CAMERA_POS, CAMERA_TARGET),
            camera_attribs={"fovy": f"{CAMERA_FOVY:g}"},
        )
        shapes = self.shapes
        self.grasp_objects = {
            k: objs.make_container(object_name(k.value), s) for k, s in shapes.grasp.items()
        }
        self.bowls = {b: objs.make_bowl(object_name(b.value), b, shape=shapes.bowls[b]) for b in Bowl}
        self.twist_jar = objs.make_twist_jar("twist_jar", shapes.jar)
        self.saucepan = objs.make_saucepan("saucepan", shapes.pan)
        self.saucepan_lid = objs.make_saucepan_lid("saucepan_lid", shapes.pan.lid_radius)
        self.particles = [pour_objects.make_particle(f"particle{i}") for i in range(self.n_particles)]
        everything = [
            *self.grasp_objects.values(),
            *self.bowls.values(),
            self.twist_jar,
            self.saucepan,
            self.saucepan_lid,
        ]
        # Pour's containers (same shapes, with a cavity): compiled only into a world that names them
        self.pour_containers = {
            k: pour_objects.make_pour_container(pour_container_name(k.value), s)
            for k, s in shapes.grasp.items()
        }
        if self.include is not None:
            everything += list(self.pour_containers.values())
            unknown = self.include - {o.name for o in everything}
            if unknown:
                raise ValueError(
                    f"unknown objects {sorted(unknown)}; known: {sorted(o.name for o in everything)}"
                )
            everything = [o for o in everything if o.name in self.include]
        self._included = {o.name: o for o in everything}
        everything += self.particles
        self.model = ManipulationTask(
            mujoco_arena=arena, mujoco_robots=[r.robot_model for r in self.robots], mujoco_objects=everything
        )

    def _initialize_sim(self, xml_string=None):
        if xml_string is None and self.lowpoly:
            xml_string = decimate_meshes(self.model.get_xml())
        super()._initialize_sim(xml_string)

    def _reset_internal(self):
        # Robots go to their init pose; object placement belongs to World (seeded per episode).
        super()._reset_internal()

    def reward(self, action=None):
        """Unused: success is checked per task from the simulator state."""
        return 0.0

    def _check_success(self):
        return False

    @property
    def all_objects(self) -> dict[str, object]:
        """Every movable object compiled into the scene, by model name (particles excluded)."""
        return dict(self._included)


__all__ = ["BimanualTable", "GraspObject", "FRONT_CAMERA", "object_name", "lookat_quat"]
