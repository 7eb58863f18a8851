"""GaitEnv: the batched Laikago world plus a spec's compiled gait kernels, as one environment.

One low-level step (``step``) is a fixed list of launches — joint targets from the action and the
CPG, decimated physics with joint PD, robot state, costs c1–c10, episode bookkeeping, resets of the
finished worlds, command and gait selection, observations — and on CUDA it is captured once into a
CUDA graph and replayed. ``step_high`` is the high level's step (the synchronizer). Every buffer is
allocated once and shared with torch without copies (``env.torch.<name>``); the hot loop never syncs.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np
import torch
import warp as wp

from gaitspec import GaitSpec
from hgait_warp.gait.compiler import compile_gait
from hgait_warp.gait.constants import NUM_LEGS, NUM_TERMS
from hgait_warp.gait.episode import begin_cpg_window
from hgait_warp.sim.device import capture_launches, use_shared_stream
from hgait_warp.sim.randomization import NOISE_SALT, salted_seed
from hgait_warp.sim.world import LaikagoWorld

# Our modules whose kernels every env step launches (the world finds MuJoCo Warp's by a dry run of its step).
STEP_MODULES = ("hgait_warp.sim.state_kernels", "hgait_warp.gait.episode")


def step_modules(spec: GaitSpec) -> tuple[str, ...]:
    """``STEP_MODULES`` and, where the spec draws dynamics or pushes the trunk, the randomisation's."""
    r = spec.randomization
    return STEP_MODULES + (("hgait_warp.sim.randomization",) if r.samples_world or r.pushes is not None else ())


class GaitEnv:
    def __init__(
        self, spec: GaitSpec, num_envs: int, device: str = "cpu", seed: int | None = None, preload: Sequence[str] = ()
    ):
        self.spec = spec
        self.device = device
        self.num_envs = num_envs
        self.seed = spec.seed if seed is None else seed
        use_shared_stream(device)
        self.kernels = compile_gait(spec)
        # cold cache: the step's modules and the caller's (``preload``, e.g. the runner's) compiled in parallel
        # with the physics' as the world is built
        modules = [*step_modules(spec), *self.kernels.modules(), *preload]
        self.world = LaikagoWorld(spec, num_envs, device=device, seed=self.seed, preload=modules)
        k = self.kernels.constants
        self.constants = k
        self.hierarchical = k.hierarchical
        self.num_actions = k.num_actions
        self.num_obs = k.num_obs_low
        self.cpg_decimation = k.cpg_decimation
        self.use_graph = wp.get_device(device).is_cuda
        self._graphs: dict[str, object] = {}

        n = num_envs
        z = lambda shape, dtype=wp.float32: wp.zeros(shape, dtype=dtype, device=device)  # noqa: E731
        self.buf = SimpleNamespace(
            step=z(n, wp.int32),
            rng_counter=z(n, wp.int32),
            command_fixed=wp.full(n, -1.0, dtype=wp.float32, device=device),  # >= 0: fixed command (eval)
            command=z(n),
            freq=z(n),
            psi=z(n),
            offset=z((n, NUM_LEGS)),
            gait=z(n, wp.int32),
            theta=z((n, NUM_LEGS)),
            stance=z((n, NUM_LEGS), wp.int32),
            action=z((n, k.num_actions)),
            prev_action=z((n, k.num_actions)),
            action_high=z((n, 1)),
            obs=z((n, k.num_obs_low)),
            obs_high=z((n, 1)),
            terms=z((n, NUM_TERMS)),
            reward=z(n),
            done=z(n, wp.int32),
            timeout=z(n, wp.int32),
            valid=z(n, wp.int32),
            high_reward=z(n),
            high_alive=z(n, wp.int32),
            high_done=z(n, wp.int32),
            high_timeout=z(n, wp.int32),
            diverged_count=z(1, wp.int32),
            cost_scale=wp.array([spec.curriculum.k_c0], dtype=wp.float32, device=device),
            all_envs=wp.ones(n, dtype=wp.int32, device=device),
            noise_draws=z(n, wp.int32),
        )
        self._noise_seed = salted_seed(self.seed, NOISE_SALT)
        # Zero-copy torch views of every buffer (same memory; write in place, never rebind).
        self.torch = SimpleNamespace(**{name: wp.to_torch(arr) for name, arr in vars(self.buf).items()})
        self.reset()

    # ------------------------------------------------------------------ launches
    def _launch(self, kernel, inputs: list, outputs: list) -> None:
        wp.launch(kernel, dim=self.num_envs, inputs=inputs, outputs=outputs, device=self.device)

    def _select_and_observe(self, reset_mask: wp.array) -> None:
        b = self.buf
        self._launch(
            self.kernels.select_gait,
            inputs=[self.seed, reset_mask, b.command_fixed],
            outputs=[
                b.step,
                b.rng_counter,
                b.command,
                b.freq,
                b.psi,
                b.offset,
                b.gait,
                b.prev_action,
                b.obs_high,
            ],
        )
        self.observe()

    def observe(self) -> None:
        """The low level's observation of every world (with its noise, where the spec randomises it)."""
        b, w = self.buf, self.world
        self._launch(
            self.kernels.observe_low,
            inputs=[w.qpos, w.qvel, b.command, b.step, b.freq, b.psi, b.offset, b.gait],
            outputs=[b.obs],
        )
        if self.kernels.observation_noise is not None:
            self._launch(self.kernels.observation_noise, inputs=[self._noise_seed], outputs=[b.noise_draws, b.obs])

    def joint_targets(self) -> None:
        """The CPG's joint targets from the low level's action (``cpg.joint_targets``)."""
        b = self.buf
        self._launch(
            self.kernels.joint_targets,
            inputs=[b.action, b.step, b.freq, b.psi, b.offset],
            outputs=[b.theta, b.stance, self.world.targets],
        )

    def costs(self) -> None:
        """Cost terms c1-c10 and the low-level reward of the state after the last physics step."""
        b, w = self.buf, self.world
        self._launch(
            self.kernels.costs,
            inputs=[
                b.cost_scale,
                b.command,
                w.lin_vel_w,
                w.ang_vel_w,
                w.up_b,
                w.qd,
                w.tau,
                w.foot_pos,
                w.foot_vel,
                w.foot_contact,
                b.stance,
                b.action,
                b.prev_action,
                w.fell,
            ],
            outputs=[b.terms, b.reward],
        )

    def gait_kernels(self) -> None:
        """The gait kernels of one low-level step without the physics (what ``hgait bench`` times)."""
        self.joint_targets()
        self.costs()
        self.observe()

    def _low_step(self) -> None:
        b, w = self.buf, self.world
        w.domain.push(b.step, w.qvel, self.spec.timing.control_dt)
        self.joint_targets()
        w.simulate()
        w.update_state()
        self.costs()
        self._launch(
            self.kernels.advance_episode,
            inputs=[b.action, w.fell, w.diverged],
            outputs=[
                b.step,
                b.prev_action,
                b.terms,
                b.reward,
                b.done,
                b.timeout,
                b.valid,
                b.high_reward,
                b.high_alive,
                b.high_done,
                b.high_timeout,
                b.diverged_count,
            ],
        )
        w.reset_worlds(b.done)
        self._select_and_observe(b.done)

    def _high_step(self) -> None:
        b = self.buf
        if self.hierarchical:
            self._launch(self.kernels.synchronize, inputs=[b.action_high, b.step], outputs=[b.freq, b.psi])
        self._begin_cpg_window()
        self.observe()

    def _begin_cpg_window(self) -> None:
        b = self.buf
        self._launch(begin_cpg_window, inputs=[], outputs=[b.high_reward, b.high_alive, b.high_done, b.high_timeout])

    def _run(self, name: str, launches) -> None:
        """Replay ``launches`` as a CUDA graph (captured on first use); call them directly on the CPU, and
        inside an outer capture (the runner's rollout graph), whose graph then holds them."""
        if not self.use_graph or wp.get_device(self.device).is_capturing:
            launches()
            return
        if name not in self._graphs:
            self._graphs[name] = capture_launches(self.device, launches)
        wp.capture_launch(self._graphs[name])

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Reset every world to the nominal pose, draw new commands, start a CPG window."""
        self.world.reset_worlds(self.buf.all_envs)
        self._select_and_observe(self.buf.all_envs)
        self._begin_cpg_window()

    def step_high(self, action_high: torch.Tensor | None = None) -> None:
        """The high level acts: its period goes through the synchronizer (hierarchical only)."""
        if action_high is not None:
            self.torch.action_high.copy_(action_high)
        self._run("high", self._high_step)

    def step(self, action: torch.Tensor | None = None) -> None:
        """One low-level step with ``action`` (or whatever is already in ``env.torch.action``)."""
        if action is not None:
            self.torch.action.copy_(action)
        self._run("low", self._low_step)

    def fix_command(self, command: torch.Tensor | float | None) -> None:
        """Hold every env's command at ``command`` (per env or one value) from the next step on, or
        go back to random resampling with None. Evaluation uses this; training never does."""
        if command is None:
            self.torch.command_fixed.fill_(-1.0)
        else:
            self.torch.command_fixed.copy_(torch.as_tensor(command, dtype=torch.float32).expand(self.num_envs))

    def set_cost_scale(self, k_c: float) -> None:
        self.torch.cost_scale.fill_(k_c)

    def take_diverged_count(self) -> int:
        """Worlds that diverged since the last call (a host sync: call once per iteration)."""
        count = int(self.torch.diverged_count.item())
        self.torch.diverged_count.zero_()
        return count

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, np.ndarray]:
        """Everything needed to continue the rollout exactly (host copies: checkpoint time only)."""
        state = {f"gait.{name}": arr.numpy().copy() for name, arr in vars(self.buf).items()}
        for name in LaikagoWorld.STEP_STATE:
            state[f"world.{name}"] = getattr(self.world.d, name).numpy().copy()
        for name, arr in self.world.domain.state_arrays().items():
            state[f"domain.{name}"] = arr.numpy().copy()
        return state

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        for key, value in state.items():
            scope, name = key.split(".", 1)
            if scope == "domain":
                arr = self.world.domain.state_arrays().get(name)
                if arr is None:
                    raise ValueError(f"env state {key}: this env's spec does not randomise it")
            else:
                arr = getattr(self.buf, name) if scope == "gait" else getattr(self.world.d, name)
            expected = arr.numpy().shape  # numpy's shape also counts vector components
            if expected != value.shape:
                raise ValueError(f"env state {key}: shape {value.shape} does not match {expected}")
            arr.assign(wp.array(value, dtype=arr.dtype, device=self.device))
        if self.kernels.observation_noise is None or "gait.obs" not in state:
            self.observe()  # (a noisy observation is the saved one: observing again would draw new noise)
