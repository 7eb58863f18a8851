"""Bad input, every command: one clear message naming the place and a non-zero exit, never a traceback,
never a run's data touched; numbers the kernels cannot hold are spec errors with the field.

Each test names, in a comment, the protection it checks: without it the test fails.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gaitspec.io import load_spec, save_spec
from hgait_warp.training.checkpoint import load_checkpoint, save_checkpoint
from hgait_warp.training.train import train
from tests.tiny_runs import PROC_ENV, RESULTS, ROOT, SPECS, make_spec, snapshot, tiny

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


@pytest.fixture(scope="module")
def files(tmp_path_factory, finished_run):
    """A finished tiny run and every kind of bad file, built once."""
    root = tmp_path_factory.mktemp("bad-input")
    f = {"root": root}
    f["spec"] = root / "trot-tiny.yaml"
    save_spec(tiny("trot"), f["spec"])
    f["run"] = finished_run  # shared: these tests check that nothing changes it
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


@pytest.mark.parametrize("line, code, needle", CASES, ids=[c[0].replace(" ", "_")[:60] for c in CASES])
def test_bad_input_gets_one_clear_message_and_an_exit_code(cli, files, line, code, needle):
    # Protection: the CLI's checks (cli/common.py fail(), CheckpointError/RunDirExists handling, the
    # run-folder and resume checks in hgait_warp/training/train.py). Without one, the case raises (a traceback,
    # exception set below) or exits 0.
    command = line.split()[0]
    if command not in cli.commands:
        pytest.skip(f"hgait has no {command!r} command (yet)")
    args = [a.format(**files) for a in line.split()[1:]]
    before = snapshot(files["run"])
    result = cli(command, *args)
    out = result.output
    assert "Traceback" not in out
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == code, out
    assert needle.lower() in " ".join(out.split()).lower(), out  # (rich wraps long lines)
    assert len(out.strip().splitlines()) <= 12, out  # one message, not a dump
    assert snapshot(files["run"]) == before  # nothing bad input does touches an existing run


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


def test_train_checks_the_device_and_budget_before_making_a_folder(tmp_path):
    # Protection: train() resolves the device (Warp's raw "Invalid device identifier" before) and validates
    # the budget through the spec model before prepare_run_dir.

    for kwargs, needle in (
        ({"device": "nonsense"}, "nonsense"),
        ({"device": "cpu", "iterations": 0}, "train.iterations"),
        ({"device": "cpu", "num_envs": -1}, "train.num_envs"),
        ({"device": "cpu", "max_time": float("inf")}, "max_time"),
    ):
        with pytest.raises(ValueError, match=needle):
            train(tiny("trot"), tmp_path / "run", **kwargs)
        assert not (tmp_path / "run").exists()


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

    for path in sorted(SPECS.glob("*.yaml")):
        spec = load_spec(path)
        assert spec.sim.njmax is None and "sim" not in spec.model_dump(mode="json", exclude=spec._unset_since_v1())
    provenance = json.loads((RESULTS / "multigait" / "provenance.json").read_text())
    assert load_spec(RESULTS / "multigait" / "spec.yaml").hash() == provenance["spec_hash"]
