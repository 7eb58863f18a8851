"""The Warp kernels of the batched world: joint PD, robot state, contact and fall flags, overflow
bookkeeping, and the per-world resets (``world.LaikagoWorld`` launches them)."""

from __future__ import annotations

import mujoco_warp as mjw
import warp as wp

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
OVERFLOW = mjw.OverflowType
_BADOVERFLOW = wp.constant(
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
    if nefc[w] > stats[STAT_NEFC]:  # plain read first: few atomics on the one shared slot
        wp.atomic_max(stats, STAT_NEFC, nefc[w])
    bits = overflow[w]
    if (bits & NEFC_BIT) != 0:
        diverged[w] = 1
        overflow[w] = bits & ~NEFC_BIT
        wp.atomic_add(stats, STAT_NEFC_WORLDS, 1)
    if (bits & POOL_BITS) != 0:  # MuJoCo Warp sets these in every world
        diverged[w] = 1
        overflow[w] = overflow[w] & ~POOL_BITS
        if w == 0:
            wp.atomic_add(stats, STAT_POOL_STEPS, 1)
    if (bits & _BADOVERFLOW) != 0:
        wp.atomic_or(stats, STAT_BITS, bits & _BADOVERFLOW)
    if w == 0:
        wp.atomic_max(stats, STAT_NACON, nacon[0])
        wp.atomic_max(stats, STAT_NCOLLISION, ncollision[0])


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
