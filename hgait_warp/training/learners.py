"""The two PPO learners of a spec (paper §III-B): the local feedback policy, acting every low-level step,
and the CPG policy, acting every high-level step and outputting the CPG period itself (none for the
end-to-end controller). Only torch and the spec: the runner builds them beside its env, and
``tools/bench_update.py`` builds them alone to time their updates."""

from __future__ import annotations

import torch

from gaitspec import GaitSpec
from hgait_warp.gait.constants import gait_constants
from hgait_warp.ppo import PPO
from hgait_warp.ppo.ppo import GradReducer


def learner_seed(spec: GaitSpec, rank: int, level: int) -> int:
    """The seed of a learner's generator: seed + 2 rank + level (level 0 low, 1 high; rank 0: one GPU)."""
    return spec.seed + 2 * rank + level


def period_bounds(spec: GaitSpec) -> tuple[list[float], list[float]]:
    """The CPG policy's action bounds: the period range the env clamps its output to."""
    return [spec.cpg.period[0]], [spec.cpg.period[1]]


def make_learners(
    spec: GaitSpec,
    num_envs: int,
    device: torch.device | str,
    rank: int = 0,
    grad_reducer: GradReducer | None = None,
    cuda_graph: bool = False,
    compile_act: bool = False,
    compile_loss: bool = False,
) -> tuple[PPO, PPO | None]:
    """(low, high) for ``num_envs`` envs and a rollout of ``spec.train.rollout_steps`` low-level steps."""
    k, steps, critic = gait_constants(spec), spec.train.rollout_steps, spec.policy.critic_hidden
    # cpg.initial_amplitude: the amplitude output's bias (the rest zero); none at 0, as before it existed
    amplitude = spec.cpg.initial_amplitude
    low_bias = [amplitude] + [0.0] * (k.num_actions - 1) if k.hierarchical and amplitude else None
    # cpg.amplitude_std: the amplitude output's own initial std (the calves keep policy.low.init_std)
    amplitude_std, rest = spec.cpg.amplitude_std, spec.policy.low.init_std
    low_std = [amplitude_std] + [rest] * (k.num_actions - 1) if k.hierarchical and amplitude_std else None
    low = PPO.from_spec(
        spec.policy.low,
        critic,
        spec.ppo,
        num_envs,
        steps,
        k.num_obs_low,
        k.num_actions,
        device,
        output_bias=low_bias,
        init_std=low_std,
        grad_reducer=grad_reducer,
        seed=learner_seed(spec, rank, 0),
        cuda_graph=cuda_graph,
        compile_act=compile_act,
        compile_loss=compile_loss,
    )
    if not k.hierarchical:
        return low, None
    # Its output bias starts the period at the initial period.
    high = PPO.from_spec(
        spec.policy.high,
        critic,
        spec.high_ppo(),
        num_envs,
        steps // k.cpg_decimation,
        1,
        1,
        device,
        output_bias=[spec.cpg.initial_period],
        grad_reducer=grad_reducer,
        seed=learner_seed(spec, rank, 1),
        action_bounds=period_bounds(spec),
        cuda_graph=cuda_graph,
        compile_act=compile_act,
        compile_loss=compile_loss,
    )
    return low, high
