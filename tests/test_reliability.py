"""Reliability (issue 8): bad input, numerical faults, interrupted runs, buffer limits.

Each test names, in a comment, the protection it checks: without it the test fails.
"""

from __future__ import annotations

import copy
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import warp as wp

from gaitspec.io import load_spec, save_spec
from hgait_warp.sim.env import GaitEnv
from hgait_warp.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from hgait_warp.training.runner import Runner
from hgait_warp.training.train import RunDirExists, train

wp.config.quiet = True
ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"
PROC_ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "200"}


def make_spec(name: str, **sections):
    spec = load_spec(SPECS / f"{name}.yaml")
    data = spec.model_dump()
    for section, fields in sections.items():
        data[section] = {**data[section], **fields}
    return type(spec).model_validate(data)


def tiny(name: str = "trot", **train_fields):
    return make_spec(name, train={"num_envs": 4, "rollout_steps": 10, "iterations": 1, **train_fields})


# --------------------------------------------------------------------------- bad input, every command
@pytest.fixture(scope="module")
def cli():
    from typer.testing import CliRunner

    from cli.main import app

    def invoke(*args):
        return CliRunner().invoke(app, [str(a) for a in args])

    invoke.commands = {c.name for c in app.registered_commands}
    return invoke


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A finished tiny run and every kind of bad file, built once."""
    root = tmp_path_factory.mktemp("bad-input")
    f = {"root": root}
    f["spec"] = root / "trot-tiny.yaml"
    save_spec(tiny("trot"), f["spec"])
    f["run"] = root / "run"
    train(tiny("trot"), f["run"], device="cpu", tensorboard=False)
    f["missing"] = root / "no-such-file.yaml"
    f["folder"] = root / "a-folder"
    f["folder"].mkdir()
    (f["folder"] / "notes.txt").write_text("not a spec\n")
    f["invalid"] = root / "invalid.yaml"
    f["invalid"].write_text("name: bad spec!\ngaits: {trot: {phase: [pi, 0, 0]}}\nbogus: 1\n")
    f["garbage"] = root / "garbage.yaml"
    f["garbage"].write_bytes(bytes(range(256)) * 4)
    f["a_file"] = root / "a-file.txt"
    f["a_file"].write_text("x\n")
    f["onnx"] = root / "onnx" / "controller.onnx"  # what hgait export writes; only its name matters here
    f["onnx"].parent.mkdir()
    f["onnx"].write_bytes(b"\x08\x07onnx")
    latest = load_checkpoint(f["run"] / "checkpoints" / "latest.pt")

    def run_with(name: str, payload: dict | None = None, raw: bytes | None = None) -> Path:
        d = root / name
        shutil.copytree(f["run"], d)
        target = d / "checkpoints" / "latest.pt"
        if raw is not None:
            target.write_bytes(raw)
        else:
            save_checkpoint(target, payload)
        return d

    whole = (f["run"] / "checkpoints" / "latest.pt").read_bytes()
    f["corrupt_run"] = run_with("corrupt-run", raw=whole[: len(whole) // 2])  # a write cut short
    other = make_spec("multigait")  # a checkpoint of another spec in this run's folder
    f["foreign_run"] = run_with(
        "foreign-run", {**latest, "spec_yaml": "", "spec_hash": other.hash(), "compat_hash": other.compat_hash()}
    )
    f["gutted_run"] = run_with("gutted-run", {k: v for k, v in latest.items() if k != "low"})
    f["no_spec_run"] = root / "no-spec-run"
    shutil.copytree(f["run"], f["no_spec_run"])
    (f["no_spec_run"] / "spec.yaml").unlink()
    f["corrupt_controller"] = root / "corrupt-controller"
    f["corrupt_controller"].mkdir()
    (f["corrupt_controller"] / "controller.pt").write_bytes(b"PK\x03\x04 not really a zip")
    f["corrupt_json"] = root / "eval.json"
    f["corrupt_json"].write_text('{"controller": "trot", "per_command": [')
    return f


# (command line with {placeholders} from `files`, expected exit code, text the message must contain)
CASES = [
    # validate
    ("validate {missing}", 2, "no such file"),
    ("validate {invalid}", 1, "invalid.yaml:"),
    ("validate {garbage}", 1, "garbage.yaml:"),
    ("validate {spec} --format xml", 2, "--format"),
    # train
    ("train {missing}", 2, "No such file"),
    ("train {folder}", 2, "directory"),
    ("train {invalid}", 2, "invalid spec"),
    ("train {garbage}", 2, "invalid spec"),
    ("train {spec} --device cpu --num-envs 0", 2, "--num-envs"),
    ("train {spec} --device cpu --num-envs abc", 2, "--num-envs"),
    ("train {spec} --device cpu --iterations -3", 2, "--iterations"),
    ("train {spec} --device nonsense", 2, "nonsense"),
    ("train {spec} --device cuda:7", 2, "cuda:7"),
    ("train {spec} --device cpu --out {a_file}", 2, "not a folder"),
    ("train {spec} --device cpu --out {run}", 2, "run folder exists"),
    ("train {spec} --device cpu --resume {folder}", 2, "no checkpoints/latest.pt"),
    ("train {spec} --device cpu --resume {missing}", 2, "no checkpoints/latest.pt"),
    ("train {spec} --device cpu --resume {corrupt_run}", 2, "not a readable hgait checkpoint"),
    ("train {spec} --device cpu --resume {foreign_run}", 2, "another spec"),
    ("train {spec} --device cpu --resume {gutted_run}", 2, "does not fit"),
    ("train {spec} --device cpu --resume {no_spec_run}", 2, "spec.yaml"),
    ("train " + str(SPECS / "baseline.yaml") + " --device cpu --resume {run}", 2, "another spec"),
    ("train {spec} --device cpu --set ppo.epoch=8", 2, "ppo.epoch: unknown key 'epoch'; did you mean 'epochs'?"),
    ("train {spec} --device cpu --set ppo.epochs=0", 2, "ppo.epochs"),
    ("train {spec} --device cpu --set ppo.epochs", 2, "FIELD=VALUE"),
    ("train {spec} --device cpu --set ppo.epochs.x=1", 2, "ppo.epochs is not a section"),
    ("train {spec} --device cpu --resume {run} --set ppo.epochs=8", 2, "cannot be combined with --resume"),
    # bench
    ("bench {missing}", 2, "No such file"),
    ("bench {folder}", 2, "directory"),
    ("bench {invalid}", 2, "invalid spec"),
    ("bench {spec} --device cpu --num-envs abc", 2, "--num-envs"),
    ("bench {spec} --device cpu --num-envs 0", 2, "--num-envs"),
    ("bench {spec} --device cpu --num-envs 4,-1", 2, "--num-envs"),
    ("bench {spec} --device nonsense", 2, "nonsense"),
    ("bench {spec} --device cpu --repeats 0", 2, "--repeats"),
    # eval
    ("eval {missing}", 2, "no such controller"),
    ("eval {folder}", 2, "no such controller"),
    ("eval {corrupt_controller}", 2, "not an hgait controller"),
    ("eval {onnx} --device cpu", 2, "an ONNX controller is for deployment"),
    ("eval {run} --seconds 3 --robustness", 2, "leaves no push in the run"),
    ("eval {run} --seconds 2.5 --push 0.5", 2, "no kick would land"),
    ("eval {run}/checkpoints/latest.pt --device cpu", 2, "not an hgait controller"),
    ("eval {run} --device cpu --commands abc", 2, "--commands"),
    ("eval {run} --device nonsense", 2, "nonsense"),
    ("eval {run} --device cpu --envs 0", 2, "--envs"),
    # report
    ("report", 2, "eval.json"),
    ("report {missing}", 2, "no such file"),
    ("report {folder}", 2, "no eval.json"),
    ("report {corrupt_json}", 2, "not valid JSON"),
    ("report {spec}", 2, "trot-tiny.yaml"),
    # experiment
    ("experiment 3", 2, "experiments 1 and 2"),
    ("experiment abc", 2, "NUMBER"),
    # render (if there is one)
    ("render {missing}", 2, ""),
    ("render {folder}", 2, ""),
]


@pytest.mark.parametrize("line, code, needle", CASES, ids=[c[0].replace(" ", "_")[:60] for c in CASES])
def test_bad_input_gets_one_clear_message_and_an_exit_code(cli, files, line, code, needle):
    # Protection: the CLI's checks (cli/common.py fail(), CheckpointError/RunDirExists handling, the
    # run-folder and resume checks in hgait_warp/training/train.py). Without one, the case raises (a traceback,
    # exception set below) or exits 0.
    command = line.split()[0]
    if command not in cli.commands:
        pytest.skip(f"hgait has no {command!r} command (yet)")
    args = [a.format(**files) for a in line.split()[1:]]
    before = _snapshot(files["run"])
    result = cli(command, *args)
    out = result.output
    assert "Traceback" not in out
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == code, out
    assert needle.lower() in " ".join(out.split()).lower(), out  # (rich wraps long lines)
    assert len(out.strip().splitlines()) <= 12, out  # one message, not a dump
    assert _snapshot(files["run"]) == before  # nothing bad input does touches an existing run


def _snapshot(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def test_bad_input_in_a_real_process_has_no_traceback(files):
    # The same checks, through the installed entry point's process (exit code as the shell sees it).
    for args, code in (
        (["train", files["missing"]], 2),
        (["train", files["spec"], "--device", "cpu", "--resume", files["corrupt_run"]], 2),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "cli", *map(str, args)],
            cwd=ROOT,
            env=PROC_ENV,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == code, proc.stdout + proc.stderr
        assert "Traceback" not in proc.stdout + proc.stderr
        assert "error:" in proc.stderr


def test_an_existing_run_is_never_overwritten_without_force(cli, files, tmp_path):
    # Protection: prepare_run_dir refuses a non-empty folder without --force (library and CLI); with
    # --force, the old run's own files go (before: its metrics were appended to) and nothing else.
    run = tmp_path / "run"
    shutil.copytree(files["run"], run)
    with pytest.raises(RunDirExists):
        train(tiny("trot"), run, device="cpu", tensorboard=False)
    (run / "checkpoints" / "model_000099.pt").write_bytes((run / "checkpoints" / "latest.pt").read_bytes())
    (run / "notes.txt").write_text("mine\n")
    before = _snapshot(run)
    result = cli("train", files["spec"], "--device", "cpu", "--num-envs", "4", "--iterations", "1", "--out", run)
    assert result.exit_code == 2 and "--force" in result.output
    assert _snapshot(run) == before
    result = cli(
        "train",
        files["spec"],
        "--device",
        "cpu",
        "--num-envs",
        "4",
        "--iterations",
        "1",
        "--out",
        run,
        "--force",
        "--no-tensorboard",
    )
    assert result.exit_code == 0, result.output
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 1
    assert not (run / "checkpoints" / "model_000099.pt").exists()
    assert (run / "notes.txt").read_text() == "mine\n"
    assert load_checkpoint(run / "checkpoints" / "latest.pt")["iteration"] == 1


# --------------------------------------------------------------------------- simulation faults
@pytest.fixture(scope="module")
def runner():
    # no period draws: a drawn world's CPG samples are masked too, and these tests count the fault's mask alone
    spec = make_spec("multigait", train={"num_envs": 4, "rollout_steps": 10, "random_period": {"fraction": 0.0}})
    r = Runner(spec, GaitEnv(spec, 4, "cpu"))
    r.step()  # a clean first iteration
    return r


def capture_storage(monkeypatch, learner) -> dict:
    kept: dict = {}
    update = learner.update

    def wrapped():
        s = learner.storage
        kept.update({k: getattr(s, k).clone() for k in ("valid", "rewards", "obs", "actions")})
        return update()

    monkeypatch.setattr(learner, "update", wrapped)
    return kept


def test_a_nan_world_is_counted_reset_and_kept_out_of_the_batch(runner, monkeypatch):
    # Protection: the env flags the world (sim.py robot_state), counts it and marks its sample invalid
    # (episode.py advance_episode), resets it; the runner keeps the high-level sample of that CPG window
    # out too (a window is invalid if any of its sub-steps is). Without the reset the world stays NaN
    # and is counted every step; without the mask its sample enters the batch with valid = 1.
    env = runner.env
    world, at = 1, 3  # world 1's trunk height becomes NaN before the 4th low-level step
    step, calls = env.step, [0]

    def poisoned(action=None):
        if calls[0] == at:
            env.world.torch.qpos[world, 2] = float("nan")
        calls[0] += 1
        step(action)

    monkeypatch.setattr(env, "step", poisoned)
    low, high = capture_storage(monkeypatch, runner.low), capture_storage(monkeypatch, runner.high)
    stats = runner.step()
    assert stats.diverged == 1 and stats.scalars()["train/diverged_worlds"] == 1.0
    expected = torch.ones_like(low["valid"])
    expected[at, world] = 0
    assert torch.equal(low["valid"], expected)
    assert low["rewards"][at, world] == 0 and torch.isfinite(low["rewards"]).all()
    assert stats.low["nonfinite_samples"] == 0  # the env marked it: the storage's fallback never had to
    window = at // env.cpg_decimation
    expected_high = torch.ones_like(high["valid"])
    expected_high[window, world] = 0
    assert torch.equal(high["valid"], expected_high)
    # the world was reset (its clock restarted at the fault) and is finite again; nothing else was
    assert torch.isfinite(env.world.torch.qpos).all()
    assert env.torch.step[world] == runner.spec.train.rollout_steps - at - 1
    for learner in (runner.low, runner.high):
        assert all(torch.isfinite(p).all() for p in learner.actor_critic.parameters())
    monkeypatch.undo()
    again = runner.step()  # training goes on
    assert again.diverged == 0 and math.isfinite(again.reward)


def test_a_nan_parameter_undoes_the_update_and_is_reported(runner, monkeypatch):
    # Protection: PPO.update's final check restores the last good model and Adam state and reports
    # nan_restored. Without it the NaN std reaches the next rollout (NaN actions, or the "std >= 0"
    # crash of torch.distributions).
    learner = runner.low
    good_model = copy.deepcopy(learner.actor_critic.state_dict())
    good_opt = copy.deepcopy(learner.optimizer.state_dict())
    real_step, count = learner.optimizer.step, [0]

    def poisoned_step(*args, **kwargs):
        out = real_step(*args, **kwargs)
        if not learner.optimizer.found_inf:  # a step taken (fused Adam skips where found_inf is set)
            count[0] += 1
        if count[0] == 3:
            with torch.no_grad():
                learner.actor_critic.std_param.fill_(float("nan"))
        return out

    monkeypatch.setattr(learner.optimizer, "step", poisoned_step)
    restores = learner.nan_restores
    stats = runner.step()
    assert count[0] == 3  # the steps after the NaN are skipped: their loss is NaN
    assert stats.low["nan_restored"] == 1.0 and learner.nan_restores == restores + 1
    assert stats.high["nan_restored"] == 0.0  # the other learner is not touched
    for k, v in learner.actor_critic.state_dict().items():
        assert torch.equal(v, good_model[k]), k
    for k, v in learner.optimizer.state_dict()["state"].items():
        for name, x in v.items():
            assert torch.equal(x, good_opt["state"][k][name]), (k, name)
    monkeypatch.undo()
    stats = runner.step()  # the next iteration samples with the restored std and updates normally
    assert stats.low["nan_restored"] == 0.0 and math.isfinite(stats.reward)
    assert not torch.equal(learner.actor_critic.state_dict()["std_param"], good_model["std_param"])


def test_a_nan_loss_skips_the_step_and_is_reported(runner, monkeypatch):
    # Protection: PPO.update skips the optimiser step of a non-finite loss (and reports it). Without
    # it the NaN gradient reaches the parameters (and the whole update is then undone).
    learner = runner.high
    evaluate, calls = learner.actor_critic.evaluate, [0]

    def nan_value_once(obs, actions):
        out = list(evaluate(obs, actions))
        calls[0] += 1
        if calls[0] == 2:
            out[2] = out[2] * float("nan")  # the critic's value: the loss becomes NaN
        return tuple(out)

    monkeypatch.setattr(learner.actor_critic, "evaluate", nan_value_once)
    skipped = learner.skipped_steps
    before = copy.deepcopy(learner.actor_critic.state_dict())
    stats = runner.step()
    assert stats.high["skipped_steps"] == 1 and learner.skipped_steps == skipped + 1
    assert stats.high["nan_restored"] == 0.0
    after = learner.actor_critic.state_dict()
    assert all(torch.isfinite(v).all() for v in after.values())
    assert any(not torch.equal(after[k], before[k]) for k in after)  # the other steps were taken


def test_a_contact_buffer_overflow_names_the_size_to_set(cli, files, monkeypatch, tmp_path):
    # Protection: the runner's check_overflow (on the first iteration, then every 10, and at the end
    # of a run). Without it a run with dropped contacts finishes silently with exit code 0.
    import hgait_warp.sim.world as sim

    sizes = sim.default_sizes
    monkeypatch.setattr(sim, "default_sizes", lambda mjm: (1, sizes(mjm)[1]))  # one contact per world
    result = cli(
        "train",
        files["spec"],
        "--device",
        "cpu",
        "--num-envs",
        "4",
        "--iterations",
        "2",
        "--no-tensorboard",
        "--out",
        tmp_path / "run",
    )
    assert "Traceback" not in result.output
    assert result.exit_code == 1, result.output
    assert "contact buffer overflow" in result.output and "nconmax=" in result.output.replace("\n", "")


# --------------------------------------------------------------------------- interrupted runs
def start_training(spec_file: Path, run: Path) -> subprocess.Popen:
    args = [
        sys.executable,
        "-m",
        "cli",
        "train",
        str(spec_file),
        "--device",
        "cpu",
        "--num-envs",
        "4",
        "--iterations",
        "100000",
        "--checkpoint-every",
        "100000",
        "--no-tensorboard",
        "--out",
        str(run),
    ]
    return subprocess.Popen(args, cwd=ROOT, env=PROC_ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def read_until_first_iteration(proc: subprocess.Popen, deadline: float) -> str:
    seen = ""
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen += line
        if line.lstrip().startswith("it "):
            return seen
    raise AssertionError(f"no iteration line from the training process:\n{seen}")


def test_sigint_and_sigterm_save_a_checkpoint_exit_cleanly_and_resume(files, tmp_path):
    # Protection: train()'s signal handlers (finish the iteration, save, raise Interrupted) and the
    # CLI's exit code 128 + signal. Without them SIGINT is a KeyboardInterrupt traceback and SIGTERM
    # kills the process (exit -15) without a checkpoint.
    procs = {sig: start_training(files["spec"], tmp_path / sig.name) for sig in (signal.SIGINT, signal.SIGTERM)}
    deadline = time.monotonic() + 180
    outputs = {}
    for sig, proc in procs.items():
        outputs[sig] = read_until_first_iteration(proc, deadline)
        proc.send_signal(sig)
    for sig, proc in procs.items():
        rest, _ = proc.communicate(timeout=120)
        out = outputs[sig] + rest
        assert proc.returncode == 128 + sig.value, out  # 130, 143
        assert "Traceback" not in out
        assert f"stopped by {sig.name}" in out and "checkpoint saved" in out
    stopped = {}
    resumed = {}
    for sig in procs:
        run = tmp_path / sig.name
        stopped[sig] = load_checkpoint(run / "checkpoints" / "latest.pt")["iteration"]
        assert stopped[sig] >= 1
        assert len((run / "metrics.jsonl").read_text().splitlines()) == stopped[sig]
        resumed[sig] = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "cli",
                "train",
                str(files["spec"]),
                "--device",
                "cpu",
                "--no-tensorboard",
                "--resume",
                str(run),
                "--iterations",
                str(stopped[sig] + 1),
            ],
            cwd=ROOT,
            env=PROC_ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
    for sig, proc in resumed.items():
        out, _ = proc.communicate(timeout=180)
        assert proc.returncode == 0, out
        assert "Traceback" not in out and f"resumed {tmp_path / sig.name} at iteration {stopped[sig]}" in out.replace(
            "\n", ""
        )
        run = tmp_path / sig.name
        payload = load_checkpoint(run / "checkpoints" / "latest.pt")
        assert payload["iteration"] == stopped[sig] + 1 and payload["num_envs"] == 4
        iterations = [json.loads(x)["iteration"] for x in (run / "metrics.jsonl").read_text().splitlines()]
        assert iterations == list(range(1, stopped[sig] + 2))
        assert (run / "controller.pt").exists()


WRITER = """
import sys, torch
from hgait_warp.training.checkpoint import save_checkpoint
path, i = sys.argv[1], int(sys.argv[2])
while True:
    save_checkpoint(path, {"format": "hgait-checkpoint-1", "i": i, "data": torch.full((4_000_000,), float(i))})
    print(i, flush=True)
    i += 1
"""


def test_kill_9_during_a_checkpoint_write_leaves_the_last_one_loadable(tmp_path):
    # Protection: save_checkpoint writes a temp file, fsyncs it and renames it over latest.pt. With a
    # plain torch.save(path) a kill mid-write leaves a truncated latest.pt that no longer loads.
    path = tmp_path / "checkpoints" / "latest.pt"
    rng = random.Random(8)
    next_i, kills = 0, 0
    for _ in range(4):
        proc = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(path), str(next_i)],
            cwd=ROOT,
            env=PROC_ENV,
            stdout=subprocess.PIPE,
            text=True,
        )
        first = proc.stdout.readline()  # one complete save by this process
        assert first.strip() == str(next_i)
        time.sleep(rng.uniform(0.0, 0.5))  # ... then SIGKILL at a random moment, most likely mid-write
        proc.send_signal(signal.SIGKILL)
        rest, _ = proc.communicate(timeout=30)
        kills += proc.returncode == -signal.SIGKILL
        last_done = int(([first] + rest.split())[-1])
        payload = load_checkpoint(path)  # never raises: latest.pt is always a complete checkpoint
        assert payload["i"] >= last_done  # every save that returned is there
        assert torch.equal(payload["data"], torch.full((4_000_000,), float(payload["i"])))
        next_i = payload["i"] + 1
        # what a kill leaves behind is a hidden temp file, never a partial latest.pt or model_*.pt
        for leftover in path.parent.iterdir():
            assert leftover.name == "latest.pt" or (
                leftover.name.startswith(".latest.pt.") and leftover.suffix == ".tmp"
            )
    assert kills == 4
    with pytest.raises(CheckpointError):  # and a really truncated file would have been caught
        path.write_bytes(path.read_bytes()[:1000])
        load_checkpoint(path)


def test_resume_clears_the_temp_file_a_killed_checkpoint_write_left(tmp_path):
    """Without the clean-up, every kill -9 mid-write would leave a hidden checkpoint-sized file."""
    run = tmp_path / "run"
    train(tiny(iterations=1), run, device="cpu", tensorboard=False, export=False)
    stale = run / "checkpoints" / ".latest.pt.abc123.tmp"
    stale.write_bytes(b"half a checkpoint")
    train(tiny(iterations=2), run, device="cpu", resume=True, tensorboard=False, export=False)
    assert not stale.exists()
    assert load_checkpoint(run / "checkpoints" / "latest.pt")["iteration"] == 2
