"""Reliability, round 2 (issue 22, and issue 18's eval/train items): numeric options and output paths checked
before the work, run-folder naming and start-up signals, the library's ``train()`` arguments.

Each test names, in a comment, the protection it checks: without it the test fails.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time

import pytest

from gaitspec.io import save_spec
from hgait_warp.training.checkpoint import load_checkpoint
from tests.test_reliability import PROC_ENV, ROOT, make_spec, tiny
from tests.test_reliability_round2 import RESULTS, _spec_file


@pytest.fixture(scope="module")
def cli():
    from typer.testing import CliRunner

    from cli.main import app

    return lambda *args: CliRunner().invoke(app, [str(a) for a in args])


# --------------------------------------------------------------------------- 7. numeric options, output paths
NUMERIC_CASES = [
    ("eval {run} --device cpu --commands inf", "--commands"),
    ("eval {run} --device cpu --commands nan", "--commands"),
    ("eval {run} --device cpu --commands 0.5,1e400", "--commands"),
    ("eval {run} --device cpu --commands 0.5,-1", "--commands"),
    ("eval {run} --device cpu --seconds inf", "--seconds"),
    ("eval {run} --device cpu --seconds nan", "--seconds"),
    ("eval {run} --device cpu --sweep inf", "--sweep"),
    ("eval {run} --device cpu --warmup nan", "--warmup"),
    ("eval {run} --device cpu --period inf", "--period"),
    ("eval {run} --device cpu --envs 1000000000", "--envs"),
    ("eval {run} --device cpu --out {a_dir}", "is a folder"),
    ("eval {run} --device cpu --out {a_file}/x.json", "a file, not a folder"),
    ("eval {evaluated} --device cpu", "pass --force"),
    ("render {run} --device cpu --command inf", "--command"),
    ("render {run} --device cpu --command nan", "--command"),
    ("render {run} --device cpu --seconds nan", "--seconds"),
    ("render {run} --device cpu --out {a_dir}.png", "is a folder"),
    ("sweep {sweep_file} --device cpu --out {a_dir}/sweep --eval-seconds inf", "--eval-seconds"),
    ("sweep {sweep_file} --device cpu --out {a_dir}/sweep --sweep nan", "--sweep"),
    ("sweep {sweep_file} --device cpu --out {a_dir}/sweep --max-time inf", "--max-time"),
    ("play {run} --headless --command inf", "--command"),
    ("play {run} --headless --command 0.5,nan", "--command"),
    ("play {run} --headless --friction inf", "--friction"),
    ("play {run} --headless --push inf", "--push"),
    ("play {run} --headless --seconds inf", "--seconds"),
    ("train {spec} --device cpu --max-time inf", "--max-time"),
    ("train {spec} --device cpu --max-time nan", "--max-time"),
    ("train {spec} --device cpu --resume {run} --out {a_dir}", "--resume"),
    ("bench {spec} --device cpu --num-envs 99999999999", "--num-envs"),
    ("bench {spec} --device cpu --out {a_dir}", "is a folder"),
    ("bench {spec} --device cpu --plot {a_dir}.png", "is a folder"),
    ("bench {spec} --device cpu --plot {root}/plot.pdf", "--plot"),
    ("report {bad_eval}", "per_command[0].command"),
]


@pytest.fixture(scope="module")
def numeric_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("numeric")
    f = {
        "root": root,
        "run": root / "run",
        "evaluated": root / "evaluated",
        "a_dir": root / "a-dir",
        "a_file": root / "a-file",
        "spec": root / "trot-tiny.yaml",
        "bad_eval": root / "eval.json",
    }
    for run in (f["run"], f["evaluated"]):
        run.mkdir()
        shutil.copy(RESULTS / "trot" / "controller.pt", run / "controller.pt")
    (f["evaluated"] / "eval.json").write_text('{"the": "evaluation a report cites"}\n')
    (root / "a-dir.png").mkdir()
    f["a_dir"].mkdir()
    f["a_file"].write_text("x\n")
    save_spec(tiny("trot"), f["spec"])
    f["sweep_file"] = RESULTS.parent / "tools" / "sweeps" / "recipe-a.txt"
    ev = json.loads((RESULTS / "trot" / "eval.json").read_text())
    ev["per_command"][0]["command"] = -1e308
    f["bad_eval"].write_text(json.dumps(ev))
    return f


@pytest.mark.parametrize("line, needle", NUMERIC_CASES, ids=[c[0][:60].replace(" ", "_") for c in NUMERIC_CASES])
def test_numbers_and_output_paths_are_checked_before_any_work(cli, numeric_files, line, needle):
    # Protection: cli/common.py check_number / check_output_file / check_output_dir, called by each command
    # before the run, and the report's command range. Before: tracebacks (inf), a random command (nan), a
    # crash after the whole run (an --out that is a folder), an eval.json replaced without a word.
    command, *args = [a.format(**numeric_files) for a in line.split()]
    before = (numeric_files["evaluated"] / "eval.json").read_bytes()
    result = cli(command, *args)
    out = " ".join(result.output.split())
    assert "Traceback" not in out
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 2, out
    assert needle.lower() in out.lower(), out
    assert (numeric_files["evaluated"] / "eval.json").read_bytes() == before
    assert not (numeric_files["a_dir"] / "eval.json").exists()


@pytest.mark.slow
def test_eval_replaces_an_evaluation_only_with_force(cli, numeric_files, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(numeric_files["evaluated"], run)
    args = (
        "eval",
        run,
        "--device",
        "cpu",
        "--commands",
        "0.6",
        "--envs",
        "1",
        "--seconds",
        "0.5",
        "--warmup",
        "0",
        "--sweep",
        "0",
    )
    assert cli(*args).exit_code == 2
    assert "evaluation a report cites" in (run / "eval.json").read_text()
    result = cli(*args, "--force")
    assert result.exit_code == 0, result.output
    assert json.loads((run / "eval.json").read_text())["per_command"][0]["command"] == pytest.approx(0.6)


# --------------------------------------------------------------------------- 8. run folders
def test_default_run_folders_are_unique_within_a_second(monkeypatch, tmp_path):
    # Protection: new_run_dir makes the folder with an atomic mkdir and takes the next free -N. Before:
    # runs/<spec>-<time to the second>, the same folder for runs started together.
    import datetime

    import cli.train as cli_train

    class Frozen(datetime.datetime):
        @classmethod
        def now(cls, tz=None):
            return cls(2026, 1, 2, 3, 4, 5)

    monkeypatch.setattr(cli_train.datetime, "datetime", Frozen)
    made = [cli_train.new_run_dir("trot", tmp_path) for _ in range(3)]
    assert [p.name for p in made] == ["trot-20260102-030405", "trot-20260102-030405-2", "trot-20260102-030405-3"]
    assert all(p.is_dir() for p in made)


def test_a_run_stopped_before_its_first_iteration_leaves_no_folder(cli, monkeypatch, tmp_path):
    # Protection: train() removes a new run's files when it stops before its first iteration (here a Ctrl-C
    # while the env is built). Before: a folder with spec.yaml that "--out" refused and "--resume" could not use.
    from hgait_warp.sim import env

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(env, "GaitEnv", ctrl_c)
    run = tmp_path / "run"
    result = cli("train", _spec_file(tmp_path), "--device", "cpu", "--num-envs", "4", "--iterations", "1", "--out", run)
    assert result.exit_code == 130, result.output
    assert "nothing was saved" in result.output
    assert not run.exists()
    mine = tmp_path / "mine"  # a folder with the user's own file keeps it
    mine.mkdir()
    (mine / "notes.txt").write_text("mine\n")
    result = cli(
        "train",
        _spec_file(tmp_path),
        "--device",
        "cpu",
        "--num-envs",
        "4",
        "--iterations",
        "1",
        "--out",
        mine,
        "--force",
    )
    assert result.exit_code == 130, result.output
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_a_folder_without_a_checkpoint_is_not_offered_for_resume(cli, tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "spec.yaml").write_text("name: x\n")
    result = cli("train", _spec_file(tmp_path), "--device", "cpu", "--out", run)
    out = " ".join(result.output.split())
    assert result.exit_code == 2 and "holds no checkpoint" in out and "--force" in out, out


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_while_the_cli_starts_prints_no_traceback(tmp_path):
    # Protection: cli/main.py's guard around the command imports and train's KeyboardInterrupt handler
    # around its start-up. Before: a KeyboardInterrupt traceback from the middle of an import.
    spec_file = _spec_file(tmp_path)
    for delay in (0.15, 0.3, 0.5, 0.7, 0.9, 1.2, 2.0, 3.0):
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "cli",
                "train",
                str(spec_file),
                "--device",
                "cpu",
                "--out",
                str(tmp_path / f"run-{delay}"),
            ],
            cwd=ROOT,
            env=PROC_ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            # as from a terminal: a shell's background job (`cmd &`, how CI may be launched) inherits SIGINT
            # ignored, and Python then keeps ignoring it until train installs its own handler
            preexec_fn=_default_sigint,
        )
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
        assert "Traceback" not in out, f"after {delay} s:\n{out}"
        assert proc.returncode in (130, -signal.SIGINT), f"after {delay} s: exit {proc.returncode}\n{out}"


# --------------------------------------------------------------------------- the library's train()
def test_train_checks_the_device_and_budget_before_making_a_folder(tmp_path):
    # Protection: train() resolves the device (Warp's raw "Invalid device identifier" before) and validates
    # the budget through the spec model before prepare_run_dir.
    from hgait_warp.training.train import train

    for kwargs, needle in (
        ({"device": "nonsense"}, "nonsense"),
        ({"device": "cpu", "iterations": 0}, "train.iterations"),
        ({"device": "cpu", "num_envs": -1}, "train.num_envs"),
        ({"device": "cpu", "max_time": float("inf")}, "max_time"),
    ):
        with pytest.raises(ValueError, match=needle):
            train(tiny("trot"), tmp_path / "run", **kwargs)
        assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_train_on_auto_with_a_budget_in_keywords(tmp_path):
    from hgait_warp.training.train import train

    spec = make_spec("trot", train={"rollout_steps": 10})  # the spec's own budget: 4096 envs, 1500 iterations
    result = train(spec, tmp_path / "run", device="auto", iterations=1, num_envs=4, tensorboard=False, export=False)
    assert result.iterations == 1
    payload = load_checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt")
    assert payload["num_envs"] == 4 and payload["iteration"] == 1


@pytest.mark.slow
def test_max_time_alone_on_the_cpu_keeps_the_specs_iterations(cli, tmp_path):
    # Protection: the CPU demo budget (3 iterations) applies only when neither --iterations nor --max-time
    # is given. Before: --max-time 600 still stopped after 3 iterations.
    spec_file = _spec_file(tmp_path, tiny("trot", iterations=2))
    run = tmp_path / "run"
    result = cli(
        "train", spec_file, "--device", "cpu", "--num-envs", "4", "--max-time", "600", "--no-tensorboard", "--out", run
    )
    assert result.exit_code == 0, result.output
    from gaitspec.io import load_spec

    assert load_spec(run / "spec.yaml").train.iterations == 2
    assert load_checkpoint(run / "checkpoints" / "latest.pt")["iteration"] == 2


def test_train_budget_beyond_the_spec_is_one_line_naming_the_field(cli, numeric_files):
    # The CLI's budget is validated as the spec validates train.*: the message is --set's (field: reason),
    # not pydantic's several lines with a documentation link.
    result = cli(
        "train",
        numeric_files["spec"],
        "--device",
        "cpu",
        "--num-envs",
        "2000000",
        "--out",
        numeric_files["a_dir"] / "too-many",
    )
    out = " ".join(result.output.split())
    assert result.exit_code == 2, out
    assert "train.num_envs: must be <= 1048576" in out and "errors.pydantic.dev" not in out, out
    assert not (numeric_files["a_dir"] / "too-many").exists()
