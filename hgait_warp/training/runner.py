"""Hierarchical on-policy runner (paper §III-B): two PPO learners at their own rates.

Every iteration collects ``rollout_steps`` low-level steps from all envs, stepping the play loop that
evaluation and rendering step too (``sim/play_loop.py``). The CPG policy acts every
``cpg_decimation`` low-level steps and is rewarded with the sum of the low-level rewards of its
sub-steps; the local feedback policy acts every low-level step. Both update once per iteration, and
the cost curriculum advances once: k_c ← k_c^rate (``Curriculum.advance``). The end-to-end controller (the paper's baseline)
trains the low-level learner alone. The rollout is device-only: observations, actions, rewards and
dones move between the Warp buffers and the torch storage without host copies or syncs. With
``cuda_graph`` on a GPU the whole rollout (both policies' acts, every env step, the storage writes, GAE
and the logged sums) is captured into one CUDA graph at the second iteration and replayed from then on,
and so is each learner's update (ppo.py): both issue thousands of small torch ops, which one graph
launch replaces (the gain is in BENCHMARKS.md).

Under torch.distributed (one process per GPU, see distributed.py) each rank runs its own ``env``; the
learners all-reduce gradients, normaliser statistics and the logged sums, and stay identical.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import torch

from gaitspec import GaitSpec
from gaitspec.io import dump_spec
from hgait_warp.cuda_graph import GraphCaptureError, Graphed
from hgait_warp.gait.costs import TERM_NAMES
from hgait_warp.ppo import PPO, all_reduce_grads
from hgait_warp.sim.device import capture_graph, matmul_precision
from hgait_warp.sim.env import GaitEnv
from hgait_warp.sim.play_loop import play
from hgait_warp.training import distributed as hd
from hgait_warp.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from hgait_warp.training.iteration_stats import IterationStats
from hgait_warp.training.learners import learner_seed, make_learners
from hgait_warp.training.random_period import RandomPeriod
from hgait_warp.training.rollout_stats import RolloutStats

CHECKPOINT_FORMAT = "hgait-checkpoint-1"


class Runner:
    """``cuda_graph``: capture the rollout and each learner's update into CUDA graphs on a CUDA env (see
    the module docstring); False runs them op by op (what the CPU always does).

    ``low`` takes the low-level learner's place (anything with PPO's act / process_env_step /
    compute_returns / update, e.g. a trained controller's frozen low level; op by op only),
    ``fixed_period`` (s) the CPG policy's (every world walks on it and the CPG policy learns nothing), and
    ``curriculum`` maps k_c to the next iteration's (default: the spec's curriculum).
    ``compile_updates``: each learner's minibatch loss as ``torch.compile``d functions (PPO's ``compile_loss``;
    the same updates to float rounding, faster on a GPU, compiled at the first update). ``overlap_updates``: with
    the graphs on one GPU, the CPG policy's update runs on a side stream beside the low level's (the same numbers)."""

    WARP_MODULES = ("hgait_warp.training.rollout_stats",)  # its own kernels: GaitEnv(preload=) compiles them early

    def __init__(
        self,
        spec: GaitSpec,
        env: GaitEnv,
        cuda_graph: bool = True,
        *,
        low=None,
        fixed_period: float | None = None,
        curriculum: Callable[[float], float] | None = None,
        compile_updates: bool = False,
        overlap_updates: bool = True,
    ):
        self.spec = spec
        self.env = env
        self.device = env.device
        self.cuda_graph = cuda_graph and env.use_graph
        n = env.num_envs
        self.rank, self.world_size = hd.rank(), hd.world_size()
        reducer = all_reduce_grads if self.world_size > 1 else None
        self.low, self.high = make_learners(
            spec, n, env.device, self.rank, reducer, self.cuda_graph, compile_loss=compile_updates
        )
        hd.broadcast_modules(ppo.actor_critic for ppo in self.learners())  # every rank starts from rank 0's
        self.curriculum = curriculum or (
            lambda k_c: self.spec.curriculum.advance(k_c, self.iteration, self.spec.train.iterations)
        )
        # the two updates overlap on a GPU (Runner.update); not across GPUs, whose collectives keep one order
        overlap = overlap_updates and self.cuda_graph and self.world_size == 1 and self.high is not None
        self._side_stream = torch.cuda.Stream(self.device) if overlap else None
        self._rollout_graph = Graphed(
            "the rollout",
            self._collect,
            [p.generator for p in self.learners()],
            lambda fn, generators: capture_graph(self.device, fn, generators),
        )
        if low is not None:
            if self.cuda_graph:
                raise ValueError("a given low-level learner runs op by op: pass cuda_graph=False")
            self.low = low
        # the learners whose std floor moves over the budget (policy.*.initial_min_std); a given low level is frozen
        nets = ((None if low is not None else self.low, spec.policy.low), (self.high, spec.policy.high))
        self._moving_floors = [(ppo, net) for ppo, net in nets if ppo is not None and net.initial_min_std is not None]
        self.iteration = 0
        self.env_steps = 0
        self.cost_scale = spec.curriculum.k_c0
        self.gait_names = spec.gait_names or ["end_to_end"]
        self.stats = RolloutStats(n, len(self.gait_names), env.device)  # the logged sums and running episodes
        self._high_valid = torch.ones(n, dtype=torch.bool, device=env.device)
        self.random_period = None  # worlds whose period is drawn, not the CPG policy's (train.random_period)
        if fixed_period is not None and self.high is None:
            raise ValueError("fixed_period: an end_to_end spec has no CPG period")
        if self.high is not None and (spec.train.random_period.fraction > 0 or fixed_period is not None):
            self.random_period = RandomPeriod(spec, n, self.high.generator, env.device, fixed=fixed_period)
        env.set_cost_scale(self.cost_scale)

    def learners(self) -> list[PPO]:
        return [self.low] + ([self.high] if self.high is not None else [])

    # ------------------------------------------------------------------ one iteration
    def rollout(self) -> dict[str, torch.Tensor]:
        """Collect one rollout into both learners' storages; returns the logged sums (device tensors)."""
        with matmul_precision(self.spec.train.matmul_precision):  # a capture's kernels keep it in the replays
            if not self.cuda_graph:
                return self._collect()
            acc = self._rollout_graph()
        for learner in self.learners():
            learner.storage.mark_written()
        return dict(acc)  # after a replay, the graph's own tensors, which the next replay overwrites

    def _collect(self) -> dict[str, torch.Tensor]:
        env, t, low, high = self.env, self.env.torch, self.low, self.high
        stats = self.stats
        stats.start()
        cpg = env.cpg_decimation
        steps = self.spec.train.rollout_steps // cpg * cpg
        # the learners as the play loop's controller: each act samples and holds the transition
        act_high = high.act if high is not None else None
        if self.random_period is not None:
            act_high = lambda obs: self.random_period.apply(high.act(obs), t.command)  # noqa: E731
        learners = SimpleNamespace(act_low=low.act, act_high=act_high)
        with torch.inference_mode():
            for step in play(env, learners, steps):
                if step % cpg == 0:
                    self._high_valid.fill_(True)
                    if self.random_period is not None:  # the drawn period, not the policy's, ran there
                        self._high_valid &= ~self.random_period.mask
                # the env's int32 flags as they are: the storage's copy_ turns them into 0/1 floats
                low.process_env_step(t.reward, t.done, t.timeout, t.valid)
                # a high-level sample is invalid if any of its sub-steps was (a diverged world)
                self._high_valid &= t.valid.bool()
                stats.add_step(env.buf, env.world.lin_vel_w)  # the logged sums, one kernel
                if high is not None and (step + 1) % cpg == 0:  # the high-level step's last sub-step
                    high.process_env_step(t.high_reward, t.high_done, t.high_timeout, self._high_valid)
            low.compute_returns(t.obs)
            if high is not None:
                high.compute_returns(t.obs_high)
        return stats.totals()

    def step(self) -> IterationStats:
        start = time.perf_counter()
        if self.random_period is not None:
            self.random_period.start_iteration(self.iteration)
        for ppo, net in self._moving_floors:
            ppo.actor_critic.set_min_std(net.min_std_at(self.iteration, self.spec.train.iterations))
        try:
            acc = self.rollout()
            for learner in self.learners():  # multi-GPU: merge every rank's new samples (collective)
                if learner.obs_normalizer is not None and self.world_size > 1:
                    learner.obs_normalizer.all_reduce_stats()
            low_stats, high_stats = self.update()
        except GraphCaptureError as exc:
            raise RuntimeError(f"{exc}; train with --no-cuda-graph") from exc
        self.cost_scale = self.curriculum(self.cost_scale)
        self.env.set_cost_scale(self.cost_scale)
        diverged = self.env.take_diverged_count()  # the one host sync of the iteration
        if self.iteration % 10 == 0:
            self.env.world.check_overflow()
        steps = self.spec.train.rollout_steps
        n = self.env.num_envs * self.world_size  # every rank's worlds
        if self.world_size > 1:  # the logged numbers are those of all ranks' worlds: sums, and means of means
            acc = hd.sum_over_ranks({**acc, "diverged": torch.tensor(float(diverged), device=self.device)})
            diverged = int(acc.pop("diverged"))
            for key in ("reward", "terms", "track", "falls"):
                acc[key] = acc[key] / self.world_size
        self.iteration += 1
        self.env_steps += steps * n
        ended = max(float(acc["ended"]), 1.0)
        gait = acc["gait"] / acc["gait"].sum().clamp(min=1)
        return IterationStats(
            iteration=self.iteration,
            env_steps=self.env_steps,
            steps_per_s=steps * n / (time.perf_counter() - start),
            reward=float(acc["reward"]) / steps,
            episode_reward=float(acc["ended_return"]) / ended,
            episode_length=float(acc["ended_length"]) / ended * self.spec.timing.control_dt,
            tracking_error=float(acc["track"]) / steps,
            cost_scale=self.cost_scale,
            terms={name: float(v) / steps for name, v in zip(TERM_NAMES, acc["terms"])},
            gait_share={name: float(g) for name, g in zip(self.gait_names, gait)},
            low={k: float(v) for k, v in low_stats.items()},
            high={k: float(v) for k, v in high_stats.items()},
            diverged=diverged,
            falls=float(acc["falls"]) / steps,
        )

    def update(self) -> tuple[dict, dict]:
        """Both learners' PPO updates. Replayed as CUDA graphs on one GPU, the CPG policy's (small kernels that
        leave most of the card idle) runs on a side stream beside the low level's: independent parameters,
        storages and generators, so the numbers are those of one after the other."""
        with matmul_precision(self.spec.train.matmul_precision):
            return self._update()

    def _update(self) -> tuple[dict, dict]:
        if self.high is None:
            return self.low.update(), {}
        if self._side_stream is None:
            return self.low.update(), self.high.update()
        main = torch.cuda.current_stream(self.device)
        self._side_stream.wait_stream(main)  # the rollout that filled its storage
        with torch.cuda.stream(self._side_stream):
            high = self.high.launch_update()
        low = self.low.launch_update()
        main.wait_stream(self._side_stream)  # what follows on the main stream (the checks, the next rollout)
        return self.low.finish_update(low), self.high.finish_update(high)

    def learn(self, iterations: int, on_iteration: Callable[[IterationStats], None] | None = None) -> None:
        """Train until ``self.iteration == iterations``."""
        while self.iteration < iterations:
            stats = self.step()
            if on_iteration is not None:
                on_iteration(stats)

    # ------------------------------------------------------------------ checkpoints
    def _rank_state(self) -> dict:
        """What differs between ranks: the worlds, the episode counters, the learners' randomness."""
        return {
            "env": self.env.state_dict(),
            "episode": {"return": self.stats.ep_return.cpu(), "length": self.stats.ep_length.cpu()},
            "noise_states": [ppo.noise_state() for ppo in self.learners()],
            "random_period": self.random_period.state_dict() if self.random_period is not None else None,
        }

    def state_dict(self) -> dict:
        """The checkpoint payload. Multi-GPU: collective (call it on every rank); rank 0's state is the top
        level (the one-GPU format), the other ranks' in ``rank_states`` (on rank 0 only)."""
        others = None
        if self.world_size > 1:
            gathered = hd.gather_to_main(self._rank_state())
            others = gathered[1:] if gathered is not None else None
        return {
            "format": CHECKPOINT_FORMAT,
            "spec_yaml": dump_spec(self.spec),
            "spec_hash": self.spec.hash(),
            "compat_hash": self.spec.compat_hash(),
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "cost_scale": self.cost_scale,
            "num_envs": self.env.num_envs,
            "low": self.low.state_dict(),
            "high": self.high.state_dict() if self.high is not None else None,
            "env": self.env.state_dict(),
            "episode": {"return": self.stats.ep_return.cpu(), "length": self.stats.ep_length.cpu()},
            "random_period": self.random_period.state_dict() if self.random_period is not None else None,
            "world_size": self.world_size,
            "rank_states": others,
        }

    def save(self, path: Path) -> None:
        save_checkpoint(path, self.state_dict())

    def load(self, path: Path) -> None:
        # Onto the CPU: load_state_dict copies tensors to their module's device, and a generator's state
        # must stay a CPU ByteTensor, also for a run on a GPU.
        payload = load_checkpoint(path, map_location="cpu")
        try:
            self._load(path, payload)
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:  # e.g. a key or a tensor shape missing
            raise CheckpointError(f"{path}: checkpoint does not fit this run ({type(exc).__name__}: {exc})") from None

    def _load(self, path: Path, payload: dict) -> None:
        if payload["compat_hash"] != self.spec.compat_hash():
            raise CheckpointError(
                f"{path}: checkpoint was trained with another spec (hash {payload['spec_hash'][:12]}, "
                f"this spec {self.spec.hash()[:12]}); resume with the run's own spec.yaml"
            )
        self.low.load_state_dict(payload["low"])
        if self.high is not None:
            self.high.load_state_dict(payload["high"])
        self.iteration = payload["iteration"]
        self.env_steps = payload["env_steps"]
        self.cost_scale = payload["cost_scale"]
        self.env.set_cost_scale(self.cost_scale)
        # One-GPU checkpoints have neither key. On another number of GPUs only the learners, normalisers,
        # curriculum and counters carry over: every rank's worlds start afresh, and the generators loaded
        # above (rank 0's) are re-seeded on ranks > 0 so that no two ranks draw the same noise.
        if payload.get("world_size", 1) != self.world_size:
            if self.rank > 0:
                for level, ppo in enumerate(self.learners()):
                    ppo.generator.manual_seed(learner_seed(self.spec, self.rank, level))
            return
        own = payload if self.rank == 0 else payload["rank_states"][self.rank - 1]
        if self.rank > 0:
            for ppo, state in zip(self.learners(), own["noise_states"], strict=True):
                ppo.load_noise_state(state)
        same_envs = payload["num_envs"] == self.env.num_envs
        if self.random_period is not None and own.get("random_period") is not None:
            self.random_period.load_state_dict(own["random_period"])
        if same_envs:
            self.env.load_state_dict(own["env"])
            self.stats.ep_return.copy_(own["episode"]["return"])
            self.stats.ep_length.copy_(own["episode"]["length"])
