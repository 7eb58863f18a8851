"""One Laikago in plain MuJoCo (the ``mujoco`` package's C engine, CPU), stepped as our MuJoCo Warp
world steps it: the same MJCF (``robot.laikago_model``), the joint PD at the physics rate with the
spec's gains and torque limits, ``decimation`` physics steps per control step, and the policies'
robot observation. ``robot_obs`` is the piece a user's own MuJoCo loop needs::

    model = laikago_model(spec); data = mujoco.MjData(model)
    obs = robot_obs(model, data)          # (26,) or (34,) float32, the order of observations.py
    targets, state = controller.step(torch.from_numpy(obs)[None], command, state)
    pd_control_step(model, data, targets[0].numpy(), spec)

Nothing here imports Warp or torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from gaitspec.models import GaitSpec, Robot
from hgait_warp.sim import robot as laikago


def _free_joint_adr(model: mujoco.MjModel) -> tuple[int, int]:
    """(qpos, qvel) address of the trunk's free joint."""
    jnt = int(model.body_jntadr[laikago.trunk_body_id(model)])
    return int(model.jnt_qposadr[jnt]), int(model.jnt_dofadr[jnt])


def robot_obs(model: mujoco.MjModel, data: mujoco.MjData, robot: Robot | None = None) -> np.ndarray:
    """The policies' robot observation of one Laikago, float32, (1 + 3 + nj + 3 + 3 + nj,):
    base height, world z axis in the trunk frame, joint angles, trunk-frame linear velocity,
    trunk-frame angular velocity, joint velocities (``hgait_warp/gait/observations.py``; joints in
    the project's order, legs [FR, FL, RR, RL]). Read from ``qpos``/``qvel`` only, so it is exact
    after ``mj_step`` without a forward pass. ``controller.step`` adds the CPG part itself."""
    p, v = _free_joint_adr(model)
    qpos, qvel = data.qpos, data.qvel
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, qpos[p + 3 : p + 7])  # MuJoCo quaternions are (w, x, y, z)
    rot_t = rot.reshape(3, 3).T
    up = rot_t @ np.array([0.0, 0.0, 1.0])
    lin_b = rot_t @ qvel[v : v + 3]  # a free joint's linear velocity is in the world frame
    ang_b = qvel[v + 3 : v + 6]  # ... and its angular velocity in the body frame
    qa = laikago.joint_qpos_adr(model, robot)
    da = laikago.joint_dof_adr(model, robot)
    parts = ([qpos[p + 2]], up, qpos[qa], lin_b, ang_b, qvel[da])
    return np.concatenate([np.asarray(x, dtype=np.float64) for x in parts]).astype(np.float32)


def pd_torque(
    q: np.ndarray, qd: np.ndarray, targets: np.ndarray, kp: float, kd: float, limit: np.ndarray
) -> np.ndarray:
    """tau = clip(kp (target - q) - kd qd, +-limit): the joint PD of ``sim.joint_pd_torque``."""
    return np.clip(kp * (np.asarray(targets, float) - q) - kd * qd, -limit, limit)


@dataclass
class ControlStep:
    """What one control step did: mechanical energy sum |tau . qd| dt over its physics steps (J), in
    total and per joint, the positive part of it per joint (work done on the legs; the rest, energy −
    positive, is the work the joints absorbed), what the PD's damping term dissipates per joint (kd q̇² dt: a
    joint that only damps a motion absorbs this much), and whether a trunk, hip or thigh touched the floor at its
    last physics step (the eval's fall)."""

    energy: float
    fell: bool
    joint_energy: np.ndarray
    joint_positive_energy: np.ndarray
    joint_damping_energy: np.ndarray
    substep_contact: np.ndarray | None = None  # (decimation, 4): foot_contact after each physics step, if asked


class MujocoLaikago:
    """One Laikago on MuJoCo's C engine with our PD and decimation; perturbations change the model.

    ``friction`` replaces the sliding friction of every geom (the floor's and the robot's: MuJoCo
    takes the larger of a pair); ``mass_scale`` scales the trunk's mass and inertia."""

    def __init__(self, spec: GaitSpec, *, friction: float | None = None, mass_scale: float = 1.0):
        self.spec = spec
        robot = spec.robot
        self.model = laikago.laikago_model(spec)
        m = self.model
        if friction is not None:
            m.geom_friction[:, 0] = float(friction)
        trunk = laikago.trunk_body_id(m)
        m.body_mass[trunk] *= float(mass_scale)
        m.body_inertia[trunk] *= float(mass_scale)
        self.data = mujoco.MjData(m)
        self.decimation = spec.timing.decimation
        self.sim_dt = float(spec.timing.sim_dt)
        self.control_dt = float(spec.timing.control_dt)
        self.kp, self.kd = float(robot.kp), float(robot.kd)
        self.limit = laikago.torque_limits(robot)
        self._qadr = laikago.joint_qpos_adr(m, robot)
        self._dadr = laikago.joint_dof_adr(m, robot)
        self._act = laikago.actuator_ids(m, robot)
        self._fall_geoms = set(laikago.fall_geom_ids(m).tolist())
        self._foot_geoms = laikago.foot_geom_ids(m)
        self._free_qpos, self._free_dof = _free_joint_adr(m)
        self.mass = float(m.body_mass.sum())
        self.tau = np.zeros(len(self._qadr))
        self.reset()

    def reset(self) -> None:
        """Back to the nominal standing pose at rest (qpos0), as the MuJoCo Warp world resets."""
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self.tau[:] = 0.0

    def observe(self) -> np.ndarray:
        return robot_obs(self.model, self.data, self.spec.robot)

    def step(self, targets: np.ndarray, substep_contact_height: float | None = None) -> ControlStep:
        """One control step: ``decimation`` x (PD torque into ctrl, ``mj_step``) holding ``targets``.
        With ``substep_contact_height`` also the foot contacts after every physics step (the contact list
        and the poses mj_step leaves are both of its pre-integration state, so they agree)."""
        m, d = self.model, self.data
        contacts: list[np.ndarray] = []
        after_step = (
            None
            if substep_contact_height is None
            else lambda: contacts.append(self.foot_contact(substep_contact_height))
        )
        energy, self.tau[:], joint_energy, positive, damping = _pd_steps(
            m, d, targets, self.kp, self.kd, self.limit, self._qadr, self._dadr, self._act, self.decimation, after_step
        )
        # mj_step leaves the poses of the pre-integration state; the feet's height is read after it
        mujoco.mj_kinematics(m, d)
        return ControlStep(
            energy=energy,
            fell=self._touches(self._fall_geoms),
            joint_energy=joint_energy,
            joint_positive_energy=positive,
            joint_damping_energy=damping,
            substep_contact=np.array(contacts) if contacts else None,
        )

    def _touches(self, geoms: set[int]) -> bool:
        c = self.data.contact
        n = self.data.ncon
        return bool(n) and any(int(g) in geoms for g in np.concatenate([c.geom1[:n], c.geom2[:n]]))

    def foot_contact(self, contact_height: float) -> np.ndarray:
        """(4,) bool, legs [FR, FL, RR, RL]: the foot sphere is in the contact list and its centre is
        below ``contact_height`` (the eval's contact measure)."""
        d = self.data
        n = d.ncon
        listed = set(np.concatenate([d.contact.geom1[:n], d.contact.geom2[:n]]).tolist())
        low = self.foot_heights() < contact_height
        return np.array([int(g) in listed for g in self._foot_geoms]) & low

    def foot_heights(self) -> np.ndarray:
        """(4,) height of each foot sphere's centre above the floor, m, legs [FR, FL, RR, RL] (c6 and the contact
        measure read the same point)."""
        return self.data.geom_xpos[self._foot_geoms, 2].copy()

    @property
    def joint_velocity(self) -> np.ndarray:
        """(nj,) the joints' velocities, rad/s, in the project's order."""
        return self.data.qvel[self._dadr].copy()

    @property
    def forward_velocity(self) -> float:
        return float(self.data.qvel[self._free_dof])

    def kick(self, velocity: np.ndarray) -> None:
        """A velocity change (m/s, world frame) of the trunk's free joint, as the MuJoCo Warp pushes add."""
        self.data.qvel[self._free_dof : self._free_dof + 3] += np.asarray(velocity, float)


def pd_control_step(model: mujoco.MjModel, data: mujoco.MjData, targets: np.ndarray, spec: GaitSpec) -> float:
    """One control step of our loop on a user's own ``model``/``data`` (our Laikago joint names):
    ``spec.timing.decimation`` physics steps of the spec's joint PD toward ``targets``. Returns the
    mechanical energy of the step, J."""
    robot = spec.robot
    qa, da = laikago.joint_qpos_adr(model, robot), laikago.joint_dof_adr(model, robot)
    act = laikago.actuator_ids(model, robot)
    energy, *_ = _pd_steps(
        model, data, targets, robot.kp, robot.kd, laikago.torque_limits(robot), qa, da, act, spec.timing.decimation
    )
    return energy


def _pd_steps(
    model, data, targets, kp, kd, limit, qa, da, act, decimation, after_step=None
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``decimation`` x (PD torque into ctrl, ``mj_step``, then ``after_step()`` if given); the energy sum
    |tau . qd| dt, the last tau, the energy per joint, its positive part (tau . qd > 0) and the damping term's
    kd qd² dt per joint."""
    energy, tau, per_joint, positive = 0.0, np.zeros(len(qa)), np.zeros(len(qa)), np.zeros(len(qa))
    damping = np.zeros(len(qa))
    for _ in range(decimation):
        q, qd = data.qpos[qa], data.qvel[da]
        tau = pd_torque(q, qd, targets, kp, kd, limit)
        data.ctrl[act] = tau
        work = tau * qd
        power = np.abs(work)
        energy += float(power.sum()) * model.opt.timestep
        per_joint += power * model.opt.timestep
        positive += np.maximum(work, 0.0) * model.opt.timestep
        damping += kd * qd * qd * model.opt.timestep
        mujoco.mj_step(model, data)
        if after_step is not None:
            after_step()
    return energy, tau, per_joint, positive, damping
