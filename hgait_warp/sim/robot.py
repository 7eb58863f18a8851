"""Our own MJCF of the Unitree Laikago, built from the spec (``shared/reference/laikago.md``).

Primitive collision geoms only (box trunk, sphere hips, capsule thighs and calves, sphere feet), so
MuJoCo Warp stays on its fast primitive narrowphase. Only robot-vs-floor contacts exist: robot geoms
have ``contype=1, conaffinity=0`` and the floor ``contype=0, conaffinity=1``, so no self collision is
ever generated. The joint PD is ours (a Warp kernel at the physics rate); the actuators here are
plain motors (gear 1) whose ``ctrlrange`` is the spec's torque limit.

Joint and actuator order is the project's everywhere: legs [FR, FL, RR, RL], within a leg
(hip,) thigh, calf. With ``robot.dof == 8`` the hip joints do not exist: each hip body is welded to
the trunk at the nominal hip angle (the paper's robot).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from gaitspec.models import LEGS, GaitSpec, Robot, Timing

# --------------------------------------------------------------------------- robot facts (laikago.md)
HIP_ORIGIN_X = 0.21935
HIP_ORIGIN_Y = 0.0875
THIGH_OFFSET_Y = 0.037
THIGH_LENGTH = 0.25
CALF_LENGTH = 0.25
FOOT_RADIUS = 0.0265

TRUNK_MASS = 13.733
TRUNK_COM = (0.002284, -4.1e-5, 0.025165)
TRUNK_INERTIA = (0.0733, 0.2507, 0.2545)
TRUNK_HALF_SIZE = (0.5616 / 2, 0.172 / 2, 0.1875 / 2)

HIP_MASS = 1.096
HIP_INERTIA = (1e-3, 1e-3, 1e-3)
HIP_RADIUS = 0.046  # collision sphere around the hip motor (fall detection only)

THIGH_MASS = 1.528
THIGH_COM = (-0.000482, 0.02001, -0.031996)  # y sign: right legs -, left legs + (applied below)
THIGH_INERTIA = (0.00992, 0.00928, 0.00178)
THIGH_RADIUS = 0.022
THIGH_GEOM_END = 0.20  # capsule stops short of the knee: a knee on the ground is the calf's contact

CALF_MASS = 0.241
CALF_COM = (-0.002196, -0.000381, -0.12338)
CALF_INERTIA = (0.00618, 0.00620, 3.5e-5)
CALF_RADIUS = 0.016
CALF_GEOM_END = 0.20  # capsule stops short of the foot sphere, so standing touches only the feet

FOOT_MASS = 0.06

# joint ranges in radians; hip for the right legs, mirrored for the left legs
HIP_RANGE_RIGHT = (-1.047, 0.873)
THIGH_RANGE = (-0.524, 3.927)
CALF_RANGE = (-2.775, -0.611)

RIGHT_LEGS = ("FR", "RR")


def _side(leg: str) -> float:
    """+1 for left legs (+y), -1 for right legs."""
    return -1.0 if leg in RIGHT_LEGS else 1.0


def _front(leg: str) -> float:
    return 1.0 if leg[0] == "F" else -1.0


def joint_kinds(robot: Robot) -> tuple[str, ...]:
    """Joint kinds of one leg in order: ('thigh', 'calf') or ('hip', 'thigh', 'calf')."""
    return ("hip", "thigh", "calf") if robot.dof == 12 else ("thigh", "calf")


def joint_names(robot: Robot) -> list[str]:
    """Actuated joint names in the project's order, e.g. ``FR_thigh_joint``."""
    return [f"{leg}_{kind}_joint" for leg in LEGS for kind in joint_kinds(robot)]


def joint_range(leg: str, kind: str) -> tuple[float, float]:
    if kind == "hip":
        lo, hi = HIP_RANGE_RIGHT
        return (lo, hi) if leg in RIGHT_LEGS else (-hi, -lo)
    return THIGH_RANGE if kind == "thigh" else CALF_RANGE


def nominal_joint_pos(robot: Robot) -> np.ndarray:
    """(nj,) nominal joint angles (the reset pose and the PD's reference for zero action)."""
    return np.array([getattr(robot.nominal, k) for _ in LEGS for k in joint_kinds(robot)], dtype=np.float64)


def torque_limits(robot: Robot) -> np.ndarray:
    """(nj,) motor torque limit per actuated joint."""
    return np.array([getattr(robot.torque_limit, k) for _ in LEGS for k in joint_kinds(robot)], dtype=np.float64)


# --------------------------------------------------------------------------- MJCF
def _v(*xs: float) -> str:
    return " ".join(f"{x:.9g}" for x in xs)


def _calf_with_foot_inertial() -> tuple[tuple[float, ...], float, tuple[float, ...]]:
    """Calf and foot as one rigid inertial (the foot is welded to the calf): pos, mass, fullinertia."""
    m_c, m_f = CALF_MASS, FOOT_MASS
    c = np.array(CALF_COM)
    f = np.array((0.0, 0.0, -CALF_LENGTH))
    mass = m_c + m_f
    com = (m_c * c + m_f * f) / mass
    i_foot = 0.4 * m_f * FOOT_RADIUS**2  # solid sphere

    def shifted(inertia: np.ndarray, m: float, d: np.ndarray) -> np.ndarray:
        return inertia + m * (d @ d * np.eye(3) - np.outer(d, d))  # parallel-axis theorem

    total = shifted(np.diag(CALF_INERTIA), m_c, c - com) + shifted(np.eye(3) * i_foot, m_f, f - com)
    full = (total[0, 0], total[1, 1], total[2, 2], total[0, 1], total[0, 2], total[1, 2])
    return tuple(com), mass, full


def _leg_xml(leg: str, robot: Robot) -> str:
    s = _side(leg)
    hip_pos = (_front(leg) * HIP_ORIGIN_X, s * HIP_ORIGIN_Y, 0.0)
    thigh_com = (THIGH_COM[0], s * THIGH_COM[1], THIGH_COM[2])
    calf_com, calf_mass, calf_inertia = _calf_with_foot_inertial()
    n = robot.nominal
    # Each link's frame is written at its nominal angle and each joint's ``ref`` is that angle: then
    # qpos0 (MuJoCo's reset and kinematic reference) is the nominal pose while q = 0 is still the
    # straight leg of laikago.md (MuJoCo rotates a hinge by q - qpos0 from the written frame).
    hip_frame = f'pos="{_v(*hip_pos)}" axisangle="1 0 0 {n.hip:.9g}"'
    if robot.dof == 12:
        lo, hi = joint_range(leg, "hip")
        hip_joint = f'<joint name="{leg}_hip_joint" axis="1 0 0" ref="{n.hip:.9g}" range="{_v(lo, hi)}"/>'
    else:
        hip_joint = ""  # hips locked: no joint, the hip body is welded at the nominal hip angle
    tlo, thi = joint_range(leg, "thigh")
    clo, chi = joint_range(leg, "calf")
    return f"""
      <body name="{leg}_hip" {hip_frame}>
        {hip_joint}
        <inertial pos="0 0 0" mass="{HIP_MASS}" diaginertia="{_v(*HIP_INERTIA)}"/>
        <geom name="{leg}_hip" type="sphere" size="{HIP_RADIUS}"/>
        <body name="{leg}_thigh" pos="{_v(0.0, s * THIGH_OFFSET_Y, 0.0)}" axisangle="0 1 0 {n.thigh:.9g}">
          <joint name="{leg}_thigh_joint" axis="0 1 0" ref="{n.thigh:.9g}" range="{_v(tlo, thi)}"/>
          <inertial pos="{_v(*thigh_com)}" mass="{THIGH_MASS}" diaginertia="{_v(*THIGH_INERTIA)}"/>
          <geom name="{leg}_thigh" type="capsule" size="{THIGH_RADIUS}" fromto="0 0 0 0 0 {-THIGH_GEOM_END}"/>
          <body name="{leg}_calf" pos="{_v(0.0, 0.0, -THIGH_LENGTH)}" axisangle="0 1 0 {n.calf:.9g}">
            <joint name="{leg}_calf_joint" axis="0 1 0" ref="{n.calf:.9g}" range="{_v(clo, chi)}"/>
            <inertial pos="{_v(*calf_com)}" mass="{calf_mass:.9g}" fullinertia="{_v(*calf_inertia)}"/>
            <geom name="{leg}_calf" type="capsule" size="{CALF_RADIUS}" fromto="0 0 0 0 0 {-CALF_GEOM_END}"/>
            <geom name="{leg}_foot" type="sphere" size="{FOOT_RADIUS}" pos="{_v(0.0, 0.0, -CALF_LENGTH)}"/>
          </body>
        </body>
      </body>"""


def _actuators_xml(robot: Robot) -> str:
    lines = []
    for leg in LEGS:
        for kind in joint_kinds(robot):
            lim = getattr(robot.torque_limit, kind)
            lines.append(
                f'    <motor name="{leg}_{kind}" joint="{leg}_{kind}_joint" gear="1" ctrlrange="{_v(-lim, lim)}"/>'
            )
    return "\n".join(lines)


# Solver defaults, chosen for speed at dt = 2.5 ms with few contacts: Newton converges in 1-3
# iterations here; a pyramidal cone keeps every constraint row linear (no cone Hessian).
SOLVER_DEFAULTS = dict(solver="Newton", iterations=4, ls_iterations=8, cone="pyramidal", tolerance=1e-6)


def laikago_mjcf(
    robot: Robot,
    timing: Timing | None = None,
    *,
    solver: str = SOLVER_DEFAULTS["solver"],
    iterations: int = SOLVER_DEFAULTS["iterations"],
    ls_iterations: int = SOLVER_DEFAULTS["ls_iterations"],
    cone: str = SOLVER_DEFAULTS["cone"],
    tolerance: float = SOLVER_DEFAULTS["tolerance"],
) -> str:
    """The MJCF text of Laikago for ``robot`` (8 or 12 DOF) standing on a plane floor."""
    dt = (timing or Timing()).sim_dt
    legs = "".join(_leg_xml(leg, robot) for leg in LEGS)
    mu = robot.friction
    return f"""<mujoco model="laikago_{robot.dof}dof">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{dt:.9g}" integrator="Euler" solver="{solver}" iterations="{iterations}"
          ls_iterations="{ls_iterations}" cone="{cone}" tolerance="{tolerance:.9g}"/>
  <default>
    <!-- robot geoms collide only with the floor (contype 1 vs the floor's conaffinity 1) -->
    <geom contype="1" conaffinity="0" condim="3" friction="{mu:.9g} 0.005 0.0001"/>
    <joint damping="0" armature="0"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" contype="0" conaffinity="1"/>
    <body name="trunk" pos="0 0 {robot.base_height:.9g}">
      <freejoint name="root"/>
      <inertial pos="{_v(*TRUNK_COM)}" mass="{TRUNK_MASS}" diaginertia="{_v(*TRUNK_INERTIA)}"/>
      <geom name="trunk" type="box" size="{_v(*TRUNK_HALF_SIZE)}"/>{legs}
    </body>
  </worldbody>
  <actuator>
{_actuators_xml(robot)}
  </actuator>
</mujoco>
"""


def _robot_and_timing(spec: GaitSpec | Robot) -> tuple[Robot, Timing]:
    if isinstance(spec, Robot):
        return spec, Timing()
    return spec.robot, spec.timing


def laikago_model(spec: GaitSpec | Robot, **solver_options) -> mujoco.MjModel:
    """Compiled model: ``opt.timestep = sim_dt`` and ``qpos0`` = the nominal standing pose."""
    robot, timing = _robot_and_timing(spec)
    mjm = mujoco.MjModel.from_xml_string(laikago_mjcf(robot, timing, **solver_options))
    # qpos0 comes from the MJCF (trunk position, joint refs); check it rather than overwrite it:
    # writing qpos0 after compiling would move MuJoCo's kinematic reference of every hinge.
    expected = np.concatenate([[0.0, 0.0, robot.base_height, 1.0, 0.0, 0.0, 0.0], nominal_joint_pos(robot)])
    assert np.allclose(mjm.qpos0, expected), (mjm.qpos0, expected)
    return mjm


# --------------------------------------------------------------------------- index helpers
def _ids(mjm: mujoco.MjModel, obj: mujoco.mjtObj, names: list[str]) -> np.ndarray:
    ids = np.array([mujoco.mj_name2id(mjm, obj, n) for n in names], dtype=np.int32)
    missing = [n for n, i in zip(names, ids) if i < 0]
    if missing:
        raise KeyError(f"model has no {obj.name} named {missing}")
    return ids


def _robot_of(mjm: mujoco.MjModel, robot: Robot | None) -> Robot:
    if robot is not None:
        return robot
    return Robot(dof=12 if mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_JOINT, "FR_hip_joint") >= 0 else 8)


def joint_ids(mjm: mujoco.MjModel, robot: Robot | None = None) -> np.ndarray:
    """(nj,) joint ids of the actuated joints, in the project's order."""
    return _ids(mjm, mujoco.mjtObj.mjOBJ_JOINT, joint_names(_robot_of(mjm, robot)))


def joint_qpos_adr(mjm: mujoco.MjModel, robot: Robot | None = None) -> np.ndarray:
    """(nj,) qpos addresses of the actuated joints."""
    return mjm.jnt_qposadr[joint_ids(mjm, robot)].astype(np.int32)


def joint_dof_adr(mjm: mujoco.MjModel, robot: Robot | None = None) -> np.ndarray:
    """(nj,) qvel (dof) addresses of the actuated joints."""
    return mjm.jnt_dofadr[joint_ids(mjm, robot)].astype(np.int32)


def actuator_ids(mjm: mujoco.MjModel, robot: Robot | None = None) -> np.ndarray:
    """(nj,) actuator ids, one per actuated joint, same order (``FR_thigh`` drives ``FR_thigh_joint``)."""
    r = _robot_of(mjm, robot)
    return _ids(mjm, mujoco.mjtObj.mjOBJ_ACTUATOR, [n.removesuffix("_joint") for n in joint_names(r)])


def foot_geom_ids(mjm: mujoco.MjModel) -> np.ndarray:
    """(4,) foot sphere geom ids [FR, FL, RR, RL] (geoms named ``FR_foot``...)."""
    return _ids(mjm, mujoco.mjtObj.mjOBJ_GEOM, [f"{leg}_foot" for leg in LEGS])


def foot_body_ids(mjm: mujoco.MjModel) -> np.ndarray:
    """(4,) bodies that carry the feet (the calves; the foot is welded to its calf)."""
    return mjm.geom_bodyid[foot_geom_ids(mjm)].astype(np.int32)


def fall_geom_ids(mjm: mujoco.MjModel) -> np.ndarray:
    """Geoms whose floor contact ends the episode: trunk, hips and thighs (calves and feet may touch)."""
    names = ["trunk"] + [f"{leg}_{part}" for leg in LEGS for part in ("hip", "thigh")]
    return _ids(mjm, mujoco.mjtObj.mjOBJ_GEOM, names)


def floor_geom_id(mjm: mujoco.MjModel) -> int:
    return int(_ids(mjm, mujoco.mjtObj.mjOBJ_GEOM, ["floor"])[0])


def trunk_body_id(mjm: mujoco.MjModel) -> int:
    return int(_ids(mjm, mujoco.mjtObj.mjOBJ_BODY, ["trunk"])[0])


def nominal_foot_height(robot: Robot) -> np.ndarray:
    """(4,) foot-centre heights of the nominal pose, legs [FR, FL, RR, RL] (the hip joints lie at the
    trunk origin's height; a hip angle tilts the lateral thigh offset and the leg plane)."""
    n = robot.nominal
    drop = THIGH_LENGTH * math.cos(n.thigh) + CALF_LENGTH * math.cos(n.thigh + n.calf)
    return np.array(
        [robot.base_height + _side(leg) * THIGH_OFFSET_Y * math.sin(n.hip) - drop * math.cos(n.hip) for leg in LEGS]
    )
