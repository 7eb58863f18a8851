"""Reliability and security, round 2 (issue 22): loads that cannot run code, one writer per run folder,
spec ranges the kernels hold, diverged overflows, resume with another env count, signals during the
export. Numeric options, output paths, run folders and the library's train(): test_reliability_options.py.

Each test names, in a comment, the protection it checks: without it the test fails.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
import torch

from gaitspec.io import save_spec
from hgait_warp.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from tests.test_reliability import PROC_ENV, ROOT, SPECS, make_spec, tiny

RESULTS = ROOT / "results"


@pytest.fixture(scope="module")
def cli():
    from typer.testing import CliRunner

    from cli.main import app

    def invoke(*args):
        return CliRunner().invoke(app, [str(a) for a in args])

    return invoke


class _MakesAFile:
    """A pickle payload that creates ``path`` when unpickled by a loader that runs code."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _spec_file(tmp_path: Path, spec=None) -> Path:
    path = tmp_path / "trot-tiny.yaml"
    save_spec(spec or tiny("trot"), path)
    return path


# --------------------------------------------------------------------------- 1. loads never run code
def test_a_checkpoint_whose_pickle_runs_code_is_refused_and_runs_nothing(cli, tmp_path):
    # Protection: load_checkpoint's torch.load(weights_only=True) with only NumPy's array types allowed.
    # With weights_only=False (before) the resume unpickles the payload and creates the file.
    marker = tmp_path / "created-by-the-checkpoint"
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    spec_file = _spec_file(tmp_path)
    save_spec(tiny("trot"), run / "spec.yaml")
    save_checkpoint(
        run / "checkpoints" / "latest.pt", {"format": "hgait-checkpoint-1", "iteration": 3, "x": _MakesAFile(marker)}
    )
    with pytest.raises(CheckpointError, match="refused to load"):
        load_checkpoint(run / "checkpoints" / "latest.pt")
    result = cli("train", spec_file, "--device", "cpu", "--resume", run)
    assert result.exit_code == 2, result.output
    assert "refused to load" in " ".join(result.output.split()) and "Traceback" not in result.output
    assert not marker.exists()


def test_a_checkpoint_of_tensors_numbers_and_arrays_still_loads(tmp_path):
    # Protection: SAFE_GLOBALS admits the env state's NumPy arrays (a real checkpoint holds them); without
    # them every resume is refused.
    import numpy as np

    payload = {
        "format": "hgait-checkpoint-1",
        "t": torch.arange(3),
        "a": np.arange(4, dtype=np.int32),
        "f": np.ones((2, 2), dtype=np.float32),
        "n": [1, 2.5, "x", None, True],
    }
    save_checkpoint(tmp_path / "c.pt", payload)
    back = load_checkpoint(tmp_path / "c.pt")
    assert torch.equal(back["t"], payload["t"]) and np.array_equal(back["a"], payload["a"])
    assert back["f"].dtype == np.float32 and back["n"] == payload["n"]
    objects = {**payload, "o": np.array([1, "x"], dtype=object)}
    save_checkpoint(tmp_path / "o.pt", objects)
    with pytest.raises(CheckpointError, match="refused to load"):
        load_checkpoint(tmp_path / "o.pt")


def _evil_controller(source: Path, target: Path, marker: Path) -> Path:
    """``source`` with its data.pkl replaced by a pickle that creates ``marker``."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name.endswith("/data.pkl"):
                data = pickle.dumps(_MakesAFile(marker), protocol=2)
            dst.writestr(name, data)
    return target


@pytest.mark.parametrize("command", ["eval", "render"])
def test_a_controller_whose_pickle_runs_code_is_refused_and_runs_nothing(cli, tmp_path, command):
    # Protection: controller_file.read_controller (an unpickler that admits module records and tensors
    # only, and this package's code instead of the file's TorchScript). torch.jit.load (before) creates it.
    marker = tmp_path / "created-by-the-controller"
    run = tmp_path / "run"
    run.mkdir()
    _evil_controller(RESULTS / "trot" / "controller.pt", run / "controller.pt", marker)
    result = cli(command, run, "--device", "cpu")
    assert result.exit_code == 2, result.output
    assert "refused to load" in " ".join(result.output.split()), result.output
    assert not marker.exists()


@pytest.mark.parametrize("name", ["multigait", "baseline", "multigait-smooth"])
def test_a_controller_read_safely_acts_as_torch_jit_load_of_the_same_file(name):
    # Protection: read_controller rebuilds the exported controller exactly (architecture, normalisers,
    # constants from the file's spec); the reference is TorchScript's own load of our shipped file.
    from hgait_warp.training.export import load_controller

    path = RESULTS / name / "controller.pt"
    safe, spec_yaml = load_controller(path)
    ref = torch.jit.load(str(path))
    assert f"name: {name}" in spec_yaml
    gen = torch.Generator().manual_seed(0)
    command = torch.linspace(0.2, 1.6, 9)
    nobs = 26 if "dof: 12" not in spec_yaml else 34
    s_safe, s_ref = safe.initial_state(command), ref.initial_state(command)
    for _ in range(15):
        obs = torch.randn(9, nobs, generator=gen)
        a_safe, s_safe = safe.step(obs, command, s_safe)
        a_ref, s_ref = ref.step(obs, command, s_ref)
        assert torch.equal(a_safe, a_ref)
    assert safe.metadata == ref.metadata


# --------------------------------------------------------------------------- 2. one writer per run folder
def test_a_second_writer_of_a_run_folder_is_refused_and_changes_nothing(cli, tmp_path):
    # Protection: prepare_run_dir's RunLock (an flock on the folder), taken before anything in the folder
    # changes. Without it --force deletes the first writer's files under it, and a second --resume is accepted.
    from hgait_warp.training.run_lock import RunLock

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "metrics.jsonl").write_text('{"iteration": 1}\n')
    (run / "checkpoints" / "model_000100.pt").write_bytes(b"the first writer's")
    spec_file = _spec_file(tmp_path)
    before = {p.name: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    held = RunLock(run)  # the first writer (flock: another open file description conflicts, in-process too)
    try:
        result = cli(
            "train", spec_file, "--device", "cpu", "--num-envs", "4", "--iterations", "1", "--out", run, "--force"
        )
        assert result.exit_code == 2, result.output
        assert "another hgait process" in " ".join(result.output.split()) and f"pid {os.getpid()}" in result.output
        after = {p.name: p.read_bytes() for p in run.rglob("*") if p.is_file()}
        assert after == before
    finally:
        held.release()


def test_the_lock_dies_with_its_process(tmp_path):
    # Protection: an flock, not a pid file: a writer killed with SIGKILL leaves no stale lock.
    from hgait_warp.training.run_lock import RunLock
    from hgait_warp.training.train import RunDirLocked, _lock

    run = tmp_path / "run"
    run.mkdir()
    code = "import sys, time; from hgait_warp.training.run_lock import RunLock; lock = RunLock(sys.argv[1]); print('held', flush=True); time.sleep(60)"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(run)], cwd=ROOT, env=PROC_ENV, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(RunDirLocked, match=f"pid {proc.pid}"):
            _lock(run)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    RunLock(run).release()  # free again once its holder is gone


# --------------------------------------------------------------------------- 3. spec ranges the kernels hold
@pytest.mark.parametrize(
    "extra, where",
    [
        ("timing: {episode_length: 30000000}", "timing.episode_length"),  # 3e9 control steps: int32 overflows
        (
            (
                "timing: {sim_dt: 1.0e-300, control_dt: 1.0e-300, cpg_dt: 1.0e-300, episode_length: 1.0e-300, "
                "command_resample: 1.0e-300}"
            ),
            "timing.sim_dt",
        ),  # 0.0 in float32
        ("timing: {sim_dt: 1.0e-7, control_dt: 0.01}", "timing.sim_dt"),  # a step MuJoCo Warp's float32 loses
        ("robot: {kp: 1.0e39}", "robot.kp"),  # inf in float32
        ("costs: {time_scale: 1.0e-40}", "costs.time_scale"),
        ("gaits: {trot: {phase: [1.0e39, 0, 0, 0]}}", "gaits.trot.phase"),
        ("sim: {nconmax: 65536}\ntrain: {num_envs: 1048576}", "sim.nconmax"),  # 2^36 contacts: int32 indices overflow
    ],
)
def test_spec_numbers_the_kernels_cannot_hold_are_refused_with_the_field(extra, where):
    # Protection: gaitspec/fields.py's float32 range (Finite, Positive), Timing's MIN_SIM_DT and
    # int32 step counts, GaitSpec's sim-size check. Without them these validate (and overflow in the kernels).
    from gaitspec.io import SpecError, spec_from_yaml

    gaits = "" if extra.startswith("gaits:") else "gaits: {trot: {phase: [pi, 0, 0, pi]}}\n"
    text = "name: t\n" + gaits + extra + "\n"
    with pytest.raises(SpecError) as err:
        spec_from_yaml(text)
    assert where in str(err.value), str(err.value)


def test_range_checks_keep_every_shipped_spec_and_its_hash():
    from gaitspec.io import load_spec

    for path in sorted(SPECS.glob("*.yaml")):
        spec = load_spec(path)
        assert spec.sim.njmax is None and "sim" not in spec.model_dump(mode="json", exclude=spec._unset_since_v1())
    provenance = json.loads((RESULTS / "multigait" / "provenance.json").read_text())
    assert load_spec(RESULTS / "multigait" / "spec.yaml").hash() == provenance["spec_hash"]


# --------------------------------------------------------------------------- 4. overflow of a diverging world
@pytest.mark.slow
def test_a_world_over_njmax_is_flagged_diverged_alone_and_training_goes_on():
    # Protection: record_overflow flags a world whose constraint rows overflowed as diverged (so the env
    # resets and counts it) and check_overflow stops only where njmax cannot hold the robot standing.
    # Before: nothing was flagged and check_overflow raised for any overflow.
    import math

    from hgait_warp.sim.sizing import standing_rows
    from hgait_warp.sim.world import LaikagoWorld

    spec = make_spec("trot")
    world = LaikagoWorld(spec, 2, njmax=16)
    assert standing_rows(world.mjm) == 16
    world.torch.qpos[0, 3:7] = torch.tensor([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])  # tipped over
    flagged = []
    for _ in range(40):
        world.simulate()
        world.update_state()
        flagged.append(tuple(world.torch.diverged.tolist()))
    stats = world.overflow_stats()
    assert stats["max_nefc"] > 16 and stats["worlds_over_njmax"] >= 1
    assert (1, 0) in flagged and all(w1 == 0 for _, w1 in flagged)  # the fallen world, never the standing one
    world.check_overflow()  # handled as divergence: does not raise


@pytest.mark.slow
def test_a_contact_pool_overflow_resets_every_world_instead_of_stopping():
    import math

    from hgait_warp.sim.world import LaikagoWorld

    world = LaikagoWorld(make_spec("trot"), 2, nconmax=4)  # room for both robots standing, not one lying
    world.torch.qpos[0, 3:7] = torch.tensor([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])
    flagged = []
    for _ in range(40):
        world.simulate()
        world.update_state()
        flagged.append(tuple(world.torch.diverged.tolist()))
    assert world.overflow_stats()["contact_pool_overflows"] >= 1
    assert (1, 1) in flagged
    world.check_overflow()


@pytest.mark.slow
def test_training_with_diverging_worlds_resets_and_counts_them(cli, tmp_path):
    # The case: PD gains and torque limits that blow every world up. Before: training stopped with
    # a constraint-buffer overflow ("construct LaikagoWorld(..., njmax=144)").
    spec_file = _spec_file(tmp_path, tiny("trot"))
    run = tmp_path / "run"
    result = cli(
        "train",
        spec_file,
        "--device",
        "cpu",
        "--num-envs",
        "4",
        "--iterations",
        "2",
        "--no-tensorboard",
        "--out",
        run,
        "--set",
        "robot.kp=1e5",
        *[f"--set=robot.torque_limit.{j}=1e5" for j in ("hip", "thigh", "calf")],
    )
    assert result.exit_code == 0, result.output
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(r["train/diverged_worlds"] > 0 for r in rows)


@pytest.mark.slow
def test_njmax_and_nconmax_are_spec_fields_the_world_uses():
    from hgait_warp.sim.world import LaikagoWorld

    spec = make_spec("trot", sim={"njmax": 64, "nconmax": 8})
    assert spec.hash() != make_spec("trot").hash()  # a non-default size is part of the experiment's record
    world = LaikagoWorld(spec, 2)
    assert (world.njmax, world.nconmax, world.naconmax) == (64, 8, 16)


# --------------------------------------------------------------------------- 5. resume with another env count
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished tiny run (4 envs, 1 iteration), copied by the tests that change it."""
    from hgait_warp.training.train import train

    run = tmp_path_factory.mktemp("round2") / "run"
    train(tiny("trot"), run, device="cpu", tensorboard=False)
    return run


@pytest.mark.slow
def test_resume_with_another_env_count(finished_run, tmp_path):
    # Protection: PPO.load_noise_state draws afresh when the held-noise buffer's env count differs.
    # Before: "The size of tensor a (8) must match the size of tensor b (4)".
    from hgait_warp.training.train import train

    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    result = train(
        tiny("trot"), run, device="cpu", resume=True, tensorboard=False, export=False, num_envs=8, iterations=2
    )
    assert result.iterations == 2
    payload = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert payload["num_envs"] == 8 and payload["iteration"] == 2
    assert payload["low"]["noise"].shape[0] == 8


@pytest.mark.slow
def test_a_second_resume_of_a_run_being_written_is_refused(cli, finished_run, tmp_path):
    # The case: --resume of a run that is still training (its writer holds the lock).
    from hgait_warp.training.run_lock import RunLock

    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    before = (run / "metrics.jsonl").read_bytes()
    held = RunLock(run)
    try:
        result = cli("train", run / "spec.yaml", "--device", "cpu", "--resume", run, "--iterations", "2")
        assert result.exit_code == 2, result.output
        assert "another hgait process" in " ".join(result.output.split())
        assert (run / "metrics.jsonl").read_bytes() == before
    finally:
        held.release()


# --------------------------------------------------------------------------- 6. signals during the export
def _signal_during_export(monkeypatch, signals: int):
    """export_controller, with ``signals`` SIGINTs sent to this process as it starts (Ctrl-C pressed then)."""
    from hgait_warp.training import export

    real = export.export_controller

    def export_with_ctrl_c(*args, **kwargs):
        for _ in range(signals):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # delivered before the export goes on
        return real(*args, **kwargs)

    monkeypatch.setattr(export, "export_controller", export_with_ctrl_c)


@pytest.mark.slow
def test_ctrl_c_during_the_export_waits_for_the_controller_and_provenance(cli, monkeypatch, tmp_path):
    # Protection: train()'s handlers stay installed through the final checkpoint, the export and the
    # provenance (a signal there is noted, not raised). Before: the KeyboardInterrupt cut the export short
    # (no controller.pt, no provenance.json) and the CLI said "nothing was saved".
    _signal_during_export(monkeypatch, 2)
    run = tmp_path / "run"
    result = cli(
        "train",
        _spec_file(tmp_path),
        "--device",
        "cpu",
        "--num-envs",
        "4",
        "--iterations",
        "1",
        "--no-tensorboard",
        "--out",
        run,
    )
    out = " ".join(result.output.split())
    assert "nothing was saved" not in out and "Traceback" not in out
    assert result.exit_code == 0, out
    assert "saving the checkpoint and the controller first" in out
    assert (run / "controller.pt").is_file()
    assert json.loads((run / "provenance.json").read_text())["iterations"] == 1
    assert load_checkpoint(run / "checkpoints" / "latest.pt")["iteration"] == 1
