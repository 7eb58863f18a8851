"""The one loop that steps a GaitEnv with a two-level controller, and the evaluation window.

Training (``Runner.rollout``), ``hgait eval`` (``evaluate.rollout``) and ``hgait render``
(``render.record``) all step the same way: the high level acts every ``cpg_decimation`` steps (or a
held period takes its place), the low level acts every step, and the caller reads each step's
outcome from the env's buffers at the yield. Training's controller is its two learners (sampling,
recording what they did); evaluation's and rendering's a trained controller, deterministic, in the
evaluation window: no timeout and no command resampling inside it.

The loop branches on step indices only and reads nothing back to the host, so a CUDA graph can
capture it whole (the training rollout's graph does).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import torch

from gaitspec import GaitSpec


def evaluation_spec(spec: GaitSpec, steps: int) -> GaitSpec:
    """``spec`` with no timeout and no command resampling within ``steps`` control steps."""
    window = (steps + spec.timing.cpg_decimation) * spec.timing.control_dt
    timing = spec.timing.model_copy(update={"episode_length": window, "command_resample": window})
    return spec.model_copy(update={"timing": timing})


def play(
    env,
    controller,
    steps: int,
    *,
    period: torch.Tensor | None = None,
    command_schedule: Callable[[int], torch.Tensor] | None = None,
    perturb: Callable[[int, torch.Tensor], torch.Tensor] | None = None,
) -> Iterator[int]:
    """Step ``env`` ``steps`` times with ``controller`` (``act_high``, ``act_low``: observation in,
    action out); yields each step's index after it, with the env's buffers holding its outcome (read
    them then; under inference mode). A high-level step starts at every multiple of ``cpg_decimation``.

    ``period`` (N, 1) is held in place of the high level's choice; ``command_schedule(step)`` gives the
    commands of a step; ``perturb(step, action)`` returns the action the env takes."""
    t = env.torch
    cpg = env.cpg_decimation
    with torch.inference_mode():
        for step in range(steps):
            if command_schedule is not None:
                env.fix_command(command_schedule(step))
            if step % cpg == 0:
                if not env.hierarchical:
                    env.step_high()
                else:
                    env.step_high(period if period is not None else controller.act_high(t.obs_high))
            action = controller.act_low(t.obs)
            if perturb is not None:
                action = perturb(step, action)
            env.step(action)
            yield step
