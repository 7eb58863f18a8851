"""Domain randomisation of N Laikago worlds on device: what the spec's ``randomization:`` section asks.

At every reset a world draws its floor friction, trunk mass / inertia scale, trunk centre-of-mass
offset, motor strength, PD gain scales and action latency (``sample_domain``), and writes them into
its own row of MuJoCo Warp's per-world model fields: MuJoCo Warp reads a model field of shape
``(nworld, ...)`` at ``[worldid % shape[0]]``, so replacing ``geom_friction``, ``body_mass``,
``body_subtreemass``, ``body_inertia`` and ``body_ipos`` by arrays with one row per world makes each
world simulate its own robot and floor. Only the fields a spec randomises get one row per world; the
others keep MuJoCo Warp's one shared row. The PD factors and latency live in per-world arrays that
``sim.joint_pd_torque`` reads. ``push_trunk`` kicks the trunk's velocity during an episode.

Every draw comes from Warp's PCG generator keyed by (seed, counter, world) — the counter is the
world's reset or push count — so a run is reproducible and nothing leaves the device: all of it is
plain launches, captured in the env step's CUDA graph. The constraint solver's regularisation keeps
the nominal model's ``body_invweight0`` (MuJoCo's set_const would recompute it from the new masses).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from gaitspec.randomization import Randomization

# columns of ``DomainRandomization.sampled``
SAMPLED = ("friction", "trunk_mass_scale", "com_x", "com_y", "com_z", "motor_strength", "kp_scale", "kd_scale")
_SALT_DOMAIN, _SALT_PUSH, NOISE_SALT = 0x2545F491, 0x68E31DA4, 0x1B873593


def salted_seed(seed: int, salt: int) -> int:
    """An int32 seed for one of the streams (domain, pushes, noise), unrelated to the commands' seed."""
    return int((int(seed) * 2654435761 + salt) % (2**31 - 1))


@wp.func
def stream(seed: int, counter: int, world: int) -> wp.uint32:
    """A PCG state for (seed, counter, world): nested so no product of the three can overflow."""
    return wp.rand_init(wp.int32(wp.rand_init(seed, counter)), world)


@wp.kernel
def sample_domain(
    # Model:
    seed: int,
    lo: wp.array2d(dtype=float),  # (N, 8) in SAMPLED order: each world's own ranges (the spec's, or an eval's)
    hi: wp.array2d(dtype=float),
    latency_lo: wp.array(dtype=int),  # (N,)
    latency_hi: wp.array(dtype=int),
    write_friction: int,
    write_mass: int,
    write_com: int,
    trunk: int,
    trunk_ancestors: wp.array(dtype=int),  # the trunk and every body above it (their subtree mass holds it)
    friction0: wp.array2d(dtype=wp.vec3),  # (1, ngeom): the nominal model's rows
    mass0: wp.array2d(dtype=float),
    subtreemass0: wp.array2d(dtype=float),
    inertia0: wp.array2d(dtype=wp.vec3),
    ipos0: wp.array2d(dtype=wp.vec3),
    q0: wp.array(dtype=float),
    # Data in:
    mask_in: wp.array(dtype=int),
    # Data out:
    resets_out: wp.array(dtype=int),
    sampled_out: wp.array2d(dtype=float),
    latency_out: wp.array(dtype=int),
    ring_out: wp.array3d(dtype=float),
    ring_head_out: wp.array(dtype=int),
    geom_friction_out: wp.array2d(dtype=wp.vec3),
    body_mass_out: wp.array2d(dtype=float),
    body_subtreemass_out: wp.array2d(dtype=float),
    body_inertia_out: wp.array2d(dtype=wp.vec3),
    body_ipos_out: wp.array2d(dtype=wp.vec3),
):
    """A masked world's new robot and floor, drawn in a fixed order (a field's draw does not depend on
    which others are on); the latency ring restarts at the nominal targets."""
    w = wp.tid()
    if mask_in[w] == 0:
        return
    state = stream(seed, resets_out[w], w)
    resets_out[w] = resets_out[w] + 1
    for c in range(lo.shape[1]):
        sampled_out[w, c] = lo[w, c] + (hi[w, c] - lo[w, c]) * wp.randf(state)  # randf advances state in place
    latency_out[w] = wp.randi(state, latency_lo[w], latency_hi[w] + 1)
    for s in range(ring_out.shape[1]):
        for j in range(ring_out.shape[2]):
            ring_out[w, s, j] = q0[j]
    ring_head_out[w] = 0
    if write_friction != 0:
        mu = sampled_out[w, 0]
        for g in range(geom_friction_out.shape[1]):  # every geom: a contact takes the larger of its two
            f = friction0[0, g]
            geom_friction_out[w, g] = wp.vec3(mu, f[1], f[2])
    if write_mass != 0:
        scale = sampled_out[w, 1]
        body_mass_out[w, trunk] = mass0[0, trunk] * scale
        body_inertia_out[w, trunk] = inertia0[0, trunk] * scale
        added = mass0[0, trunk] * (scale - 1.0)
        for a in range(trunk_ancestors.shape[0]):
            b = trunk_ancestors[a]
            body_subtreemass_out[w, b] = subtreemass0[0, b] + added
    if write_com != 0:
        body_ipos_out[w, trunk] = ipos0[0, trunk] + wp.vec3(sampled_out[w, 2], sampled_out[w, 3], sampled_out[w, 4])


@wp.kernel
def push_trunk(
    # Model:
    push_seed: int,
    push_steps: int,
    speed_lo: wp.array(dtype=float),  # (N,): each world's kick range
    speed_hi: wp.array(dtype=float),
    # Data in:
    step_in: wp.array(dtype=int),
    # Data out:
    pushes_out: wp.array(dtype=int),
    qvel_out: wp.array2d(dtype=float),
    kick_out: wp.array2d(dtype=float),
):
    """Every ``push_steps`` control steps of an episode (not at its start) add a horizontal velocity of
    speed ~ U(lo, hi) in a uniform direction to the trunk (the free joint's world-frame linear velocity)."""
    w = wp.tid()
    n = step_in[w]
    if n == 0 or n % push_steps != 0:
        return
    state = stream(push_seed, pushes_out[w], w)
    pushes_out[w] = pushes_out[w] + 1
    speed = speed_lo[w] + (speed_hi[w] - speed_lo[w]) * wp.randf(state)
    angle = 2.0 * wp.pi * wp.randf(state)
    dx = speed * wp.cos(angle)
    dy = speed * wp.sin(angle)
    qvel_out[w, 0] = qvel_out[w, 0] + dx
    qvel_out[w, 1] = qvel_out[w, 1] + dy
    kick_out[w, 0] = dx
    kick_out[w, 1] = dy


def _bounds(r: Randomization, nominal_friction: float) -> tuple[np.ndarray, np.ndarray]:
    com = r.trunk_com_offset or ((0.0, 0.0),) * 3
    ranges = (
        r.friction or (nominal_friction, nominal_friction),
        r.trunk_mass_scale or (1.0, 1.0),
        *com,
        r.motor_strength or (1.0, 1.0),
        r.kp_scale or (1.0, 1.0),
        r.kd_scale or (1.0, 1.0),
    )
    lo, hi = (np.array([x[i] for x in ranges], dtype=np.float32) for i in (0, 1))
    return lo, hi


def _tiled(arr: wp.array, n: int) -> wp.array:
    """A model field with one row per world, each a copy of its nominal row."""
    rows = np.repeat(arr.numpy()[:1], n, axis=0)
    return wp.array(rows, dtype=arr.dtype, device=arr.device)


class DomainRandomization:
    """The per-world draws of a LaikagoWorld and the buffers the PD kernel and the pushes read.

    Buffers (Warp, (N, ...)): ``sampled`` (N, 8) float in ``SAMPLED`` order, ``latency`` (N,) int
    (physics steps), ``kick`` (N, 3) the last push's velocity change, ``ring`` (N, L, nj) the last
    L = latency max + 1 joint targets and ``ring_head`` (N,) int, the PD's write slot."""

    def __init__(
        self,
        r: Randomization,
        m,
        mjm,
        trunk: int,
        q0: wp.array,
        nominal_friction: float,
        n: int,
        seed: int,
        device: str,
    ):
        self.config = r
        self.num_envs = n
        self.trunk = int(trunk)
        self.seed = salted_seed(seed, _SALT_DOMAIN)
        self.push_seed = salted_seed(seed, _SALT_PUSH)
        lo, hi = _bounds(r, nominal_friction)
        self.writes = (
            int(r.friction is not None),
            int(r.trunk_mass_scale is not None),
            int(r.trunk_com_offset is not None),
        )
        ancestors, b = [], self.trunk
        while True:
            ancestors.append(b)
            if b == 0:
                break
            b = int(mjm.body_parentid[b])
        nj = q0.shape[0]
        with wp.ScopedDevice(device):
            self._ancestors = wp.array(np.array(ancestors, dtype=np.int32), dtype=int)
            self._nominal = (m.geom_friction, m.body_mass, m.body_subtreemass, m.body_inertia, m.body_ipos)
            groups = (("geom_friction",), ("body_mass", "body_subtreemass", "body_inertia"), ("body_ipos",))
            self.per_world_fields = tuple(name for write, names in zip(self.writes, groups) if write for name in names)
            for name in self.per_world_fields:
                setattr(m, name, _tiled(getattr(m, name), n))
            self.m = m
            self.q0 = q0
            self.resets = wp.zeros(n, dtype=int)
            self.sampled = wp.array(np.repeat(lo[None], n, axis=0), dtype=float)  # the nominal robot until drawn
            self.latency = wp.zeros(n, dtype=int)
            self.ring = wp.zeros((n, r.latency[1] + 1, nj), dtype=float)
            self.ring_head = wp.zeros(n, dtype=int)
            self.pushes = wp.zeros(n, dtype=int)
            self.kick = wp.zeros((n, 3), dtype=float)
        self.device = device
        self.nominal_friction = float(nominal_friction)
        # every world draws from the spec's ranges unless ``hold_per_world`` gives it its own
        speed = r.pushes.velocity if r.pushes is not None else (0.0, 0.0)
        self._hold(*(np.repeat(np.asarray(v)[None], n, axis=0) for v in (lo, hi, r.latency, speed)))
        col = {name: i for i, name in enumerate(SAMPLED)}
        self.kp_scale = self.sampled[:, col["kp_scale"]]
        self.kd_scale = self.sampled[:, col["kd_scale"]]
        self.strength = self.sampled[:, col["motor_strength"]]

    def hold_per_world(self, conditions) -> None:
        """World w draws from ``conditions[w]`` (a ``Randomization`` each: its ranges, latency and kick speed)
        instead of the spec's, from the next reset on: many eval conditions in one rollout. Each must fit
        what the spec switched on (a field it leaves unwritten stays nominal; latency within the spec's ring;
        pushes at the spec's interval)."""
        if len(conditions) != self.num_envs:
            raise ValueError(f"{len(conditions)} conditions for {self.num_envs} worlds")
        bounds = [_bounds(c, self.nominal_friction) for c in conditions]
        latency = np.array([c.latency for c in conditions], dtype=np.int32)
        if latency.max() > self.config.latency[1]:
            raise ValueError(f"latency {latency.max()} beyond the spec's {self.config.latency[1]} physics steps")
        speed = np.array([c.pushes.velocity if c.pushes else (0.0, 0.0) for c in conditions], dtype=np.float32)
        self._hold(*(np.stack([b[i] for b in bounds]) for i in (0, 1)), latency, speed)

    def _hold(self, lo: np.ndarray, hi: np.ndarray, latency: np.ndarray, speed: np.ndarray) -> None:
        """The draw kernels' per-world ranges: lo, hi (N, 8) in SAMPLED order, latency and kick speed (N, 2)."""
        with wp.ScopedDevice(self.device):
            self._lo, self._hi = wp.array(lo, dtype=float), wp.array(hi, dtype=float)
            self._latency = tuple(wp.array(np.ascontiguousarray(latency[:, i]), dtype=int) for i in (0, 1))
            self._speed = tuple(wp.array(np.ascontiguousarray(speed[:, i]), dtype=float) for i in (0, 1))

    def reset(self, mask: wp.array) -> None:
        """New draws for the masked worlds (capturable); nothing when the spec draws nothing at a reset."""
        m, r = self.m, self.config
        if not r.samples_world:
            return
        wp.launch(
            sample_domain,
            dim=self.num_envs,
            inputs=[
                self.seed,
                self._lo,
                self._hi,
                *self._latency,
                *self.writes,
                self.trunk,
                self._ancestors,
                *self._nominal,
                self.q0,
                mask,
            ],
            outputs=[
                self.resets,
                self.sampled,
                self.latency,
                self.ring,
                self.ring_head,
                m.geom_friction,
                m.body_mass,
                m.body_subtreemass,
                m.body_inertia,
                m.body_ipos,
            ],
            device=self.device,
        )

    def push(self, step: wp.array, qvel: wp.array, control_dt: float) -> None:
        """The pushes due at the env's episode step ``step`` (capturable); nothing without pushes."""
        p = self.config.pushes
        if p is None:
            return
        push_steps = max(1, round(p.interval / control_dt))
        wp.launch(
            push_trunk,
            dim=self.num_envs,
            inputs=[self.push_seed, push_steps, *self._speed, step],
            outputs=[self.pushes, qvel, self.kick],
            device=self.device,
        )

    def state_arrays(self) -> dict[str, wp.array]:
        """What a checkpoint must hold to continue exactly: the draws, the counters and the model rows."""
        if not self.config.active:
            return {}
        names = ("resets", "sampled", "latency", "ring", "ring_head", "pushes", "kick")
        arrays = {name: getattr(self, name) for name in names}
        for name in self.per_world_fields:
            arrays[f"model.{name}"] = getattr(self.m, name)
        return arrays

    def mean_mass(self, mjm) -> float:
        """The robot's mass averaged over the worlds' draws, kg (a host read: not for the hot loop)."""
        scale = float(self.sampled.numpy()[:, SAMPLED.index("trunk_mass_scale")].mean())
        return float(mjm.body_mass.sum() + mjm.body_mass[self.trunk] * (scale - 1.0))
