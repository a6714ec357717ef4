"""Where the arms and objects of a compiled robosuite scene live in MuJoCo's arrays, and the arms' setup.

`World` indexes the model once: each arm's joints, actuators, grip site and geoms (`Arm`), each object's
free joint and geoms (`Body`). `to_servos` turns the arm motors into gravity-compensated joint position
servos; `collision_groups` drops the collisions among one arm's own links.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from dataset_builder.language.schema import Agent

# Joint servo gains (shoulder pan .. wrist 3); torque limits stay robosuite's (150 / 28 Nm).
SERVO_KP = np.array([2500.0, 2500.0, 1800.0, 600.0, 600.0, 400.0])
SERVO_KV = np.array([220.0, 220.0, 160.0, 45.0, 45.0, 30.0])
GRIPPER_KP = 20.0  # robosuite's value; 40 squeezes the hollow ring objects until they pop out


@dataclass
class Arm:
    """Indices of one UR5e + Robotiq85 in the compiled model."""

    side: Agent
    qpos: np.ndarray  # (6,) qpos addresses of the arm joints
    dof: np.ndarray  # (6,) dof addresses of the arm joints
    act: np.ndarray  # (6,) arm actuator ids
    grip_act: np.ndarray  # (2,) finger actuator ids
    finger_qpos: int  # qpos address of the driving finger joint
    site: int  # grip site id (z = approach, x = closing direction)
    geoms: np.ndarray  # every geom of arm + gripper
    gripper_geoms: np.ndarray  # gripper geoms only
    pad_geoms: dict[str, np.ndarray] = field(default_factory=dict)  # "left"/"right" finger geoms
    lo: np.ndarray = field(default_factory=lambda: np.zeros(6))
    hi: np.ndarray = field(default_factory=lambda: np.zeros(6))


@dataclass
class Body:
    """A movable object: its root body, free joint addresses and geoms."""

    name: str
    body: int
    qpos: int  # address of the 7 free-joint qpos
    dof: int  # address of the 6 free-joint dofs
    geoms: np.ndarray
    visual_geoms: np.ndarray
    contype: np.ndarray
    conaffinity: np.ndarray
    half_height: float


def subtree_bodies(m: mujoco.MjModel, root: int) -> list[int]:
    """The body `root` and every body below it in the model's tree."""
    out = [root]
    for b in range(root + 1, m.nbody):
        if m.body_parentid[b] in out:
            out.append(b)
    return out


def _joint(m: mujoco.MjModel, name: str) -> int:
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
    if j < 0:
        raise KeyError(f"joint {name!r} not in the model")
    return j


def _geoms_of(m: mujoco.MjModel, bodies: list[int]) -> np.ndarray:
    return np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies])


def index_arms(m: mujoco.MjModel, robots) -> list[Arm]:
    """The two arms of robosuite's `robots` (right robot first, as robosuite orders them); gravity off."""
    arms = []
    for robot, side in zip(robots, (Agent.RIGHT, Agent.LEFT), strict=True):
        qpos = np.array(robot._ref_joint_pos_indexes)
        dof = np.array(robot._ref_joint_vel_indexes)
        act = np.array(robot._ref_arm_joint_actuator_indexes)
        gripper = robot.gripper["right"]
        grip_act = np.array([m.actuator(a).id for a in gripper.actuators])
        finger_qpos = int(m.jnt_qposadr[_joint(m, gripper.joints[0])])
        site = m.site(gripper.important_sites["grip_site"]).id
        bodies = subtree_bodies(m, m.body(robot.robot_model.root_body).id)
        geoms = _geoms_of(m, bodies)
        ggeoms = _geoms_of(m, subtree_bodies(m, m.body(gripper.root_body).id))
        pads = {
            s: np.array(
                [m.geom(n).id for k in (f"{s}_finger", f"{s}_fingerpad") for n in gripper.important_geoms[k]]
            )
            for s in ("left", "right")
        }
        lo, hi = m.jnt_range[[m.dof_jntid[i] for i in dof]].T
        arms.append(Arm(side, qpos, dof, act, grip_act, finger_qpos, site, geoms, ggeoms, pads, lo, hi))
        m.body_gravcomp[bodies] = 1.0
    return arms


def index_body(m: mujoco.MjModel, name: str, obj) -> Body:
    """The movable object (or particle) `obj`, model name `name`: a robosuite object with a free joint."""
    b = m.body(obj.root_body).id
    geoms = _geoms_of(m, subtree_bodies(m, b))
    vis = np.array([g for g in geoms if m.geom_group[g] == 1])
    jnt = m.body_jntadr[b]
    return Body(
        name,
        b,
        int(m.jnt_qposadr[jnt]),
        int(m.jnt_dofadr[jnt]),
        geoms,
        vis,
        m.geom_contype[geoms].copy(),
        m.geom_conaffinity[geoms].copy(),
        float(abs(obj.bottom_offset[2])),
    )


def to_servos(m: mujoco.MjModel, arms: list[Arm]) -> None:
    """Turns each arm's motors into joint position servos (`SERVO_KP`, `SERVO_KV`); sets the finger gains."""
    for arm in arms:
        for a, kp, kv in zip(arm.act, SERVO_KP, SERVO_KV, strict=True):
            m.actuator_forcelimited[a] = 1
            m.actuator_forcerange[a] = m.actuator_ctrlrange[a]
            m.actuator_ctrllimited[a] = 0
            m.actuator_gaintype[a] = mujoco.mjtGain.mjGAIN_FIXED
            m.actuator_gainprm[a, :3] = (kp, 0, 0)
            m.actuator_biastype[a] = mujoco.mjtBias.mjBIAS_AFFINE
            m.actuator_biasprm[a, :3] = (0, -kp, -kv)
        m.actuator_gainprm[arm.grip_act, 0] = GRIPPER_KP
        m.actuator_biasprm[arm.grip_act, 1] = -GRIPPER_KP


def collision_groups(m: mujoco.MjModel, arms: dict[Agent, Arm]) -> None:
    """No collisions among one arm's own links; arms still collide with each other, grippers, the world.

    Bit 0 is the world (table, mounts, objects, grippers); bit 1 the left arm's links, bit 2 the right
    arm's. MuJoCo collides two geoms when (contype1 & conaffinity2) or (contype2 & conaffinity1). The
    grippers keep their own contacts: the Robotiq's finger links rest on them (without them the
    linkage goes unstable). The links' mesh-mesh self checks cost a third of every step.
    """
    for side, bit, other in ((Agent.LEFT, 2, 4), (Agent.RIGHT, 4, 2)):
        arm = arms[side]
        g = np.setdiff1d(arm.geoms, arm.gripper_geoms)
        g = g[(m.geom_contype[g] | m.geom_conaffinity[g]) > 0]
        m.geom_contype[g] = bit
        m.geom_conaffinity[g] = 1 | other
