"""ONNX export: onnxruntime runs the one-graph controller and matches the in-process controller,
for both shipped controllers and for a 12-DOF smooth-transition controller built here."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from gaitspec.io import load_spec, spec_from_yaml
from hgait_warp.sim import robot as R
from hgait_warp.training.export import Controller, Normalizer
from hgait_warp.training.onnx_export import (
    STATE,
    OnnxController,
    _cpg_obs,
    controller_from_file,
    export_onnx,
)

ROOT = Path(__file__).resolve().parents[1]
ATOL = 1e-5
STEPS = 300
SWITCH_AT = 137  # commands change mid-run (a gait switch, mid CPG window)


def _smooth_12dof():
    from hgait_warp.gait.constants import gait_constants
    from hgait_warp.ppo.modules import mlp

    spec = load_spec(ROOT / "specs" / "multigait-smooth.yaml")
    # hips actuated, and the low level observes the command (after its one-hot gait code)
    policy = {**spec.policy.model_dump(), "low_observes_command": True}
    spec = type(spec).model_validate(
        {**spec.model_dump(), "robot": {**spec.robot.model_dump(), "dof": 12}, "policy": policy}
    )
    k = gait_constants(spec)
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    low = mlp(k.num_obs_low, spec.policy.low.hidden, k.num_actions, spec.policy.low.activation, 1.0)
    high = mlp(1, spec.policy.high.hidden, 1, spec.policy.high.activation, 1.0)
    with torch.no_grad():
        high[-1].bias.fill_(0.4)  # periods inside the CPG range, not all at its clamp
    low_norm = Normalizer(torch.randn(k.num_obs_low, generator=g), 0.5 + torch.rand(k.num_obs_low, generator=g), 5.0)
    high_norm = Normalizer(torch.tensor([0.8]), torch.tensor([0.4]), 5.0)
    return Controller(k, low, low_norm, high, high_norm, "test").requires_grad_(False).eval(), spec


def _monotone_cpg():
    # the shipped multigait with its CPG policy replaced by a decreasing monotone net of random weights
    from hgait_warp.gait.constants import gait_constants
    from hgait_warp.ppo.modules import mlp

    controller, spec = controller_from_file(ROOT / "results" / "multigait" / "controller.pt")
    spec = type(spec).model_validate(
        {
            **spec.model_dump(),
            "policy": {**spec.policy.model_dump(), "high": {"hidden": [16], "monotone": "decreasing"}},
        }
    )
    torch.manual_seed(2)
    high = mlp(1, [16], 1, "leaky_relu", 1.0, monotone="decreasing")
    with torch.no_grad():
        high[-1].bias.fill_(0.6)
    k = gait_constants(spec)
    rebuilt = Controller(k, controller.low_actor, controller.low_norm, high, controller.high_norm, "test")
    return rebuilt.requires_grad_(False).eval(), spec


@pytest.fixture(scope="module", params=["multigait", "baseline", "smooth-12dof", "monotone-cpg"])
def exported(request, tmp_path_factory):
    if request.param == "smooth-12dof":
        controller, spec = _smooth_12dof()
    elif request.param == "monotone-cpg":
        controller, spec = _monotone_cpg()
    else:
        controller, spec = controller_from_file(ROOT / "results" / request.param / "controller.pt")
    path = export_onnx(controller, spec, tmp_path_factory.mktemp("onnx") / "controller.onnx")
    return request.param, controller, spec, path


def _inputs(controller: Controller, n: int, seed: int):
    """Robot observations spread around the normaliser's mean (what a walking robot feeds it)."""
    g = torch.Generator().manual_seed(seed)
    num = controller.low_norm.mean.shape[0] - _cpg_obs(controller)
    mean, std = controller.low_norm.mean[:num], controller.low_norm.std[:num]
    return [mean + std * torch.randn(n, num, generator=g) for _ in range(STEPS)]


def test_the_shipped_torchscript_and_the_rebuilt_module_agree():
    """The module the ONNX export traces (rebuilt from the file's tensors) runs as the shipped file's own
    TorchScript code does (torch.jit.load: our own file, trusted here)."""
    for run in ("multigait", "baseline"):
        path = ROOT / "results" / run / "controller.pt"
        scripted = torch.jit.load(str(path))
        eager, _ = controller_from_file(path)
        obs = _inputs(eager, 4, 0)
        cmd = torch.tensor([0.3, 0.7, 1.1, 1.5])
        s_state, e_state = scripted.initial_state(cmd), eager.initial_state(cmd)
        for x in obs[:50]:
            s_t, s_state = scripted.step(x, cmd, s_state)
            e_t, e_state = eager.step(x, cmd, e_state)
            torch.testing.assert_close(e_t, s_t, rtol=0, atol=1e-6)


def test_onnxruntime_matches_the_controller_step_by_step(exported):
    """Every step from the same state (the controller's): targets within 1e-5, the next state equal
    (the frequency to float32 rounding of the high level's period)."""
    name, controller, spec, path = exported
    ort = OnnxController(path)
    cmd = torch.tensor([0.3, 0.7, 1.1, 1.5, 0.45])
    state = controller.initial_state(cmd)
    worst = 0.0
    for i, x in enumerate(_inputs(controller, cmd.numel(), 1)):
        if i == SWITCH_AT:
            cmd = torch.tensor([1.4, 0.2, 0.6, 0.9, 1.2])
        feed = {k: v.clone() for k, v in state.items()}
        t_ref, state = controller.step(x, cmd, state)
        t_ort, s_ort = ort.step(x, cmd, feed)
        worst = max(worst, float((t_ref - t_ort).abs().max()))
        for k in ("n", "gait", "offset"):
            torch.testing.assert_close(s_ort[k], state[k], rtol=0, atol=1e-12 if k == "offset" else 0)
        torch.testing.assert_close(s_ort["freq"], state["freq"], rtol=2e-6, atol=0)
    assert worst <= ATOL, f"{name}: max |targets difference| {worst:.2e}"


def test_onnxruntime_free_running_from_zero_state(exported):
    """Its own state fed back from zeros over 300 steps: the controller's trajectory. The CPG phase
    integrates the frequency, so a float32 rounding difference of the period grows as t (end-to-end
    controllers have no such drift and stay within 1e-5)."""
    name, controller, spec, path = exported
    ort = OnnxController(path)
    cmd = torch.tensor([0.3, 0.7, 1.1, 1.5])
    ref_state, ort_state = controller.initial_state(cmd), ort.initial_state(cmd)
    for k in STATE:  # the graph's n == 0 step sets initial_state's values
        ort_state[k].zero_()
    worst = 0.0
    for i, x in enumerate(_inputs(controller, 4, 2)):
        t_ref, ref_state = controller.step(x, cmd, ref_state)
        t_ort, ort_state = ort.step(x, cmd, ort_state)
        worst = max(worst, float((t_ref - t_ort).abs().max()))
    bound = ATOL if not controller.hierarchical else 1e-4
    assert worst <= bound, f"{name}: max |targets difference| {worst:.2e} free-running"
    torch.testing.assert_close(ort_state["n"], ref_state["n"], rtol=0, atol=0)


def test_metadata_and_dynamic_batch(exported):
    name, controller, spec, path = exported
    model = onnx.load(str(path))
    meta = {p.key: p.value for p in model.metadata_props}
    assert json.loads(meta["joint_names"]) == R.joint_names(spec.robot)
    assert float(meta["kp"]) == spec.robot.kp and float(meta["kd"]) == spec.robot.kd
    assert float(meta["action_scale"]) == spec.robot.action_scale
    assert float(meta["control_dt"]) == spec.timing.control_dt and float(meta["sim_dt"]) == spec.timing.sim_dt
    assert json.loads(meta["torque_limits"]) == R.torque_limits(spec.robot).tolist()
    assert meta["spec_hash"] == spec.hash()
    assert spec_from_yaml(meta["spec_yaml"]) == spec
    assert [i.name for i in model.graph.input][:2] == ["robot_obs", "command"]
    ort = OnnxController(path)
    for n in (1, 3):
        cmd = torch.full((n,), 0.6)
        targets, state = ort.step(_inputs(controller, n, 3)[0], cmd, ort.initial_state(cmd))
        assert targets.shape == (n, len(R.joint_names(spec.robot))) and state["n"].tolist() == [1] * n


def test_cli_export_onnx_and_refuses_to_overwrite(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = tmp_path / "baseline.onnx"
    cmd = [
        sys.executable,
        "-m",
        "cli",
        "export",
        str(ROOT / "results" / "baseline"),
        "--format",
        "onnx",
        "--out",
        str(out),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert OnnxController(out).spec().name == "baseline"
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert again.returncode == 2 and "--force" in again.stderr and "Traceback" not in again.stderr
    ts = tmp_path / "c.pt"
    done = subprocess.run(
        cmd[:5] + ["--format", "torchscript", "--out", str(ts)], capture_output=True, text=True, env=env
    )
    assert done.returncode == 0 and ts.read_bytes() == (ROOT / "results" / "baseline" / "controller.pt").read_bytes()
    bad = subprocess.run(cmd[:5] + ["--format", "tflite"], capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "--format" in bad.stderr


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_cli_export_refuses_a_file_that_is_not_a_controller(tmp_path, fmt):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    foreign = tmp_path / "controller.pt"
    foreign.write_bytes(b"not a zip archive")
    out = tmp_path / "out.bin"
    cmd = [sys.executable, "-m", "cli", "export", str(foreign), "--format", fmt, "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 2 and "not an hgait controller" in " ".join(done.stderr.split()), done.stderr[-2000:]
    assert "Traceback" not in done.stderr and not out.exists()


def test_play_drives_the_onnx_controller_like_the_torchscript_one(exported):
    name, controller, spec, path = exported
    if name != "multigait":
        pytest.skip("one shipped controller is enough")
    from hgait_warp.analysis import play as pl

    onnx_ctrl, onnx_spec, _ = pl.load(path)
    assert onnx_spec == spec
    a = pl.rollout(pl.Player(controller, spec), 0.9, 1.0)
    b = pl.rollout(pl.Player(onnx_ctrl, onnx_spec), 0.9, 1.0)
    assert a["alive"].all() and b["alive"].all()
    np.testing.assert_allclose(b["velocity"], a["velocity"], atol=1e-3)
    np.testing.assert_allclose(b["period"], a["period"], rtol=1e-5)


def test_training_writes_the_onnx_controller_unless_told_not_to(tmp_path):
    from typer.testing import CliRunner

    from cli.main import app

    spec = tmp_path / "trot.yaml"
    spec.write_text((ROOT / "specs" / "trot.yaml").read_text())
    args = ["train", str(spec), "--device", "cpu", "--num-envs", "4", "--iterations", "1", "--no-tensorboard"]
    default = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "a")], env={"HGAIT_ONNX": None})
    assert default.exit_code == 0, default.output
    assert OnnxController(tmp_path / "a" / "controller.onnx").spec().name == "trot"
    skipped = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "b"), "--no-onnx"], env={"HGAIT_ONNX": "1"})
    assert skipped.exit_code == 0, skipped.output
    assert (tmp_path / "b" / "controller.pt").is_file() and not (tmp_path / "b" / "controller.onnx").exists()
