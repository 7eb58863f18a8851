"""``hgait sweep FILE``: the runs of a sweep file trained side by side with their own options, each
evaluated, compared in one table; a bad line is named before anything trains."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from cli.main import app
from cli.side_by_side import SweepFileError, read_sweep_file
from gaitspec.io import load_spec

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "--device",
    "cpu",
    "--num-envs",
    "2",
    "--iterations",
    "1",
    "--eval-envs",
    "1",
    "--eval-seconds",
    "1",
    "--sweep",
    "0",
]
SHORT = "--set train.rollout_steps=10"  # 10 steps an iteration, not 50: nothing checked here depends on it


def test_a_sweep_trains_its_runs_with_their_own_options_and_compares_them(tmp_path):
    sweep_file = tmp_path / "variants.txt"
    sweep_file.write_text(
        f"# two variants\nplain {ROOT}/specs/trot.yaml {SHORT}\n"
        f"one-epoch {ROOT}/specs/trot.yaml --set ppo.epochs=1 --seed 3 --num-envs 3 {SHORT}\n"
    )
    out = tmp_path / "sweep"
    result = CliRunner().invoke(app, ["sweep", str(sweep_file), *TINY, "--out", str(out)])
    assert result.exit_code == 0, result.output
    trot = load_spec(ROOT / "specs" / "trot.yaml")
    for name, epochs, seed, envs in (("plain", trot.ppo.epochs, trot.seed, 2), ("one-epoch", 1, 3, 3)):
        run = out / name
        spec = yaml.safe_load((run / "spec.yaml").read_text())
        assert (spec["ppo"]["epochs"], spec["seed"]) == (epochs, seed), name  # the line's options, not the other's
        assert json.loads((run / "provenance.json").read_text())["num_envs"] == envs  # a line's own wins
        assert (run / "train.log").read_text() and (run / "eval.txt").read_text()
        assert json.loads((run / "eval.json").read_text())["evaluation"]["envs_per_command"] == 1
    summary = json.loads((out / "sweep.json").read_text())
    assert list(summary) == ["plain", "one-epoch"]
    assert (
        set(summary["plain"]["tracking_error"])
        == set(summary["plain"]["fidelity_error"])
        == {"0.3", "0.6", "0.9", "1.2", "1.5"}
    )
    assert "one-epoch" in result.output and "1.5 m/s" in result.output  # the comparison table
    commands = {0.3, 0.6, 0.9, 1.2, 1.5}
    assert all(set(row["period_at_limit"]) <= commands for row in summary.values())  # trot: hierarchical


def test_the_sweep_table_names_the_commands_whose_period_is_at_a_clamp():
    from rich.console import Console

    from cli.sweep import _table

    def row(at):
        errors = {"0.3": 0.04, "0.6": 0.03}
        return {
            "tracking_error": errors,
            "sweep_tracking_error": None,
            "fall_rate": 0.0,
            "fidelity_error": {},
            "power": {},
            "period_at_limit": at,
        }

    console = Console(width=250, record=True)
    console.print(_table({"parked": row([0.6, 1.5]), "following": row([]), "old-eval": row(None)}))
    lines = {line.split()[1]: line for line in console.export_text().splitlines() if line.startswith("│")}
    assert "0.6/1.5" in lines["parked"] and "none" in lines["following"]
    assert "0.6/1.5" not in lines["old-eval"] and "none" not in lines["old-eval"]


def test_a_sweep_keeps_existing_runs_unless_forced(tmp_path):
    sweep_file = tmp_path / "s.txt"
    sweep_file.write_text(f"plain {ROOT}/specs/trot.yaml\n")
    (tmp_path / "out" / "plain").mkdir(parents=True)
    result = CliRunner().invoke(app, ["sweep", str(sweep_file), *TINY, "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "already exist" in result.output and "--force" in result.output


@pytest.mark.parametrize(
    "line, needle",
    [
        ("plain specs/trot.yaml --epochs 3", "options must be pairs"),
        ("plain specs/trot.yaml --set", "options must be pairs"),
        ("plain specs/trot.yaml --seed -1", "--seed -1: expected a whole number >= 0"),
        ("plain specs/trot.yaml --num-envs 0", "--num-envs 0: expected a whole number >= 1"),
        ("plain specs/trot.yaml --set ppo.epoch=3", "ppo.epoch"),
        ("plain specs/nonexistent.yaml", "nonexistent.yaml"),
        ("pl/ain specs/trot.yaml", "may hold only"),
        ("plain", "expected NAME SPEC"),
        ("plain 'specs/trot.yaml", "expected NAME SPEC"),
    ],
)
def test_a_bad_sweep_line_is_named_with_its_file_and_line(tmp_path, line, needle):
    path = tmp_path / "s.txt"
    path.write_text(f"# a comment\nfirst specs/trot.yaml\n{line}\n")
    with pytest.raises(SweepFileError) as exc:
        read_sweep_file(path, root=ROOT)
    assert str(exc.value).startswith(f"{path}:3: ") and needle in str(exc.value)


@pytest.mark.parametrize("path", sorted((ROOT / "tools" / "sweeps").glob("*.txt")), ids=lambda p: p.name)
def test_every_shipped_sweep_file_reads(path):
    # a typo in a --set path must show here, not after a GPU machine has started
    if path.read_text().startswith("# History:"):  # ran against a spec that has changed since
        pytest.skip(path.read_text().splitlines()[0])
    runs = read_sweep_file(path, root=ROOT)
    assert runs and all(run.spec.is_file() for run in runs)


def test_a_sweep_file_needs_runs_and_distinct_names(tmp_path):
    path = tmp_path / "s.txt"
    path.write_text("# nothing\n\n")
    with pytest.raises(SweepFileError, match="no runs in it"):
        read_sweep_file(path, root=ROOT)
    path.write_text("a specs/trot.yaml\na specs/pace.yaml\n")
    with pytest.raises(SweepFileError, match=r":2: run name 'a' is used twice"):
        read_sweep_file(path, root=ROOT)
    result = CliRunner().invoke(app, ["sweep", str(tmp_path / "missing.txt"), "--device", "cpu"])
    assert result.exit_code == 2 and "cannot read it" in result.output


def test_ctrl_c_waits_for_the_runs_to_save_and_exits_130(tmp_path, monkeypatch):
    import subprocess
    import sys

    import typer

    from cli import side_by_side

    real_wait, waits = subprocess.Popen.wait, []

    def wait_interrupted_once(proc, *args, **kwargs):
        waits.append(proc)
        if len(waits) == 1:
            raise KeyboardInterrupt  # Ctrl-C while the parent waits (the children have it too)
        return real_wait(proc, *args, **kwargs)

    monkeypatch.setattr(subprocess.Popen, "wait", wait_interrupted_once)
    command = [sys.executable, "-c", "print('saved')"]
    logs = {name: tmp_path / f"{name}.log" for name in ("a", "b")}
    with pytest.raises(typer.Exit) as exc:
        side_by_side.run_side_by_side({"a": command, "b": command}, logs)
    assert exc.value.exit_code == 130
    assert len(waits) == 3  # after the Ctrl-C every child was waited for
    assert all(log.read_text().strip() == "saved" for log in logs.values())


def test_seeds_expand_each_line_into_one_run_per_seed(tmp_path):
    from cli.side_by_side import expand_seeds, parse_seeds

    assert parse_seeds("1-3,7,2") == [1, 2, 3, 7]
    for bad in ("a", "3-1", "1,,2", "-2"):
        with pytest.raises(SweepFileError, match="--seeds"):
            parse_seeds(bad)
    path = tmp_path / "s.txt"
    path.write_text("fast specs/trot.yaml --set ppo.epochs=1\n")
    runs = expand_seeds(read_sweep_file(path, root=ROOT), [1, 5])
    assert [(r.name, r.variant, r.options) for r in runs] == [
        ("fast-s1", "fast", ["--set", "ppo.epochs=1", "--seed", "1"]),
        ("fast-s5", "fast", ["--set", "ppo.epochs=1", "--seed", "5"]),
    ]
    path.write_text("own specs/trot.yaml --seed 2\n")
    with pytest.raises(SweepFileError, match="sets its own --seed"):
        expand_seeds(read_sweep_file(path, root=ROOT), [1])


def test_a_variant_over_seeds_is_its_median_and_range():
    from cli.sweep import _variants

    def row(variant, e03, sweep):
        return {"variant": variant, "tracking_error": {"0.3": e03}, "sweep_tracking_error": sweep, "fall_rate": 0.0}

    summary = {
        "a-s1": row("a", 0.04, 0.1),
        "a-s2": row("a", 0.01, None),
        "a-s3": row("a", 0.03, 0.3),
        "b": row("b", 0.5, 0.5),
    }
    variants = _variants(summary)
    assert list(variants) == ["a"]  # one run alone has no spread
    assert variants["a"]["runs"] == 3
    assert variants["a"]["tracking_error"]["0.3"] == {"n": 3, "median": 0.03, "min": 0.01, "max": 0.04}
    assert variants["a"]["sweep_tracking_error"] == {"n": 2, "median": pytest.approx(0.2), "min": 0.1, "max": 0.3}


def test_a_sweep_resumes_its_runs_in_slices_and_evaluates_at_the_end(tmp_path):
    """A sweep trained in slices (the GPU machine may be taken back mid-call): --no-eval trains only,
    --resume continues each run from its checkpoint with its own spec.yaml, a finished run is not trained
    again, and the provenance counts every segment's wall time."""
    sweep_file = tmp_path / "s.txt"
    sweep_file.write_text(f"one-epoch {ROOT}/specs/trot.yaml --set ppo.epochs=1 --seed 3 {SHORT}\n")
    out, run = tmp_path / "out", tmp_path / "out" / "one-epoch"
    first = CliRunner().invoke(app, ["sweep", str(sweep_file), *TINY, "--out", str(out), "--no-eval"])
    assert first.exit_code == 0, first.output
    assert not (run / "eval.json").exists() and not (out / "sweep.json").exists()
    before = json.loads((run / "provenance.json").read_text())
    assert (before["iterations"], before["segments"]) == (1, 1)

    # --eval-only (the evaluating call was lost; evaluate elsewhere): no training, the eval and sweep.json
    checkpoint = (run / "checkpoints" / "latest.pt").stat().st_mtime_ns
    evaluated = CliRunner().invoke(app, ["sweep", str(sweep_file), *TINY, "--out", str(out), "--eval-only"])
    assert evaluated.exit_code == 0, evaluated.output
    assert "training" not in evaluated.output and (run / "checkpoints" / "latest.pt").stat().st_mtime_ns == checkpoint
    assert json.loads((out / "sweep.json").read_text())["one-epoch"]["tracking_error"]
    (run / "eval.json").unlink()  # the slices below evaluate at the end
    assert CliRunner().invoke(app, ["sweep", str(sweep_file), "--eval-only", "--resume"]).exit_code == 2

    more = [*TINY, "--iterations", "2"]  # the last --iterations wins
    again = CliRunner().invoke(app, ["sweep", str(sweep_file), *more, "--out", str(out), "--resume"])
    assert again.exit_code == 0, again.output
    after = json.loads((run / "provenance.json").read_text())
    assert (after["iterations"], after["segments"]) == (2, 2)
    assert after["wall_time_s"] >= before["wall_time_s"]
    spec = yaml.safe_load((run / "spec.yaml").read_text())
    assert (spec["ppo"]["epochs"], spec["seed"]) == (1, 3)  # the line's options kept through the resume
    assert "--- resumed ---" in (run / "train.log").read_text()
    assert json.loads((run / "eval.json").read_text())["evaluation"]["envs_per_command"] == 1

    checkpoint = (run / "checkpoints" / "latest.pt").stat().st_mtime_ns
    done = CliRunner().invoke(app, ["sweep", str(sweep_file), *more, "--out", str(out), "--resume"])
    assert done.exit_code == 0, done.output
    assert "finished, not trained again" in done.output
    assert (run / "checkpoints" / "latest.pt").stat().st_mtime_ns == checkpoint

    # a trained run whose checkpoints are gone (as shipped runs are) is kept, not trained again from the start
    shutil.rmtree(run / "checkpoints")
    controller = (run / "controller.pt").read_bytes()
    kept = CliRunner().invoke(app, ["sweep", str(sweep_file), *more, "--out", str(out), "--resume"])
    assert kept.exit_code == 0, kept.output
    assert "no checkpoint to resume from" in " ".join(kept.output.split())
    assert (run / "controller.pt").read_bytes() == controller and not (run / "checkpoints").exists()

    both = CliRunner().invoke(app, ["sweep", str(sweep_file), *more, "--out", str(out), "--resume", "--force"])
    assert both.exit_code == 2 and "--force and --resume" in both.output
