"""LaikagoWorld: N MuJoCo Warp worlds of Laikago, the robot state the gait kernels read, on device.

Everything MuJoCo-Warp-specific lives here. The controller kernels (``hgait_warp/gait``) only read the
state buffers below and write ``targets``. Every buffer is a Warp array with the batch dimension
first, allocated once and never rebound (CUDA graphs hold raw pointers), and is also exposed as a
zero-copy torch tensor under ``world.torch``.

The hot-loop methods ``simulate``, ``update_state`` and ``reset_worlds`` are pure Warp launches and
MuJoCo Warp calls: no host syncs, no NumPy, no Python branching on device values. On CUDA a caller
captures them in one graph (``device.capture_launches``); on the CPU it calls them directly.

State semantics (see ``docs/equations.md``):
- ``update_state`` reports the state *after* the last physics step: MuJoCo leaves body poses and
  velocities of the pre-integration state in ``d`` after ``step``, so it re-runs the (cheap)
  kinematics / com_pos / com_vel of MuJoCo Warp on the new ``qpos, qvel`` first.
- ``foot_contact`` and ``fell`` come from MuJoCo Warp's contact list of the last physics step (like
  ``mujoco.MjData.contact`` after ``mj_step``).
- ``tau`` is the PD torque applied at the last physics step; ``energy`` is
  ``sum |tau . qd| * sim_dt`` over the physics steps of the last ``simulate`` call.
- A world flagged ``diverged`` has its non-finite state replaced by 0 in these buffers, so the
  kernels downstream stay finite; it must be reset. A world that needed more constraint rows than
  ``njmax`` (MuJoCo Warp dropped some: its step was wrong) is flagged ``diverged`` too: with the
  default sizes only a world in an absurd state (a diverging one) needs that many. When the contact
  pool (``nconmax`` per world, shared) overflows, contacts of unknown worlds were dropped: every
  world is flagged. ``check_overflow`` stops only where the sizes cannot hold the robot standing.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

from gaitspec.models import GaitSpec
from hgait_warp.sim import robot as laikago
from hgait_warp.sim.device import replayed
from hgait_warp.sim.randomization import DomainRandomization

NUM_FEET = wp.constant(4)

# geom roles in the contact kernel
ROLE_NONE = wp.constant(-1)
ROLE_FALL = wp.constant(4)  # 0..3 are the feet [FR, FL, RR, RL]

# divergence bounds: far beyond anything a walking Laikago reaches
QVEL_LIMIT = wp.constant(1.0e3)  # rad/s or m/s
BASE_XY_LIMIT = wp.constant(1.0e3)  # m
BASE_Z_MIN = wp.constant(-1.0)  # m
BASE_Z_MAX = wp.constant(20.0)  # m

# MuJoCo Warp overflow bits that mean dropped contacts or constraints (a wrong simulation). The
# solver's ITERATIONS / LS_ITERATIONS bits only say the few iterations we allow were all used.
_OVERFLOW = mjw.OverflowType
_BAD_OVERFLOW = wp.constant(
    int(_OVERFLOW.NEFC | _OVERFLOW.NJMAX_NNZ | _OVERFLOW.BROADPHASE | _OVERFLOW.NARROWPHASE | _OVERFLOW.CCD)
)

# slots of the overflow statistics buffer
_STAT_NEFC = wp.constant(0)
_STAT_NACON = wp.constant(1)
_STAT_NCOLLISION = wp.constant(2)
_STAT_BITS = wp.constant(3)
_STAT_NEFC_WORLDS = wp.constant(4)  # world-steps whose constraint rows overflowed njmax (reset as diverged)
_STAT_POOL_STEPS = wp.constant(5)  # steps whose contact pool overflowed (every world reset as diverged)
_NEFC_BIT = wp.constant(int(_OVERFLOW.NEFC))
_POOL_BITS = wp.constant(int(_OVERFLOW.NARROWPHASE | _OVERFLOW.BROADPHASE))


class SimulationOverflowError(RuntimeError):
    """MuJoCo Warp dropped contacts or constraint rows: a buffer size is too small."""


# --------------------------------------------------------------------------- kernels
@wp.func
def _finite_or_zero(x: float) -> float:
    if wp.isfinite(x):
        return x
    return 0.0


@wp.kernel
def joint_pd_torque(
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    targets: wp.array2d(dtype=float),
    qpos_adr: wp.array(dtype=int),
    dof_adr: wp.array(dtype=int),
    torque_limit: wp.array(dtype=float),
    kp: float,
    kd: float,
    kp_scale: wp.array(dtype=float),
    kd_scale: wp.array(dtype=float),
    strength: wp.array(dtype=float),
    latency: wp.array(dtype=int),
    sim_dt: float,
    first_substep: int,
    ring: wp.array3d(dtype=float),
    ring_head: wp.array(dtype=int),
    ctrl: wp.array2d(dtype=float),
    tau: wp.array2d(dtype=float),
    energy: wp.array(dtype=float),
    contacts_stale: wp.array(dtype=int),
):
    """tau = clip(s (kp' (target - q) - kd' qd), +-s limit) into ctrl (gear-1 motors, same order), and
    energy += sum |tau qd| dt; the first physics step of a control step restarts the energy sum.

    Per world (randomization, all 1 / 0 when off): kp' = kp kp_scale, kd' = kd kd_scale, motor strength
    s, and the target is the one of ``latency`` physics steps ago, from the world's ring of the last
    targets (written here each physics step)."""
    w = wp.tid()
    e = float(0.0)
    slots = ring.shape[1]
    head = ring_head[w]
    late = (head - latency[w] + slots) % slots
    kp_w = kp * kp_scale[w]
    kd_w = kd * kd_scale[w]
    s = strength[w]
    for j in range(targets.shape[1]):
        q = qpos[w, qpos_adr[j]]
        qd = qvel[w, dof_adr[j]]
        lim = s * torque_limit[j]
        ring[w, head, j] = targets[w, j]
        t = wp.clamp(s * (kp_w * (ring[w, late, j] - q) - kd_w * qd), -lim, lim)
        t = _finite_or_zero(t)  # a NaN world (or NaN target) applies no torque instead of NaN
        ctrl[w, j] = t
        tau[w, j] = t
        e += wp.abs(t * _finite_or_zero(qd))
    ring_head[w] = (head + 1) % slots
    if first_substep != 0:
        energy[w] = e * sim_dt
        contacts_stale[w] = 0  # this step's collision pass lists the world's contacts again
    else:
        energy[w] = energy[w] + e * sim_dt


@wp.kernel
def robot_state(
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    geom_xpos: wp.array2d(dtype=wp.vec3),
    cvel: wp.array2d(dtype=wp.spatial_vector),
    subtree_com: wp.array2d(dtype=wp.vec3),
    qpos_adr: wp.array(dtype=int),
    dof_adr: wp.array(dtype=int),
    foot_geom: wp.array(dtype=int),
    foot_body: wp.array(dtype=int),
    root_body: int,
    # out
    base_pos: wp.array2d(dtype=float),
    base_height: wp.array(dtype=float),
    up_b: wp.array2d(dtype=float),
    lin_vel_w: wp.array2d(dtype=float),
    ang_vel_w: wp.array2d(dtype=float),
    lin_vel_b: wp.array2d(dtype=float),
    ang_vel_b: wp.array2d(dtype=float),
    q: wp.array2d(dtype=float),
    qd: wp.array2d(dtype=float),
    foot_pos: wp.array3d(dtype=float),
    foot_vel: wp.array3d(dtype=float),
    foot_contact: wp.array2d(dtype=int),
    fell: wp.array(dtype=int),
    diverged: wp.array(dtype=int),
):
    """Base, joint and foot state of world w from qpos/qvel and the refreshed kinematics.

    Also clears the contact flags, which ``contact_flags`` sets next from the contact list."""
    w = wp.tid()

    # divergence: any non-finite or absurd coordinate
    bad = int(0)
    for i in range(qpos.shape[1]):
        if not wp.isfinite(qpos[w, i]):
            bad = 1
    for i in range(qvel.shape[1]):
        v = qvel[w, i]
        if not wp.isfinite(v):
            bad = 1
        elif wp.abs(v) > QVEL_LIMIT:
            bad = 1
    p = wp.vec3(qpos[w, 0], qpos[w, 1], qpos[w, 2])
    if wp.abs(p[0]) > BASE_XY_LIMIT or wp.abs(p[1]) > BASE_XY_LIMIT:
        bad = 1
    if p[2] < BASE_Z_MIN or p[2] > BASE_Z_MAX:
        bad = 1
    diverged[w] = bad

    # free joint: qpos = (pos, quat wxyz), qvel = (linear world-frame, angular body-frame)
    rot = wp.quat(qpos[w, 4], qpos[w, 5], qpos[w, 6], qpos[w, 3])  # Warp quats are xyzw
    v_w = wp.vec3(qvel[w, 0], qvel[w, 1], qvel[w, 2])
    om_b = wp.vec3(qvel[w, 3], qvel[w, 4], qvel[w, 5])
    up = wp.quat_rotate_inv(rot, wp.vec3(0.0, 0.0, 1.0))  # R^T e_z: gravity direction in the body
    v_b = wp.quat_rotate_inv(rot, v_w)
    om_w = wp.quat_rotate(rot, om_b)
    for c in range(3):
        base_pos[w, c] = _finite_or_zero(p[c])
        up_b[w, c] = _finite_or_zero(up[c])
        lin_vel_w[w, c] = _finite_or_zero(v_w[c])
        ang_vel_w[w, c] = _finite_or_zero(om_w[c])
        lin_vel_b[w, c] = _finite_or_zero(v_b[c])
        ang_vel_b[w, c] = _finite_or_zero(om_b[c])
    base_height[w] = _finite_or_zero(p[2])

    for j in range(q.shape[1]):
        q[w, j] = _finite_or_zero(qpos[w, qpos_adr[j]])
        qd[w, j] = _finite_or_zero(qvel[w, dof_adr[j]])

    # feet: centre of the sphere; its velocity from the calf's spatial velocity (MuJoCo's cvel is
    # (angular, linear) at the subtree COM of the root body, in world orientation)
    com = subtree_com[w, root_body]
    for f in range(NUM_FEET):
        x = geom_xpos[w, foot_geom[f]]
        s = cvel[w, foot_body[f]]
        vf = wp.spatial_bottom(s) + wp.cross(wp.spatial_top(s), x - com)
        for c in range(3):
            foot_pos[w, f, c] = _finite_or_zero(x[c])
            foot_vel[w, f, c] = _finite_or_zero(vf[c])
        foot_contact[w, f] = 0
    fell[w] = 0


@wp.kernel
def contact_flags(
    nacon: wp.array(dtype=int),
    contact_geom: wp.array(dtype=wp.vec2i),
    contact_worldid: wp.array(dtype=int),
    contact_type: wp.array(dtype=int),
    geom_role: wp.array(dtype=int),
    contacts_stale: wp.array(dtype=int),
    foot_contact: wp.array2d(dtype=int),
    fell: wp.array(dtype=int),
):
    """Per contact of the list: flag the touching foot, or a fall when a trunk/hip/thigh geom is in it.
    Only robot-vs-floor contacts exist (contype/conaffinity), so each names one robot geom."""
    c = wp.tid()
    if c >= wp.min(nacon[0], contact_geom.shape[0]):
        return
    if (contact_type[c] & 1) == 0:  # ContactType.CONSTRAINT
        return
    w = contact_worldid[c]
    if contacts_stale[w] != 0:  # reset since the last step: these contacts are of the old state
        return
    g = contact_geom[c]
    for side in range(2):
        if g[side] >= 0:
            role = geom_role[g[side]]
            if role == ROLE_FALL:
                fell[w] = 1  # every writer stores 1: the race is benign
            elif role >= 0:
                foot_contact[w, role] = 1


@wp.kernel
def record_overflow(
    nefc: wp.array(dtype=int),
    nacon: wp.array(dtype=int),
    ncollision: wp.array(dtype=int),
    overflow: wp.array(dtype=int),
    stats: wp.array(dtype=int),
    diverged: wp.array(dtype=int),
):
    """Keep the largest sizes seen and the overflow bits, which a reset would otherwise lose. A world
    whose constraint rows overflowed, and every world when the contact pool did, is flagged diverged
    (reset, counted) and the bit cleared, so that the next overflow is seen again."""
    w = wp.tid()
    if nefc[w] > stats[_STAT_NEFC]:  # plain read first: few atomics on the one shared slot
        wp.atomic_max(stats, _STAT_NEFC, nefc[w])
    bits = overflow[w]
    if (bits & _NEFC_BIT) != 0:
        diverged[w] = 1
        overflow[w] = bits & ~_NEFC_BIT
        wp.atomic_add(stats, _STAT_NEFC_WORLDS, 1)
    if (bits & _POOL_BITS) != 0:  # MuJoCo Warp sets these in every world
        diverged[w] = 1
        overflow[w] = overflow[w] & ~_POOL_BITS
        if w == 0:
            wp.atomic_add(stats, _STAT_POOL_STEPS, 1)
    if (bits & _BAD_OVERFLOW) != 0:
        wp.atomic_or(stats, _STAT_BITS, bits & _BAD_OVERFLOW)
    if w == 0:
        wp.atomic_max(stats, _STAT_NACON, nacon[0])
        wp.atomic_max(stats, _STAT_NCOLLISION, ncollision[0])


@wp.kernel
def reset_physics_state(
    mask: wp.array(dtype=int),
    qpos0: wp.array(dtype=float),
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    qacc: wp.array2d(dtype=float),
    qacc_warmstart: wp.array2d(dtype=float),
    qfrc_applied: wp.array2d(dtype=float),
    ctrl: wp.array2d(dtype=float),
    act: wp.array2d(dtype=float),
    act_dot: wp.array2d(dtype=float),
    xfrc_applied: wp.array2d(dtype=wp.spatial_vector),
    sim_time: wp.array(dtype=float),
    contacts_stale: wp.array(dtype=int),
):
    """MuJoCo state of a masked world back to qpos0 at rest: every per-world array that the next
    ``mjw.step`` reads before writing it (so a NaN cannot survive the reset)."""
    w = wp.tid()
    if mask[w] == 0:
        return
    for i in range(qpos.shape[1]):
        qpos[w, i] = qpos0[i]
    for i in range(qvel.shape[1]):
        qvel[w, i] = 0.0
        qacc[w, i] = 0.0
        qacc_warmstart[w, i] = 0.0
        qfrc_applied[w, i] = 0.0
    for i in range(ctrl.shape[1]):
        ctrl[w, i] = 0.0
    for i in range(act.shape[1]):
        act[w, i] = 0.0
        act_dot[w, i] = 0.0
    for b in range(xfrc_applied.shape[1]):
        xfrc_applied[w, b] = wp.spatial_vector(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    sim_time[w] = 0.0
    contacts_stale[w] = 1


@wp.kernel
def reset_robot_state(
    mask: wp.array(dtype=int),
    q0: wp.array(dtype=float),
    nominal_vec: wp.array2d(dtype=float),
    nominal_feet: wp.array3d(dtype=float),
    targets: wp.array2d(dtype=float),
    tau: wp.array2d(dtype=float),
    energy: wp.array(dtype=float),
    base_pos: wp.array2d(dtype=float),
    base_height: wp.array(dtype=float),
    up_b: wp.array2d(dtype=float),
    lin_vel_w: wp.array2d(dtype=float),
    ang_vel_w: wp.array2d(dtype=float),
    lin_vel_b: wp.array2d(dtype=float),
    ang_vel_b: wp.array2d(dtype=float),
    q: wp.array2d(dtype=float),
    qd: wp.array2d(dtype=float),
    foot_pos: wp.array3d(dtype=float),
    foot_vel: wp.array3d(dtype=float),
    foot_contact: wp.array2d(dtype=int),
    fell: wp.array(dtype=int),
    diverged: wp.array(dtype=int),
):
    """Robot-state buffers of a masked world to the nominal state (what ``update_state`` computes at
    qpos0, recorded once at construction), targets to the nominal pose, no torque, no contact."""
    w = wp.tid()
    if mask[w] == 0:
        return
    for c in range(3):
        base_pos[w, c] = nominal_vec[0, c]
        up_b[w, c] = nominal_vec[1, c]
        lin_vel_w[w, c] = 0.0
        ang_vel_w[w, c] = 0.0
        lin_vel_b[w, c] = 0.0
        ang_vel_b[w, c] = 0.0
    base_height[w] = nominal_vec[0, 2]
    for j in range(q0.shape[0]):
        targets[w, j] = q0[j]
        q[w, j] = q0[j]
        qd[w, j] = 0.0
        tau[w, j] = 0.0
    for f in range(NUM_FEET):
        for c in range(3):
            foot_pos[w, f, c] = nominal_feet[0, f, c]
            foot_vel[w, f, c] = 0.0
        foot_contact[w, f] = 0
    energy[w] = 0.0
    fell[w] = 0
    diverged[w] = 0


# --------------------------------------------------------------------------- sizes
# Contacts a world can have at most (primitive pairs with the plane): sphere 1, capsule 2, box 4 (MuJoCo
# Warp tests all 8 corners, but only one face's 4 can be under the floor unless the trunk sinks through it).
_MAX_CONTACTS_PER_GEOM = {
    int(mujoco.mjtGeom.mjGEOM_BOX): 4,
    int(mujoco.mjtGeom.mjGEOM_SPHERE): 1,
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): 2,
}


def max_contacts_per_world(mjm: mujoco.MjModel) -> int:
    """Upper bound on one world's contacts: every robot geom on the floor at once."""
    floor = laikago.floor_geom_id(mjm)
    return sum(_MAX_CONTACTS_PER_GEOM[int(t)] for g, t in enumerate(mjm.geom_type) if g != floor)


def rows_per_contact(mjm: mujoco.MjModel) -> int:
    condim = int(mjm.geom_condim.max())
    return max(1, 2 * (condim - 1)) if mjm.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL else condim


def standing_rows(mjm: mujoco.MjModel) -> int:
    """Constraint rows of the robot standing: its four foot contacts. A world that cannot hold these
    cannot walk at all, which no reset mends (check_overflow stops then)."""
    return NUM_FEET * rows_per_contact(mjm)


def default_sizes(mjm: mujoco.MjModel) -> tuple[int, int]:
    """(nconmax, njmax) for this model, small as works.

    nconmax is per world but pooled over all worlds (MuJoCo Warp allocates nworld * nconmax): a
    standing robot has 4 foot contacts (and 4 broadphase candidates), a world whose trunk touched is
    reset after that control step, so 16 on average is ample. njmax is a
    strict per-world limit, so it covers the worst single world: every geom on the floor (a robot
    lying down until its reset), each contact with its friction-cone rows, plus one limit row per
    joint; rounded to MuJoCo Warp's tile of 16 rows."""
    nconmax = 16
    rows = max_contacts_per_world(mjm) * rows_per_contact(mjm) + (mjm.njnt - 1)
    njmax = 16 * math.ceil(rows / 16)
    return nconmax, njmax


# --------------------------------------------------------------------------- the world
class LaikagoWorld:
    """N worlds of Laikago on MuJoCo Warp with joint PD at the physics rate and the robot state.

    Buffers (Warp arrays, float32 unless noted; also ``world.torch.<name>``, zero-copy):
      targets (N, nj)        joint targets the PD tracks (written by the controller kernels)
      base_pos (N, 3)        trunk origin, world frame
      base_height (N,)       trunk origin height
      up_b (N, 3)            world z axis in the body frame, R^T e_z ((0, 0, 1) when level)
      lin_vel_w, ang_vel_w (N, 3)   trunk linear / angular velocity, world frame
      lin_vel_b, ang_vel_b (N, 3)   the same in the trunk frame
      q, qd, tau (N, nj)     joint angles, velocities, PD torque of the last physics step
      foot_pos, foot_vel (N, 4, 3)  foot-sphere centre position and velocity, world frame
      foot_contact (N, 4) int32     foot sphere touches the floor
      fell (N,) int32        trunk, a hip or a thigh touches the floor
      diverged (N,) int32    non-finite or absurd state
      energy (N,)            sum |tau . qd| * sim_dt over the last simulate()
      qpos (N, nq), qvel (N, nv)    MuJoCo's own state (free joint first: pos, quat wxyz | lin world, ang body)
    Legs are [FR, FL, RR, RL]; joints leg by leg, (hip,) thigh, calf.
    """

    def __init__(
        self,
        spec: GaitSpec,
        num_envs: int,
        device: str = "cpu",
        seed: int = 0,
        *,
        nconmax: int | None = None,
        njmax: int | None = None,
        **solver_options,
    ):
        wp.init()
        self.spec = spec
        self.num_envs = int(num_envs)
        self.device = str(wp.get_device(device))
        self.seed = int(seed)
        self.decimation = spec.timing.decimation
        self.sim_dt = float(spec.timing.sim_dt)
        robot = spec.robot

        self.mjm = laikago.laikago_model(spec, **solver_options)
        mjm = self.mjm
        self.nj = len(laikago.joint_names(robot))
        if not np.array_equal(laikago.actuator_ids(mjm, robot), np.arange(self.nj)):
            raise AssertionError("actuators must be in joint order (the PD kernel writes ctrl[j] for joint j)")
        default_ncon, default_nj = default_sizes(mjm)
        # The arguments, else the spec's sim section, else sized from the model.
        nconmax = nconmax if nconmax is not None else spec.sim.nconmax
        njmax = njmax if njmax is not None else spec.sim.njmax
        self.nconmax = int(default_ncon if nconmax is None else nconmax)
        self.njmax = int(default_nj if njmax is None else njmax)
        self._standing_rows = standing_rows(mjm)

        n, nj = self.num_envs, self.nj
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(mjm)
            # Overflows are reported by check_overflow, not printed from every world every step.
            self.m.opt.warn_overflow = 0
            mjd = mujoco.MjData(mjm)  # at qpos0, no contacts yet
            self.d = mjw.put_data(mjm, mjd, nworld=n, nconmax=self.nconmax, njmax=self.njmax)
            self.naconmax = int(self.d.naconmax)

            ints = lambda x: wp.array(np.asarray(x, dtype=np.int32), dtype=int)  # noqa: E731
            floats = lambda x: wp.array(np.asarray(x, dtype=np.float32), dtype=float)  # noqa: E731
            self._qpos_adr = ints(laikago.joint_qpos_adr(mjm, robot))
            self._dof_adr = ints(laikago.joint_dof_adr(mjm, robot))
            self._foot_geom = ints(laikago.foot_geom_ids(mjm))
            self._foot_body = ints(laikago.foot_body_ids(mjm))
            self._root_body = laikago.trunk_body_id(mjm)
            self._torque_limit = floats(laikago.torque_limits(robot))
            self._q0 = floats(laikago.nominal_joint_pos(robot))
            self._qpos0 = floats(mjm.qpos0)
            role = np.full(mjm.ngeom, ROLE_NONE, dtype=np.int32)
            role[laikago.foot_geom_ids(mjm)] = np.arange(NUM_FEET)
            role[laikago.fall_geom_ids(mjm)] = ROLE_FALL
            self._geom_role = ints(role)
            self._kp, self._kd = float(robot.kp), float(robot.kd)
            self.domain = DomainRandomization(spec.randomization, self.m, mjm, laikago.trunk_body_id(mjm), self._q0,
                                              float(robot.friction), n, self.seed, self.device)  # fmt: skip

            f32 = lambda *shape: wp.zeros(shape, dtype=float)  # noqa: E731
            i32 = lambda *shape: wp.zeros(shape, dtype=int)  # noqa: E731
            self.targets = f32(n, nj)
            self.base_pos = f32(n, 3)
            self.base_height = f32(n)
            self.up_b = f32(n, 3)
            self.lin_vel_w = f32(n, 3)
            self.ang_vel_w = f32(n, 3)
            self.lin_vel_b = f32(n, 3)
            self.ang_vel_b = f32(n, 3)
            self.q = f32(n, nj)
            self.qd = f32(n, nj)
            self.tau = f32(n, nj)
            self.foot_pos = f32(n, NUM_FEET, 3)
            self.foot_vel = f32(n, NUM_FEET, 3)
            self.foot_contact = i32(n, NUM_FEET)
            self.fell = i32(n)
            self.diverged = i32(n)
            self.energy = f32(n)
            self.qpos = self.d.qpos
            self.qvel = self.d.qvel
            self._overflow_stats = i32(6)
            self._contacts_stale = i32(n)  # 1 from a reset until the world's next physics step
            self._nominal_vec = f32(2, 3)  # rows: base_pos, up_b of the nominal state
            self._nominal_feet = f32(1, NUM_FEET, 3)

            # The nominal state as update_state computes it at qpos0 (reset copies it: exact, cheap).
            self._refresh_kinematics()
            self._launch_robot_state()
            wp.copy(self._nominal_vec, self.base_pos, count=3)
            wp.copy(self._nominal_vec, self.up_b, dest_offset=3, count=3)
            wp.copy(self._nominal_feet, self.foot_pos, count=NUM_FEET * 3)
            self.reset_worlds(wp.ones(n, dtype=int))

        names = (
            "targets base_pos base_height up_b lin_vel_w ang_vel_w lin_vel_b ang_vel_b q qd tau "
            "foot_pos foot_vel foot_contact fell diverged energy qpos qvel"
        ).split()
        self.buffers = {name: getattr(self, name) for name in names}
        self.torch = SimpleNamespace(**{name: wp.to_torch(arr) for name, arr in self.buffers.items()})

    # ------------------------------------------------------------------ hot loop (capturable)
    def simulate(self) -> None:
        """One control step: ``decimation`` x (joint PD into ctrl + energy, ``mjw.step``)."""
        m, d, r = self.m, self.d, self.domain
        with wp.ScopedDevice(self.device):
            for i in range(self.decimation):
                wp.launch(
                    joint_pd_torque,
                    dim=self.num_envs,
                    inputs=[
                        d.qpos, d.qvel, self.targets, self._qpos_adr, self._dof_adr, self._torque_limit,
                        self._kp, self._kd, r.kp_scale, r.kd_scale, r.strength, r.latency, self.sim_dt, int(i == 0),
                    ],
                    outputs=[r.ring, r.ring_head, d.ctrl, self.tau, self.energy, self._contacts_stale],
                )  # fmt: skip
                mjw.step(m, d)

    def update_state(self) -> None:
        """Robot state, contact and termination flags of every world after the last physics step."""
        d = self.d
        with wp.ScopedDevice(self.device):
            self._refresh_kinematics()
            self._launch_robot_state()
            wp.launch(
                contact_flags,
                dim=self.naconmax,
                inputs=[
                    d.nacon, d.contact.geom, d.contact.worldid, d.contact.type, self._geom_role, self._contacts_stale,
                ],  # fmt: skip
                outputs=[self.foot_contact, self.fell],
            )
            wp.launch(
                record_overflow,
                dim=self.num_envs,
                inputs=[d.nefc, d.nacon, d.ncollision, d.overflow],
                outputs=[self._overflow_stats, self.diverged],
            )

    def reset_worlds(self, mask: wp.array) -> None:
        """Worlds with ``mask[w] != 0`` (int32, (N,)) go back to the nominal state, exactly; the other
        worlds are not touched. Their state buffers are set too: no update_state needed after it (one
        is harmless: a reset world reports no contact until its next physics step)."""
        d = self.d
        with wp.ScopedDevice(self.device):
            self.domain.reset(mask)
            wp.launch(
                reset_physics_state,
                dim=self.num_envs,
                inputs=[mask, self._qpos0],
                outputs=[
                    d.qpos, d.qvel, d.qacc, d.qacc_warmstart, d.qfrc_applied, d.ctrl, d.act, d.act_dot,
                    d.xfrc_applied, d.time, self._contacts_stale,
                ],
            )  # fmt: skip
            wp.launch(
                reset_robot_state,
                dim=self.num_envs,
                inputs=[mask, self._q0, self._nominal_vec, self._nominal_feet],
                outputs=[
                    self.targets, self.tau, self.energy, self.base_pos, self.base_height, self.up_b,
                    self.lin_vel_w, self.ang_vel_w, self.lin_vel_b, self.ang_vel_b, self.q, self.qd,
                    self.foot_pos, self.foot_vel, self.foot_contact, self.fell, self.diverged,
                ],
            )  # fmt: skip

    # ------------------------------------------------------------------ host side (not in the hot loop)
    def overflow_stats(self) -> dict[str, int]:
        """Largest sizes seen by update_state since the last check, and the worlds whose Newton solve
        used all ``opt.iterations`` (MuJoCo Warp's sticky per-world bit; a host sync)."""
        s = self._overflow_stats.numpy()
        iteration_limit = (self.d.overflow.numpy() & int(_OVERFLOW.ITERATIONS)) != 0
        return {
            "max_nefc": int(s[_STAT_NEFC]),
            "max_nacon": int(s[_STAT_NACON]),
            "max_ncollision": int(s[_STAT_NCOLLISION]),
            "overflow_bits": int(s[_STAT_BITS]),
            "worlds_over_njmax": int(s[_STAT_NEFC_WORLDS]),  # world-steps, each reset as diverged
            "contact_pool_overflows": int(s[_STAT_POOL_STEPS]),  # steps, each resetting every world
            "worlds_at_solver_iteration_limit": int(iteration_limit.sum()),
            "njmax": self.njmax,
            "nconmax": self.nconmax,
            "naconmax": self.naconmax,
        }

    def check_overflow(self) -> None:
        """Raise SimulationOverflowError if MuJoCo Warp dropped contacts or constraint rows since the last
        call (seen by update_state) where the sizes cannot hold even the robot standing: no reset mends
        that. Within sizes that can, the worlds it happened to were reset and counted as diverged
        (update_state). Host sync: call once per training iteration."""
        with wp.ScopedDevice(self.device):
            s = self.overflow_stats()
            self._overflow_stats.zero_()
            self.d.overflow.zero_()
        bits, n = s["overflow_bits"], self.num_envs
        problems = []
        pool_overflow = bits & (_OVERFLOW.NARROWPHASE | _OVERFLOW.BROADPHASE) or s["max_nacon"] > self.naconmax
        if pool_overflow and self.nconmax < NUM_FEET:  # the pool cannot hold every robot standing
            need = max(s["max_nacon"], s["max_ncollision"])
            per_world = max(self.nconmax + 1, math.ceil(need / n))
            problems.append(
                f"contact buffer overflow: {need} contacts or broadphase pairs in one physics step "
                f"over {n} worlds exceed naconmax = nconmax * num_envs = {self.nconmax} * {n} = {self.naconmax}; "
                f"set sim.nconmax: {2 * per_world} in the spec (--set sim.nconmax={2 * per_world}; per world, pooled)"
            )
        if (bits & _OVERFLOW.NEFC or s["max_nefc"] > self.njmax) and self.njmax < self._standing_rows:
            need = max(s["max_nefc"], self._standing_rows)
            problems.append(
                f"constraint buffer overflow: a world needed {need} constraint rows, more than "
                f"njmax = {self.njmax} (a strict per-world limit), and the robot standing needs "
                f"{self._standing_rows}; set sim.njmax: {16 * math.ceil(need / 16)} in the spec "
                f"(--set sim.njmax={16 * math.ceil(need / 16)})"
            )
        if bits & _OVERFLOW.NJMAX_NNZ:
            problems.append("constraint Jacobian overflow (njmax_nnz): raise njmax")
        if bits & _OVERFLOW.CCD:
            problems.append("CCD contact overflow: raise nconmax")
        if problems:
            raise SimulationOverflowError(
                "MuJoCo Warp dropped contacts or constraints, so the simulation was wrong: " + "; ".join(problems)
            )

    # ------------------------------------------------------------------ internals
    def _refresh_kinematics(self) -> None:
        # Poses, subtree COMs and spatial velocities of the current qpos/qvel (step leaves those of
        # the pre-integration state); the next step recomputes them anyway, so this changes nothing.
        mjw.kinematics(self.m, self.d)
        mjw.com_pos(self.m, self.d)
        mjw.com_vel(self.m, self.d)

    def _launch_robot_state(self) -> None:
        d = self.d
        wp.launch(
            robot_state,
            dim=self.num_envs,
            inputs=[
                d.qpos, d.qvel, d.geom_xpos, d.cvel, d.subtree_com, self._qpos_adr, self._dof_adr,
                self._foot_geom, self._foot_body, self._root_body,
            ],
            outputs=[
                self.base_pos, self.base_height, self.up_b, self.lin_vel_w, self.ang_vel_w, self.lin_vel_b,
                self.ang_vel_b, self.q, self.qd, self.foot_pos, self.foot_vel, self.foot_contact, self.fell,
                self.diverged,
            ],
        )  # fmt: skip


# --------------------------------------------------------------------------- throughput
BENCH_CHUNK_SECONDS = 0.1  # simulated time between the (untimed) resets of a benchmark


def _timed(fn, calls: int, calls_per_chunk: int, reset, device: str) -> float:
    """Seconds spent in ``calls`` calls of ``fn``, in chunks of ``calls_per_chunk`` that each start
    from ``reset()`` (untimed), so every chunk measures the same standing, feet-only contact load.
    On CUDA ``fn`` is captured once as a CUDA graph (after a warm-up call that loads every module)
    and replayed; on the CPU it is called directly."""
    dev = wp.get_device(device)
    with wp.ScopedDevice(dev):
        run = replayed(fn, device)
        run()
        elapsed, done = 0.0, 0
        while done < calls:
            k = min(calls_per_chunk, calls - done)
            reset()
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            for _ in range(k):
                run()
            wp.synchronize_device(dev)
            elapsed += time.perf_counter() - t0
            done += k
        return elapsed


def physics_ceiling(spec: GaitSpec, num_envs: int, device: str = "cpu", steps: int = 200, **world_options) -> float:
    """Physics steps per second (summed over worlds) of bare ``mjw.step`` (graph-captured on CUDA)
    on the Laikago world: no PD kernel (ctrl stays 0), no state kernels. Every 0.1 s of simulated
    time the worlds go back to the nominal pose (untimed), so the load is that of a standing robot."""
    world = LaikagoWorld(spec, num_envs, device=device, **world_options)
    all_worlds = wp.ones(num_envs, dtype=int, device=world.device)
    chunk = max(1, round(BENCH_CHUNK_SECONDS / world.sim_dt))
    elapsed = _timed(lambda: mjw.step(world.m, world.d), steps, chunk, lambda: world.reset_worlds(all_worlds), world.device)
    return num_envs * steps / elapsed


def world_step_rate(spec: GaitSpec, num_envs: int, device: str = "cpu", steps: int = 200, **world_options) -> float:
    """Physics steps per second (summed over worlds) of the full control step, ``simulate()`` (PD +
    decimation x step) then ``update_state()``, holding the nominal targets; reset as in
    ``physics_ceiling``. ``steps`` physics steps are rounded to whole control steps."""
    world = LaikagoWorld(spec, num_envs, device=device, **world_options)
    all_worlds = wp.ones(num_envs, dtype=int, device=world.device)

    def control_step():
        world.simulate()
        world.update_state()

    calls = max(1, steps // world.decimation)
    chunk = max(1, round(BENCH_CHUNK_SECONDS / (world.sim_dt * world.decimation)))
    elapsed = _timed(control_step, calls, chunk, lambda: world.reset_worlds(all_worlds), world.device)
    world.check_overflow()
    return num_envs * calls * world.decimation / elapsed
