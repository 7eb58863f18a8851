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
from collections.abc import Sequence
from types import SimpleNamespace

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

from gaitspec.models import GaitSpec
from hgait_warp.sim import robot as laikago
from hgait_warp.sim.device import dry_launches, preload_modules
from hgait_warp.sim.randomization import DomainRandomization
from hgait_warp.sim.sizing import default_sizes, standing_rows
from hgait_warp.sim.state_kernels import (
    NUM_FEET,
    OVERFLOW,
    ROBOT_STATE,
    ROLE_FALL,
    ROLE_NONE,
    STAT_BITS,
    STAT_NACON,
    STAT_NCOLLISION,
    STAT_NEFC,
    STAT_NEFC_WORLDS,
    STAT_POOL_STEPS,
    RobotState,
    SimulationOverflowError,
    contact_flags,
    joint_pd_torque,
    record_overflow,
    reset_physics_state,
    reset_robot_state,
    robot_state,
    robot_state_fields,
)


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
      state                  the robot-state buffers above (base_pos ... diverged) as one ``RobotState``
    Legs are [FR, FL, RR, RL]; joints leg by leg, (hip,) thigh, calf.
    """

    # The MuJoCo Warp fields that carry state from one step to the next; the rest is recomputed.
    STEP_STATE = ("qpos", "qvel", "act", "qacc_warmstart", "ctrl", "time")

    def __init__(
        self,
        spec: GaitSpec,
        num_envs: int,
        device: str = "cpu",
        seed: int = 0,
        *,
        nconmax: int | None = None,
        njmax: int | None = None,
        preload: Sequence[object] = (),
        **solver_options,
    ):
        """``preload``: the caller's Warp modules (``device.preload_modules``), compiled in parallel with the
        physics' before the world's first launch."""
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
            # cold cache: every module of the first launches below and of the first step compiled in parallel
            preload_modules(self.device, [*preload, *self._physics_launches()])
            self.domain = DomainRandomization(
                spec.randomization,
                self.m,
                mjm,
                laikago.trunk_body_id(mjm),
                self._q0,
                float(robot.friction),
                n,
                self.seed,
                self.device,
            )

            f32 = lambda *shape: wp.zeros(shape, dtype=float)  # noqa: E731
            i32 = lambda *shape: wp.zeros(shape, dtype=int)  # noqa: E731
            self.targets = f32(n, nj)
            self.tau = f32(n, nj)
            self.energy = f32(n)
            self.state = RobotState()  # the robot-state buffers as the state kernels take them
            for name, (shape, dtype) in robot_state_fields(nj).items():
                setattr(self, name, wp.zeros((n, *shape), dtype=dtype))
                setattr(self.state, name, getattr(self, name))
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

        names = ("targets", *ROBOT_STATE, "tau", "energy", "qpos", "qvel")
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
                        self._qpos_adr,
                        self._dof_adr,
                        self._torque_limit,
                        self._kp,
                        self._kd,
                        self.sim_dt,
                        int(i == 0),
                        d.qpos,
                        d.qvel,
                        self.targets,
                        r.kp_scale,
                        r.kd_scale,
                        r.strength,
                        r.latency,
                    ],
                    outputs=[r.ring, r.ring_head, d.ctrl, self.tau, self.energy, self._contacts_stale],
                )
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
                    self._geom_role,
                    d.nacon,
                    d.contact.geom,
                    d.contact.worldid,
                    d.contact.type,
                    self._contacts_stale,
                ],
                outputs=[self.foot_contact, self.fell],
            )
            wp.launch(
                record_overflow,
                dim=self.num_envs,
                inputs=[d.nefc, d.nacon, d.ncollision],
                outputs=[d.overflow, self._overflow_stats, self.diverged],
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
                inputs=[self._qpos0, mask],
                outputs=[
                    d.qpos,
                    d.qvel,
                    d.qacc,
                    d.qacc_warmstart,
                    d.qfrc_applied,
                    d.ctrl,
                    d.act,
                    d.act_dot,
                    d.xfrc_applied,
                    d.time,
                    self._contacts_stale,
                ],
            )
            wp.launch(
                reset_robot_state,
                dim=self.num_envs,
                inputs=[self._q0, self._nominal_vec, self._nominal_feet, mask],
                outputs=[self.targets, self.tau, self.energy, self.state],
            )

    # ------------------------------------------------------------------ host side (not in the hot loop)
    def overflow_stats(self) -> dict[str, int]:
        """Largest sizes seen by update_state since the last check, and the worlds whose Newton solve
        used all ``opt.iterations`` (MuJoCo Warp's sticky per-world bit; a host sync)."""
        s = self._overflow_stats.numpy()
        iteration_limit = (self.d.overflow.numpy() & int(OVERFLOW.ITERATIONS)) != 0
        return {
            "max_nefc": int(s[STAT_NEFC]),
            "max_nacon": int(s[STAT_NACON]),
            "max_ncollision": int(s[STAT_NCOLLISION]),
            "overflow_bits": int(s[STAT_BITS]),
            "worlds_over_njmax": int(s[STAT_NEFC_WORLDS]),  # world-steps, each reset as diverged
            "contact_pool_overflows": int(s[STAT_POOL_STEPS]),  # steps, each resetting every world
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
        pool_overflow = bits & (OVERFLOW.NARROWPHASE | OVERFLOW.BROADPHASE) or s["max_nacon"] > self.naconmax
        if pool_overflow and self.nconmax < NUM_FEET:  # the pool cannot hold every robot standing
            need = max(s["max_nacon"], s["max_ncollision"])
            per_world = max(self.nconmax + 1, math.ceil(need / n))
            problems.append(
                f"contact buffer overflow: {need} contacts or broadphase pairs in one physics step "
                f"over {n} worlds exceed naconmax = nconmax * num_envs = {self.nconmax} * {n} = {self.naconmax}; "
                f"set sim.nconmax: {2 * per_world} in the spec (--set sim.nconmax={2 * per_world}; per world, pooled)"
            )
        if (bits & OVERFLOW.NEFC or s["max_nefc"] > self.njmax) and self.njmax < self._standing_rows:
            need = max(s["max_nefc"], self._standing_rows)
            problems.append(
                f"constraint buffer overflow: a world needed {need} constraint rows, more than "
                f"njmax = {self.njmax} (a strict per-world limit), and the robot standing needs "
                f"{self._standing_rows}; set sim.njmax: {16 * math.ceil(need / 16)} in the spec "
                f"(--set sim.njmax={16 * math.ceil(need / 16)})"
            )
        if bits & OVERFLOW.NJMAX_NNZ:
            problems.append("constraint Jacobian overflow (njmax_nnz): raise njmax")
        if bits & OVERFLOW.CCD:
            problems.append("CCD contact overflow: raise nconmax")
        if problems:
            raise SimulationOverflowError(
                "MuJoCo Warp dropped contacts or constraints, so the simulation was wrong: " + "; ".join(problems)
            )

    # ------------------------------------------------------------------ internals
    def _physics_launches(self) -> list:
        """MuJoCo Warp's (module, block size) pairs of a physics step and the kinematics refresh, from a dry run
        on a one-world copy: whichever kernels this release's factories build for this model."""

        def step(d) -> None:
            mjw.step(self.m, d)
            mjw.kinematics(self.m, d)
            mjw.com_pos(self.m, d)
            mjw.com_vel(self.m, d)

        copy = mjw.put_data(self.mjm, mujoco.MjData(self.mjm), nworld=1, nconmax=self.nconmax, njmax=self.njmax)
        return dry_launches(self.device, lambda: step(copy))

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
                self._qpos_adr,
                self._dof_adr,
                self._foot_geom,
                self._foot_body,
                self._root_body,
                d.qpos,
                d.qvel,
                d.geom_xpos,
                d.cvel,
                d.subtree_com,
            ],
            outputs=[self.state],
        )
