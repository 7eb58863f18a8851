"""The Warp kernels of the batched world: joint PD, robot state, contact and fall flags, overflow
bookkeeping, and the per-world resets (``world.LaikagoWorld`` launches them).

As in MuJoCo Warp, a kernel's parameters are the model (constants: addresses, limits, gains), then
the per-world data it reads (``_in``), then the data it writes (``_out``, read first or not), in the
order of the launch's ``inputs=`` and ``outputs=``, each named after the buffer passed to it. The
robot state is one table (``robot_state_fields``) and one struct of its buffers (``RobotState``)."""

from __future__ import annotations

import mujoco_warp as mjw
import warp as wp

NUM_FEET = wp.constant(4)


def robot_state_fields(nj: int) -> dict[str, tuple[tuple[int, ...], type]]:
    """The robot state the gait kernels read: name -> (per-world shape, dtype), the one list of it
    (``RobotState``, the world's buffers and their order all come from here)."""
    vec, feet = (3,), (NUM_FEET, 3)
    return {
        "base_pos": (vec, float),
        "base_height": ((), float),
        "up_b": (vec, float),
        "lin_vel_w": (vec, float),
        "ang_vel_w": (vec, float),
        "lin_vel_b": (vec, float),
        "ang_vel_b": (vec, float),
        "q": ((nj,), float),
        "qd": ((nj,), float),
        "foot_pos": (feet, float),
        "foot_vel": (feet, float),
        "foot_contact": ((NUM_FEET,), int),
        "fell": ((), int),
        "diverged": ((), int),
    }


ROBOT_STATE = tuple(robot_state_fields(0))

# The robot-state buffers as one Warp struct of (N, ...) arrays, its fields built from the table: the
# state kernels take it whole, so the field list is written once (Warp needs typed parameters).
RobotState = wp.struct(
    type(
        "RobotState",
        (),
        {
            "__module__": __name__,
            "__annotations__": {
                name: wp.array(dtype=dtype, ndim=1 + len(shape))
                for name, (shape, dtype) in robot_state_fields(0).items()
            },
        },
    )
)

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
OVERFLOW = mjw.OverflowType
BAD_OVERFLOW = wp.constant(
    int(OVERFLOW.NEFC | OVERFLOW.NJMAX_NNZ | OVERFLOW.BROADPHASE | OVERFLOW.NARROWPHASE | OVERFLOW.CCD)
)

# slots of the overflow statistics buffer
STAT_NEFC = wp.constant(0)
STAT_NACON = wp.constant(1)
STAT_NCOLLISION = wp.constant(2)
STAT_BITS = wp.constant(3)
STAT_NEFC_WORLDS = wp.constant(4)  # world-steps whose constraint rows overflowed njmax (reset as diverged)
STAT_POOL_STEPS = wp.constant(5)  # steps whose contact pool overflowed (every world reset as diverged)
NEFC_BIT = wp.constant(int(OVERFLOW.NEFC))
POOL_BITS = wp.constant(int(OVERFLOW.NARROWPHASE | OVERFLOW.BROADPHASE))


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
    # Model:
    qpos_adr: wp.array(dtype=int),
    dof_adr: wp.array(dtype=int),
    torque_limit: wp.array(dtype=float),
    kp: float,
    kd: float,
    sim_dt: float,
    first_substep: int,
    # Data in:
    qpos_in: wp.array2d(dtype=float),
    qvel_in: wp.array2d(dtype=float),
    targets_in: wp.array2d(dtype=float),
    kp_scale_in: wp.array(dtype=float),
    kd_scale_in: wp.array(dtype=float),
    strength_in: wp.array(dtype=float),
    latency_in: wp.array(dtype=int),
    # Data out:
    ring_out: wp.array3d(dtype=float),
    ring_head_out: wp.array(dtype=int),
    ctrl_out: wp.array2d(dtype=float),
    tau_out: wp.array2d(dtype=float),
    energy_out: wp.array(dtype=float),
    contacts_stale_out: wp.array(dtype=int),
):
    """tau = clip(s (kp' (target - q) - kd' qd), +-s limit) into ctrl (gear-1 motors, same order), and
    energy += sum |tau qd| dt; the first physics step of a control step restarts the energy sum.

    Per world (randomization, all 1 / 0 when off): kp' = kp kp_scale, kd' = kd kd_scale, motor strength
    s, and the target is the one of ``latency`` physics steps ago, from the world's ring of the last
    targets (written here each physics step)."""
    w = wp.tid()
    e = float(0.0)
    slots = ring_out.shape[1]
    head = ring_head_out[w]
    late = (head - latency_in[w] + slots) % slots
    kp_w = kp * kp_scale_in[w]
    kd_w = kd * kd_scale_in[w]
    s = strength_in[w]
    for j in range(targets_in.shape[1]):
        q = qpos_in[w, qpos_adr[j]]
        qd = qvel_in[w, dof_adr[j]]
        lim = s * torque_limit[j]
        ring_out[w, head, j] = targets_in[w, j]
        t = wp.clamp(s * (kp_w * (ring_out[w, late, j] - q) - kd_w * qd), -lim, lim)
        t = _finite_or_zero(t)  # a NaN world (or NaN target) applies no torque instead of NaN
        ctrl_out[w, j] = t
        tau_out[w, j] = t
        e += wp.abs(t * _finite_or_zero(qd))
    ring_head_out[w] = (head + 1) % slots
    if first_substep != 0:
        energy_out[w] = e * sim_dt
        contacts_stale_out[w] = 0  # this step's collision pass lists the world's contacts again
    else:
        energy_out[w] = energy_out[w] + e * sim_dt


@wp.kernel
def robot_state(
    # Model:
    qpos_adr: wp.array(dtype=int),
    dof_adr: wp.array(dtype=int),
    foot_geom: wp.array(dtype=int),
    foot_body: wp.array(dtype=int),
    root_body: int,
    # Data in:
    qpos_in: wp.array2d(dtype=float),
    qvel_in: wp.array2d(dtype=float),
    geom_xpos_in: wp.array2d(dtype=wp.vec3),
    cvel_in: wp.array2d(dtype=wp.spatial_vector),
    subtree_com_in: wp.array2d(dtype=wp.vec3),
    # Data out:
    state_out: RobotState,
):
    """Base, joint and foot state of world w from qpos/qvel and the refreshed kinematics.

    Also clears the contact flags, which ``contact_flags`` sets next from the contact list."""
    w = wp.tid()

    # divergence: any non-finite or absurd coordinate
    bad = int(0)
    for i in range(qpos_in.shape[1]):
        if not wp.isfinite(qpos_in[w, i]):
            bad = 1
    for i in range(qvel_in.shape[1]):
        v = qvel_in[w, i]
        if not wp.isfinite(v):
            bad = 1
        elif wp.abs(v) > QVEL_LIMIT:
            bad = 1
    p = wp.vec3(qpos_in[w, 0], qpos_in[w, 1], qpos_in[w, 2])
    if wp.abs(p[0]) > BASE_XY_LIMIT or wp.abs(p[1]) > BASE_XY_LIMIT:
        bad = 1
    if p[2] < BASE_Z_MIN or p[2] > BASE_Z_MAX:
        bad = 1
    state_out.diverged[w] = bad

    # free joint: qpos = (pos, quat wxyz), qvel = (linear world-frame, angular body-frame)
    rot = wp.quat(qpos_in[w, 4], qpos_in[w, 5], qpos_in[w, 6], qpos_in[w, 3])  # Warp quats are xyzw
    v_w = wp.vec3(qvel_in[w, 0], qvel_in[w, 1], qvel_in[w, 2])
    om_b = wp.vec3(qvel_in[w, 3], qvel_in[w, 4], qvel_in[w, 5])
    up = wp.quat_rotate_inv(rot, wp.vec3(0.0, 0.0, 1.0))  # R^T e_z: gravity direction in the body
    v_b = wp.quat_rotate_inv(rot, v_w)
    om_w = wp.quat_rotate(rot, om_b)
    for c in range(3):
        state_out.base_pos[w, c] = _finite_or_zero(p[c])
        state_out.up_b[w, c] = _finite_or_zero(up[c])
        state_out.lin_vel_w[w, c] = _finite_or_zero(v_w[c])
        state_out.ang_vel_w[w, c] = _finite_or_zero(om_w[c])
        state_out.lin_vel_b[w, c] = _finite_or_zero(v_b[c])
        state_out.ang_vel_b[w, c] = _finite_or_zero(om_b[c])
    state_out.base_height[w] = _finite_or_zero(p[2])

    for j in range(state_out.q.shape[1]):
        state_out.q[w, j] = _finite_or_zero(qpos_in[w, qpos_adr[j]])
        state_out.qd[w, j] = _finite_or_zero(qvel_in[w, dof_adr[j]])

    # feet: centre of the sphere; its velocity from the calf's spatial velocity (MuJoCo's cvel is
    # (angular, linear) at the subtree COM of the root body, in world orientation)
    com = subtree_com_in[w, root_body]
    for f in range(NUM_FEET):
        x = geom_xpos_in[w, foot_geom[f]]
        s = cvel_in[w, foot_body[f]]
        vf = wp.spatial_bottom(s) + wp.cross(wp.spatial_top(s), x - com)
        for c in range(3):
            state_out.foot_pos[w, f, c] = _finite_or_zero(x[c])
            state_out.foot_vel[w, f, c] = _finite_or_zero(vf[c])
        state_out.foot_contact[w, f] = 0
    state_out.fell[w] = 0


@wp.kernel
def contact_flags(
    # Model:
    geom_role: wp.array(dtype=int),
    # Data in:
    nacon_in: wp.array(dtype=int),
    contact_geom_in: wp.array(dtype=wp.vec2i),
    contact_worldid_in: wp.array(dtype=int),
    contact_type_in: wp.array(dtype=int),
    contacts_stale_in: wp.array(dtype=int),
    # Data out:
    foot_contact_out: wp.array2d(dtype=int),
    fell_out: wp.array(dtype=int),
):
    """Per contact of the list: flag the touching foot, or a fall when a trunk/hip/thigh geom is in it.
    Only robot-vs-floor contacts exist (contype/conaffinity), so each names one robot geom."""
    c = wp.tid()
    if c >= wp.min(nacon_in[0], contact_geom_in.shape[0]):
        return
    if (contact_type_in[c] & 1) == 0:  # ContactType.CONSTRAINT
        return
    w = contact_worldid_in[c]
    if contacts_stale_in[w] != 0:  # reset since the last step: these contacts are of the old state
        return
    g = contact_geom_in[c]
    for side in range(2):
        if g[side] >= 0:
            role = geom_role[g[side]]
            if role == ROLE_FALL:
                fell_out[w] = 1  # every writer stores 1: the race is benign
            elif role >= 0:
                foot_contact_out[w, role] = 1


@wp.kernel
def record_overflow(
    # Data in:
    nefc_in: wp.array(dtype=int),
    nacon_in: wp.array(dtype=int),
    ncollision_in: wp.array(dtype=int),
    # Data out:
    overflow_out: wp.array(dtype=int),
    overflow_stats_out: wp.array(dtype=int),
    diverged_out: wp.array(dtype=int),
):
    """Keep the largest sizes seen and the overflow bits, which a reset would otherwise lose. A world
    whose constraint rows overflowed, and every world when the contact pool did, is flagged diverged
    (reset, counted) and the bit cleared, so that the next overflow is seen again."""
    w = wp.tid()
    if nefc_in[w] > overflow_stats_out[STAT_NEFC]:  # plain read first: few atomics on the one shared slot
        wp.atomic_max(overflow_stats_out, STAT_NEFC, nefc_in[w])
    bits = overflow_out[w]
    if (bits & NEFC_BIT) != 0:
        diverged_out[w] = 1
        overflow_out[w] = bits & ~NEFC_BIT
        wp.atomic_add(overflow_stats_out, STAT_NEFC_WORLDS, 1)
    if (bits & POOL_BITS) != 0:  # MuJoCo Warp sets these in every world
        diverged_out[w] = 1
        overflow_out[w] = overflow_out[w] & ~POOL_BITS
        if w == 0:
            wp.atomic_add(overflow_stats_out, STAT_POOL_STEPS, 1)
    if (bits & BAD_OVERFLOW) != 0:
        wp.atomic_or(overflow_stats_out, STAT_BITS, bits & BAD_OVERFLOW)
    if w == 0:
        wp.atomic_max(overflow_stats_out, STAT_NACON, nacon_in[0])
        wp.atomic_max(overflow_stats_out, STAT_NCOLLISION, ncollision_in[0])


@wp.kernel
def reset_physics_state(
    # Model:
    qpos0: wp.array(dtype=float),
    # Data in:
    mask_in: wp.array(dtype=int),
    # Data out:
    qpos_out: wp.array2d(dtype=float),
    qvel_out: wp.array2d(dtype=float),
    qacc_out: wp.array2d(dtype=float),
    qacc_warmstart_out: wp.array2d(dtype=float),
    qfrc_applied_out: wp.array2d(dtype=float),
    ctrl_out: wp.array2d(dtype=float),
    act_out: wp.array2d(dtype=float),
    act_dot_out: wp.array2d(dtype=float),
    xfrc_applied_out: wp.array2d(dtype=wp.spatial_vector),
    time_out: wp.array(dtype=float),
    contacts_stale_out: wp.array(dtype=int),
):
    """MuJoCo state of a masked world back to qpos0 at rest: every per-world array that the next
    ``mjw.step`` reads before writing it (so a NaN cannot survive the reset)."""
    w = wp.tid()
    if mask_in[w] == 0:
        return
    for i in range(qpos_out.shape[1]):
        qpos_out[w, i] = qpos0[i]
    for i in range(qvel_out.shape[1]):
        qvel_out[w, i] = 0.0
        qacc_out[w, i] = 0.0
        qacc_warmstart_out[w, i] = 0.0
        qfrc_applied_out[w, i] = 0.0
    for i in range(ctrl_out.shape[1]):
        ctrl_out[w, i] = 0.0
    for i in range(act_out.shape[1]):
        act_out[w, i] = 0.0
        act_dot_out[w, i] = 0.0
    for b in range(xfrc_applied_out.shape[1]):
        xfrc_applied_out[w, b] = wp.spatial_vector(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    time_out[w] = 0.0
    contacts_stale_out[w] = 1


@wp.kernel
def reset_robot_state(
    # Model:
    q0: wp.array(dtype=float),
    nominal_vec: wp.array2d(dtype=float),
    nominal_feet: wp.array3d(dtype=float),
    # Data in:
    mask_in: wp.array(dtype=int),
    # Data out:
    targets_out: wp.array2d(dtype=float),
    tau_out: wp.array2d(dtype=float),
    energy_out: wp.array(dtype=float),
    state_out: RobotState,
):
    """Robot-state buffers of a masked world to the nominal state (what ``update_state`` computes at
    qpos0, recorded once at construction), targets to the nominal pose, no torque, no contact."""
    w = wp.tid()
    if mask_in[w] == 0:
        return
    for c in range(3):
        state_out.base_pos[w, c] = nominal_vec[0, c]
        state_out.up_b[w, c] = nominal_vec[1, c]
        state_out.lin_vel_w[w, c] = 0.0
        state_out.ang_vel_w[w, c] = 0.0
        state_out.lin_vel_b[w, c] = 0.0
        state_out.ang_vel_b[w, c] = 0.0
    state_out.base_height[w] = nominal_vec[0, 2]
    for j in range(q0.shape[0]):
        targets_out[w, j] = q0[j]
        state_out.q[w, j] = q0[j]
        state_out.qd[w, j] = 0.0
        tau_out[w, j] = 0.0
    for f in range(NUM_FEET):
        for c in range(3):
            state_out.foot_pos[w, f, c] = nominal_feet[0, f, c]
            state_out.foot_vel[w, f, c] = 0.0
        state_out.foot_contact[w, f] = 0
    energy_out[w] = 0.0
    state_out.fell[w] = 0
    state_out.diverged[w] = 0
