"""Export a trained controller to one self-contained TorchScript file.

The file holds both policies (deterministic: the Gaussian means), their observation normalisers and
the CPG logic — gait selection by band, the transition, the synchronizer, the CPG signal and the
joint targets — so it runs on a robot or in another simulator with only torch. Its ``step`` does on
one robot state what the training env's kernels do (docs/equations.md); ``act_low`` / ``act_high``
expose the two policies alone.
"""

from __future__ import annotations

import copy
import io
import math
from pathlib import Path

import torch
from torch import Tensor, nn

from gaitspec.io import dump_spec
from hgait_warp.gait.constants import GaitConstants
from hgait_warp.training.checkpoint import atomic_write_bytes


class Normalizer(nn.Module):
    def __init__(self, mean: Tensor, std: Tensor, clip: float):
        super().__init__()
        self.register_buffer("mean", mean.detach().float().clone())
        self.register_buffer("std", std.detach().float().clone())
        self.clip = clip

    def forward(self, x: Tensor) -> Tensor:
        return torch.clamp((x - self.mean) / self.std, -self.clip, self.clip)


class Controller(nn.Module):
    def __init__(
        self,
        k: GaitConstants,
        low_actor: nn.Module,
        low_norm: Normalizer,
        high_actor: nn.Module | None,
        high_norm: Normalizer | None,
        metadata: str,
    ):
        super().__init__()
        self.low_actor = low_actor
        self.low_norm = low_norm
        self.hierarchical = k.hierarchical
        # An end-to-end controller has no high level; identity stand-ins keep the script typed.
        self.high_actor = high_actor if high_actor is not None else nn.Identity()
        self.high_norm = high_norm if high_norm is not None else nn.Identity()
        self.register_buffer("phase_table", torch.tensor(k.phase_table, dtype=torch.float64))
        self.register_buffer("band_hi", torch.tensor(k.band_hi, dtype=torch.float32))
        self.register_buffer("band_code", torch.tensor(k.band_code, dtype=torch.long))
        self.register_buffer("q0", torch.tensor(k.q0, dtype=torch.float32))
        self.nj = k.nj
        self.num_gaits = k.num_gaits
        self.one_hot = k.hierarchical and k.num_gaits > 1
        self.low_observes_command = k.low_observes_command
        self.scale = k.action_scale
        self.period_lo, self.period_hi, self.period_init = k.period_lo, k.period_hi, k.period_init
        self.dt = k.control_dt
        self.cpg_decimation = k.cpg_decimation
        self.smooth = k.smooth
        self.max_step = k.phase_rate_step
        self.amplitude_mode = k.amplitude
        self.amplitude_min = k.amplitude_min
        self.metadata = metadata

    @torch.jit.export
    def act_low(self, obs: Tensor) -> Tensor:
        """Raw low-level action (the policy mean) from the full low-level observation."""
        return self.low_actor(self.low_norm(obs))

    @torch.jit.export
    def act_high(self, command: Tensor) -> Tensor:
        """CPG period (N, 1) chosen by the high level for command velocities (N, 1)."""
        return torch.clamp(self.high_actor(self.high_norm(command)), self.period_lo, self.period_hi)

    @torch.jit.export
    def initial_state(self, command: Tensor) -> dict[str, Tensor]:
        code = self.gait_code(command)
        n = command.shape[0]
        return {
            "n": torch.zeros(n, dtype=torch.long, device=command.device),
            "freq": torch.full((n,), (2.0 * math.pi) / self.period_init, dtype=torch.float64, device=command.device),
            "psi": torch.zeros(n, dtype=torch.float64, device=command.device),
            "offset": self.phase_table[code].clone(),
            "gait": code,
        }

    @torch.jit.export
    def gait_code(self, command: Tensor) -> Tensor:
        band = (command.unsqueeze(1) > self.band_hi[:-1].unsqueeze(0)).sum(1)
        return self.band_code[band]

    def _amplitude(self, x: Tensor) -> Tensor:
        if self.amplitude_mode == 0:
            amp = torch.relu(x)
        elif self.amplitude_mode == 1:
            amp = torch.abs(x)
        else:
            amp = nn.functional.softplus(x)
        return amp.clamp_min(self.amplitude_min)

    @torch.jit.export
    def step(self, robot_obs: Tensor, command: Tensor, state: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        """Joint targets (N, nj) for robot observations (N, 26 or 34) and commands (N,)."""
        if not self.hierarchical:
            action = self.act_low(torch.cat([robot_obs, command.unsqueeze(1)], 1))
            targets = self.q0 + self.scale * action
            return targets, {
                "n": state["n"] + 1,
                "freq": state["freq"],
                "psi": state["psi"],
                "offset": state["offset"],
                "gait": state["gait"],
            }
        n, freq, psi, offset, gait = state["n"], state["freq"], state["psi"], state["offset"], state["gait"]
        t = n.double() * self.dt
        # synchronizer, when the high level acts
        due = n % self.cpg_decimation == 0
        period = self.act_high(command.unsqueeze(1)).squeeze(1)
        freq_new = ((2.0 * math.pi) / period).double()
        psi = torch.where(due, torch.remainder(psi + (freq - freq_new) * t, (2.0 * math.pi)), psi)
        freq = torch.where(due, freq_new, freq)
        # gait selection and transition
        code = self.gait_code(command)
        target = self.phase_table[code]
        if self.smooth:
            delta = target - offset
            delta = delta - (2.0 * math.pi) * torch.ceil((delta - math.pi) / (2.0 * math.pi))
            offset = offset + torch.clamp(delta, -self.max_step, self.max_step)
        else:
            offset = torch.where((code != gait).unsqueeze(1), target, offset)
        theta = torch.remainder((freq * t + psi).unsqueeze(1) + offset, (2.0 * math.pi))
        parts = [robot_obs, ((2.0 * math.pi) / freq).float().unsqueeze(1), (theta / (2.0 * math.pi)).float()]
        if self.one_hot:
            parts.append(nn.functional.one_hot(code, self.num_gaits).float())
        if self.low_observes_command:
            parts.append(command.float().unsqueeze(1))
        action = self.act_low(torch.cat(parts, 1))
        amp = self._amplitude(action[:, 0:1])
        sin = torch.sin(theta).float()
        per_leg = self.nj // 4
        targets = self.q0.repeat(robot_obs.shape[0], 1).view(-1, 4, per_leg).clone()
        targets[:, :, per_leg - 2] += self.scale * amp * sin
        targets[:, :, per_leg - 1] += self.scale * action[:, 1:5]
        if per_leg == 3:
            targets[:, :, 0] += self.scale * action[:, 5:9]
        new_state = {"n": n + 1, "freq": freq, "psi": psi, "offset": offset, "gait": code}
        return targets.view(-1, self.nj), new_state


def _actor_and_normalizer(learner) -> tuple[nn.Module, Normalizer]:
    norm = learner.obs_normalizer
    mean, std = norm.applied()
    return (
        _copy_module(learner.actor_critic.actor),
        Normalizer(mean, std + norm.eps, float(norm.clip)),  # exactly what forward() divides by
    )


def _copy_module(module: nn.Module) -> nn.Module:
    return copy.deepcopy(module).cpu().eval()


def export_controller(runner, path: Path, metadata: str = "") -> Path:
    """Write the runner's controller as TorchScript to ``path`` (CPU tensors) and return the path."""
    low_actor, low_norm = _actor_and_normalizer(runner.low)
    high_actor = high_norm = None
    if runner.high is not None:
        high_actor, high_norm = _actor_and_normalizer(runner.high)
    meta = metadata or f"hgait controller · spec {runner.spec.name} · {runner.spec.hash()[:12]} · it {runner.iteration}"
    controller = Controller(
        runner.env.constants,
        low_actor,
        low_norm.cpu(),
        high_actor,
        high_norm.cpu() if high_norm is not None else None,
        meta,
    )
    # A controller only runs forward: without requires_grad its calls build no autograd graph, and the
    # TorchScript executor, once it has profiled calls made with grad enabled, does not fail on
    # inference-mode inputs later ("Inference tensors cannot be saved for backward").
    controller.requires_grad_(False)
    scripted = torch.jit.script(controller.eval())
    buffer = io.BytesIO()
    torch.jit.save(scripted, buffer, _extra_files={"spec.yaml": _spec_yaml(runner.spec)})
    atomic_write_bytes(Path(path), buffer.getvalue())
    return Path(path)


def _spec_yaml(spec) -> str:
    return dump_spec(spec)


def load_controller(path: Path) -> tuple[torch.jit.ScriptModule, str]:
    """The scripted controller and the spec YAML it was trained with: rebuilt from the file's tensors,
    never ``torch.jit.load`` (which can run code from the file; see controller_file.py)."""
    from hgait_warp.training.controller_file import read_controller

    return read_controller(Path(path))


def export_onnx_beside(path: Path) -> Path | None:
    """Write ``controller.onnx`` beside an exported ``controller.pt`` (``onnx_export.py``). The ONNX
    file is an extra: if it cannot be made, a warning says why and the run keeps its controller.pt."""
    import warnings

    from hgait_warp.training.onnx_export import export_file

    target = Path(path).with_suffix(".onnx")
    try:
        return export_file(Path(path), target, "onnx")
    except Exception as exc:  # noqa: BLE001 - any exporter failure; the TorchScript file is written
        warnings.warn(
            f"{target}: ONNX export failed ({type(exc).__name__}: {exc}); controller.pt is complete", stacklevel=2
        )
        return None
