"""Roll out a trained controller at fixed command velocities (and through a velocity sweep) and
record what the robot did; ``metrics.py`` turns the trajectories into the paper's numbers.

The controller is the exported TorchScript file (or a run folder holding one): its policies act on
the env's own observations, exactly as in training, but deterministically (the Gaussian means).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from gaitspec import GaitSpec
from gaitspec.io import spec_from_yaml
from hgait_warp.analysis.metrics import PAPER_COMMANDS
from hgait_warp.sim.play_loop import evaluation_spec, play
from hgait_warp.training.controller_file import ControllerFileError
from hgait_warp.training.export import load_controller


def default_envs_per_command(device: str) -> int:
    """Envs per command when none are asked for: a GPU runs hundreds in the time a CPU runs a few."""
    return 256 if device.startswith("cuda") else 8


class ControllerNotFound(Exception):
    pass


@dataclass
class Rollout:
    """What one evaluation run recorded, time first: (T, N) arrays, contacts (T, N, 4)."""

    command: np.ndarray
    velocity: np.ndarray  # forward base velocity, world x, m/s
    velocity_yz: np.ndarray  # |v_y| + |v_z| of the base, m/s: what c2's full error adds to the forward one
    power: np.ndarray  # Σ|τ·q̇| averaged over the control step, W
    period: np.ndarray  # CPG period, s (NaN for end-to-end)
    gait: np.ndarray
    contact: np.ndarray
    alive: np.ndarray  # False from the step an env fell on
    reward: np.ndarray  # the low-level reward of the step, at the rollout's cost scale k_c
    reward_terms: np.ndarray  # (T, N, 10): each cost term's share of it, −time_scale · w_m · c_m
    dt: float
    mass: float  # the simulated robot's, kg (for the cost of transport)

    def as_trajectory(self) -> dict:
        return {**vars(self), "gravity": 9.81}

    def worlds(self, start: int, stop: int) -> dict:
        """The trajectory of envs ``start:stop`` alone (``mass`` stays the rollout's mean)."""
        return {k: v[:, start:stop] if isinstance(v, np.ndarray) else v for k, v in self.as_trajectory().items()}


def resolve_controller(path: Path) -> Path:
    path = Path(path)
    if path.is_dir():
        path = path / "controller.pt"
    if not path.exists():
        raise ControllerNotFound(f"{path}: no such controller (give a run folder or its controller.pt)")
    return path


def load(path: Path, device: str) -> tuple[torch.jit.ScriptModule, GaitSpec]:
    try:
        controller, spec_yaml = load_controller(resolve_controller(path))
    except ControllerNotFound:
        raise
    except ControllerFileError as exc:  # a foreign file, or one that would run code
        raise ControllerNotFound(str(exc)) from None
    except Exception as exc:  # a spec.yaml inside it that does not validate
        raise ControllerNotFound(f"{path}: not an hgait controller ({type(exc).__name__})") from None
    return controller.to(device), spec_from_yaml(spec_yaml, source=f"{path}:spec.yaml")


def rollout(
    controller,
    spec: GaitSpec,
    commands: torch.Tensor | np.ndarray,
    seconds: float,
    device: str,
    command_schedule=None,
    perturb_seconds: float = 0.0,
    perturb_std: float = 0.3,
    seed: int = 0,
    period: float | torch.Tensor | None = None,
    cost_scale: float | None = None,
    on_step=None,
    per_world=None,
) -> Rollout:
    """Run ``len(commands)`` envs for ``seconds`` with each env's command held fixed (or given per step
    by ``command_schedule(step) -> tensor``). Falls end an env's record; it is not reused.

    The policies are deterministic and every env starts from the same pose, so envs with the same
    command would walk identically: for the first ``perturb_seconds`` Gaussian noise of
    ``perturb_std`` is added to the low-level actions (seeded), and the envs then differ as they
    would on a real robot — the spread of the measures over envs means something.

    ``period`` (s) holds the CPG period there instead of asking the high level: what the low level
    makes of a period it is given (a diagnostic of the hierarchy); an (N, 1) tensor is read at every CPG
    step, so that ``on_step`` may change it. ``cost_scale``: the curriculum's
    k_c for the recorded reward (default: its start, ``curriculum.k_c0``). ``on_step(done, steps)``
    hears of each control step recorded. ``per_world``: a ``Randomization`` per env that holds its robot
    and floor (within what ``spec.randomization`` switches on), for many conditions in one rollout."""
    from hgait_warp.sim.env import GaitEnv

    steps = int(round(seconds / spec.timing.control_dt))
    cpg = spec.timing.cpg_decimation
    steps -= steps % cpg
    spec = evaluation_spec(spec, steps)
    commands = torch.as_tensor(np.asarray(commands), dtype=torch.float32, device=device)
    n = commands.shape[0]
    env = GaitEnv(spec, n, device=device)
    if period is not None and not env.hierarchical:
        raise ValueError("--period: a fixed CPG period needs a hierarchical controller; this one is end_to_end")
    if isinstance(period, torch.Tensor):
        fixed_period = period
    else:
        fixed_period = None if period is None else torch.full((n, 1), float(period), device=device)
    env.fix_command(commands)
    if per_world is not None:
        env.world.domain.hold_per_world(per_world)
    if cost_scale is not None:
        env.set_cost_scale(cost_scale)
    env.reset()
    t, w = env.torch, env.world.torch
    k_c = float(env.torch.cost_scale[0])  # the weights of eased terms depend on it
    term_scale = -env.constants.time_scale * torch.tensor(env.constants.weights_at(k_c), device=device)
    rec = {
        name: torch.zeros((steps, n), device=device)
        for name in ("command", "velocity", "velocity_yz", "power", "period")
    }
    rec["gait"] = torch.zeros((steps, n), dtype=torch.int32, device=device)
    rec["contact"] = torch.zeros((steps, n, 4), dtype=torch.bool, device=device)
    rec["alive"] = torch.zeros((steps, n), dtype=torch.bool, device=device)
    rec["reward"] = torch.zeros((steps, n), device=device)
    rec["reward_terms"] = torch.zeros((steps, n, term_scale.numel()), device=device)
    alive = torch.ones(n, dtype=torch.bool, device=device)
    perturb_steps = int(round(perturb_seconds / spec.timing.control_dt))
    gen = torch.Generator(device=device).manual_seed(seed)
    contact_height = spec.costs.contact_height

    def perturb(step: int, action: torch.Tensor) -> torch.Tensor:
        if step < perturb_steps:
            return action + perturb_std * torch.randn(action.shape, generator=gen, device=device)
        return action

    for step in play(env, controller, steps, period=fixed_period, command_schedule=command_schedule, perturb=perturb):
        alive &= ~(t.done.bool() & ~t.timeout.bool())
        rec["command"][step] = t.command
        rec["velocity"][step] = w.lin_vel_w[:, 0]
        rec["velocity_yz"][step] = w.lin_vel_w[:, 1:].abs().sum(-1)
        rec["power"][step] = w.energy / spec.timing.control_dt
        rec["period"][step] = 2 * math.pi / t.freq if env.hierarchical else float("nan")
        rec["gait"][step] = t.gait if env.hierarchical else -1  # an end-to-end policy has no gait code
        rec["contact"][step] = (w.foot_contact != 0) & (w.foot_pos[..., 2] < contact_height)
        rec["alive"][step] = alive
        rec["reward"][step] = t.reward
        rec["reward_terms"][step] = t.terms * term_scale
        if on_step is not None:
            on_step(step + 1, steps)
    host = {k: v.cpu().numpy() for k, v in rec.items()}
    return Rollout(dt=spec.timing.control_dt, mass=env.world.domain.mean_mass(env.world.mjm), **host)


def evaluate(
    path: Path,
    device: str,
    commands=PAPER_COMMANDS,
    envs_per_command: int = 64,
    seconds: float = 8.0,
    warmup: float = 2.0,
    sweep_seconds: float = 12.0,
    period: float | None = None,
    condition=None,
    robustness: bool = False,
    on_condition=None,
    on_progress=None,
    spec_overrides=(),
) -> dict:
    """The eval result of one controller (the contract at the top of ``report.py``): per command
    velocity tracking error, power, COT, CPG period, falls and gait fidelity, plus a 0.3 → 1.5 m/s
    sweep and a contact trace per command. ``period``: see ``rollout`` (the sweep too).

    ``condition`` (a ``Randomization``, ``robustness.conditions``) is the robot and floor it runs on
    in place of the training randomisation: None is the nominal robot. ``robustness``: also the
    robustness curves (``robustness.curves``) at the same commands, under ``result["robustness"]``;
    ``on_condition(axis, value, row)`` hears of each condition as it is measured, and
    ``on_progress(part, done, steps)`` of each control step of the commands' and the sweep's rollouts.
    ``spec_overrides``: ``--set`` strings applied to the run's spec at inference (fields that leave the
    networks' inputs and outputs alone, e.g. ``cpg.amplitude_min=0.1``; tools/eval_overrides.py)."""
    from hgait_warp.analysis import metrics, velocity_sweep
    from hgait_warp.analysis import robustness as robust
    from hgait_warp.provenance import device_name, git_commit

    path = resolve_controller(path)
    controller, spec = load(path, device)
    if spec_overrides:
        from gaitspec.overrides import apply_overrides

        spec = apply_overrides(spec, spec_overrides)
    trained_randomization = spec.randomization
    spec = robust.under(spec, condition)
    cmds = np.repeat(np.asarray(commands, dtype=np.float32), envs_per_command)

    def heard(part: str):
        return None if on_progress is None else lambda done, steps: on_progress(part, done, steps)

    traj = rollout(
        controller, spec, cmds, seconds, device, perturb_seconds=warmup / 2, period=period, on_step=heard("commands")
    ).as_trajectory()
    warmup_steps = int(round(warmup / spec.timing.control_dt))
    per_command = metrics.summarize_spec_by_command(traj, warmup_steps, spec)
    result = {
        "controller": spec.name,
        "spec": spec.name,
        "controller_kind": spec.controller,
        "transition": spec.transition.mode,
        "seed": spec.seed,
        "per_command": per_command,
        "speed_power": metrics.speed_power_pairs(traj, warmup_steps),
        "gaits": metrics.spec_phase_vectors(spec) or {},
        "contacts": {
            f"{c:g} m/s": metrics.contact_trace(traj, env=i * envs_per_command, start=warmup_steps, steps=200)
            for i, c in enumerate(commands)
        },
    }
    if sweep_seconds > 0:
        sweep_envs = max(4, min(envs_per_command, 32))
        profile = velocity_sweep.sweep_profile(sweep_seconds)

        def ramp(step: int) -> float:
            return profile(step * spec.timing.control_dt)

        sweep = rollout(
            controller,
            spec,
            np.full(sweep_envs, velocity_sweep.SWEEP[0]),
            sweep_seconds,
            device,
            command_schedule=ramp,
            period=period,
            on_step=heard("sweep"),
        )
        result["sweep"] = velocity_sweep.sweep_trace(sweep.as_trajectory(), gait_names=spec.gait_names or None)
    if robustness:

        def measure(covering: GaitSpec, conds: list) -> list[list[dict]]:
            # the conditions' envs side by side, up to robust.MAX_WORLDS a rollout, summarised condition by condition
            n, out = len(cmds), []
            each = max(1, robust.MAX_WORLDS // n)
            for group in (conds[i : i + each] for i in range(0, len(conds), each)):
                run = rollout(
                    controller,
                    covering,
                    np.tile(cmds, len(group)),
                    seconds,
                    device,
                    perturb_seconds=warmup / 2,
                    period=period,
                    per_world=[c for c in group for _ in range(n)],
                )
                out += [
                    metrics.summarize_by_command(run.worlds(k * n, (k + 1) * n), warmup_steps)
                    for k in range(len(group))
                ]
            return out

        result["robustness"] = robust.curves(spec, measure, on_condition=on_condition)
    provenance_file = path.parent / "provenance.json"
    if provenance_file.exists():
        result["provenance"] = json.loads(provenance_file.read_text())
    result["evaluation"] = {  # how these numbers were made (the provenance above is the training's)
        "device": device_name(device),
        "commit": git_commit(),
        "envs_per_command": envs_per_command,
        "seconds": seconds,
        "warmup": warmup,
        "sweep_seconds": sweep_seconds,
        "fixed_period": period,
        "cpg_period_range": list(spec.cpg.period) if spec.controller == "hierarchical" else None,
        "randomization": spec.randomization.model_dump(mode="json") if spec.randomization.active else None,
        "trained_with_randomization": trained_randomization.active,
    }
    return metrics.summary_to_jsonable(result)
