"""The controller as one ONNX graph (``torch.onnx.export(dynamo=True)``): both normalisers, both
policies (their means) and the CPG logic of ``export.Controller.step``, with the CPG state as
explicit inputs and outputs, so a robot runs it with onnxruntime alone.

Graph (N robots; the batch is dynamic)::

    inputs : robot_obs (N, 26|34) f32, command (N,) f32,
             n (N,) i64, freq (N,) f64, psi (N,) f64, offset (N, 4) f64, gait (N,) i64
    outputs: targets (N, nj) f32 and the next n, freq, psi, offset, gait

Start every state input at zero: at ``n == 0`` the graph sets the phase offsets to the commanded
gait's (as ``initial_state`` does) and the high level's first period replaces ``freq``. Feed each
output state back as the next call's input. The model's ``metadata_props`` carry what a robot
needs around it: joint order, kp/kd, torque limits, action scale, the time steps, the spec hash and
the spec itself.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from gaitspec import GaitSpec
from gaitspec.io import dump_spec, spec_from_yaml
from hgait_warp.training.checkpoint import atomic_write_bytes
from hgait_warp.training.export import Controller

STATE = ("n", "freq", "psi", "offset", "gait")
INPUTS = ("robot_obs", "command", *STATE)
OUTPUTS = ("targets", *(f"{name}_next" for name in STATE))
OPSET = 18


def controller_from_file(path: Path) -> tuple[Controller, GaitSpec]:
    """The in-process (eager) ``Controller`` of an exported ``controller.pt`` and its spec, rebuilt
    from the file's tensors (``controller_file.py``: nothing in the file runs)."""
    from hgait_warp.training.controller_file import read_controller_module

    controller, spec_yaml = read_controller_module(Path(path))
    return controller, spec_from_yaml(spec_yaml, source=f"{path}:spec.yaml")


class ControllerGraph(nn.Module):
    """``Controller.step`` with its state as tensors in and out (the exported graph)."""

    def __init__(self, controller: Controller):
        super().__init__()
        self.controller = controller

    def forward(
        self, robot_obs: Tensor, command: Tensor, n: Tensor, freq: Tensor, psi: Tensor, offset: Tensor, gait: Tensor
    ) -> tuple[Tensor, ...]:
        c = self.controller
        code = c.gait_code(command)
        # n == 0: initial_state's values, whatever came in
        fresh = n == 0
        offset = torch.where(fresh.unsqueeze(1), c.phase_table[code], offset)
        freq = torch.where(fresh, torch.full_like(freq, (2.0 * math.pi) / c.period_init), freq)
        psi = torch.where(fresh, torch.zeros_like(psi), psi)
        gait = torch.where(fresh, code, gait)
        state = {"n": n, "freq": freq, "psi": psi, "offset": offset, "gait": gait}
        targets, new = c.step(robot_obs, command, state)
        return (targets, *(new[name] for name in STATE))


def zero_state(num: int, dtype=np.float64) -> dict[str, np.ndarray]:
    """The state inputs of a first call (numpy, for onnxruntime)."""
    return {
        "n": np.zeros(num, np.int64),
        "freq": np.zeros(num, dtype),
        "psi": np.zeros(num, dtype),
        "offset": np.zeros((num, 4), dtype),
        "gait": np.zeros(num, np.int64),
    }


def metadata(spec: GaitSpec, controller: Controller) -> dict[str, str]:
    from hgait_warp.sim import robot as laikago

    robot, timing = spec.robot, spec.timing
    return {
        "producer": "hgait",
        "spec_name": spec.name,
        "spec_hash": spec.hash(),
        "controller": spec.controller,
        "description": controller.metadata,
        "joint_names": json.dumps(laikago.joint_names(robot)),
        "nominal_joint_pos": json.dumps(laikago.nominal_joint_pos(robot).tolist()),
        "kp": repr(float(robot.kp)),
        "kd": repr(float(robot.kd)),
        "torque_limits": json.dumps(laikago.torque_limits(robot).tolist()),
        "action_scale": repr(float(robot.action_scale)),
        "sim_dt": repr(float(timing.sim_dt)),
        "control_dt": repr(float(timing.control_dt)),
        "cpg_dt": repr(float(timing.cpg_dt)),
        "gait_names": json.dumps(spec.gait_names),
        "inputs": json.dumps(list(INPUTS)),
        "outputs": json.dumps(list(OUTPUTS)),
        "state": "feed *_next back as the next call's inputs; start from zeros (n = 0)",
        "robot_obs": "base height, up axis (body), joint angles, linear velocity (body), angular velocity (body), joint velocities",
        "spec_yaml": dump_spec(spec),
    }


def export_onnx(controller: Controller, spec: GaitSpec, path: Path) -> Path:
    """Write ``controller`` as one ONNX graph with its metadata to ``path`` (atomically)."""
    import onnx

    graph = ControllerGraph(controller).eval()
    n = 2
    example = (
        torch.zeros(n, controller.low_norm.mean.shape[0] - _cpg_obs(controller), dtype=torch.float32),
        torch.full((n,), 0.5, dtype=torch.float32),
        *(torch.from_numpy(v) for v in zero_state(n).values()),
    )
    batch = torch.export.Dim("batch", min=1)
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # "torchvision is not installed" and other notes of the exporter
    with warnings.catch_warnings(), torch.no_grad(), _restore_level(quiet, level):
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            graph,
            example,
            input_names=list(INPUTS),
            output_names=list(OUTPUTS),
            opset_version=OPSET,
            dynamic_shapes=tuple({0: batch} for _ in INPUTS),
            dynamo=True,
            verbose=False,
        )
    model = program.model_proto
    _exact_float64_constants(model, controller)
    for key, value in metadata(spec, controller).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    buffer = io.BytesIO()
    onnx.save_model(model, buffer)
    atomic_write_bytes(Path(path), buffer.getvalue())
    return Path(path)


def _exact_float64_constants(model, controller: Controller) -> int:
    """The exporter writes a Python number in a float64 op as a float32 value cast to float64: 2π, π, dt
    and the transition's step lose digits, which moves the CPG phase and breaks the phase wrap's tie at
    ±π the other way. Put the exact numbers back (every float64 scalar constant that is one of them
    rounded to float32); returns how many were replaced."""
    from onnx import numpy_helper

    exact = [2.0 * math.pi, math.pi, controller.dt, controller.max_step, (2.0 * math.pi) / controller.period_init]
    rounded = {float(np.float32(sign * c)): sign * c for c in exact for sign in (1.0, -1.0)}
    tensors = list(model.graph.initializer) + [
        a.t for n in model.graph.node if n.op_type == "Constant" for a in n.attribute if a.name == "value"
    ]
    replaced = 0
    for t in tensors:
        if t.data_type != onnx_double() or int(np.prod(t.dims)) != 1:
            continue
        value = float(numpy_helper.to_array(t).reshape(()))
        if value in rounded and rounded[value] != value:
            t.CopyFrom(
                numpy_helper.from_array(np.array(rounded[value], dtype=np.float64).reshape(tuple(t.dims)), t.name)
            )
            replaced += 1
    return replaced


def onnx_double() -> int:
    import onnx

    return onnx.TensorProto.DOUBLE


@contextlib.contextmanager
def _restore_level(logger: logging.Logger, level: int):
    try:
        yield
    finally:
        logger.setLevel(level)


def _cpg_obs(controller: Controller) -> int:
    """Observation entries the controller adds to the robot's own (CPG part, or the command)."""
    if not controller.hierarchical:
        return 1
    return 1 + 4 + (controller.num_gaits if controller.one_hot else 0) + int(controller.low_observes_command)


def export_file(source: Path, out: Path, fmt: str = "onnx") -> Path:
    """Re-export an exported ``controller.pt`` as ONNX, or copy it as TorchScript (either only once
    the file has been read as a controller: ``ControllerFileError`` otherwise)."""
    controller, spec = controller_from_file(source)
    if fmt == "torchscript":
        atomic_write_bytes(Path(out), Path(source).read_bytes())
        return Path(out)
    return export_onnx(controller, spec, out)


class OnnxController:
    """An ONNX controller behind the TorchScript one's ``initial_state`` / ``step`` (torch tensors
    in and out), run by onnxruntime on the CPU: what ``hgait play controller.onnx`` drives."""

    def __init__(self, path: Path):
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.log_severity_level = 3
        self.path = Path(path)
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.meta = dict(self.session.get_modelmeta().custom_metadata_map)

    def spec(self) -> GaitSpec:
        return spec_from_yaml(self.meta["spec_yaml"], source=f"{self.path}:spec_yaml")

    def initial_state(self, command: Tensor) -> dict[str, Tensor]:
        return {k: torch.from_numpy(v) for k, v in zero_state(command.shape[0]).items()}

    def step(self, robot_obs: Tensor, command: Tensor, state: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        feed = {"robot_obs": robot_obs.numpy(), "command": command.numpy(), **{k: state[k].numpy() for k in STATE}}
        out = self.session.run(list(OUTPUTS), feed)
        return torch.from_numpy(out[0]), {k: torch.from_numpy(v) for k, v in zip(STATE, out[1:])}


def period(freq: np.ndarray) -> np.ndarray:
    """The CPG period of the ``freq`` state output, s."""
    return (2.0 * math.pi) / np.asarray(freq)
