"""Run folders: never overwritten without --force, one writer at a time, unique default names, nothing left
by a run stopped before its first iteration, checkpoints that survive kill -9, resume with another budget.

Each test names, in a comment, the protection it checks: without it the test fails.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch

from gaitspec.io import load_spec
from hgait_warp.training.checkpoint import CheckpointError, load_checkpoint
from hgait_warp.training.train import RunDirExists, train
from tests.tiny_runs import PROC_ENV, RESULTS, ROOT, make_spec, snapshot, tiny, tiny_train, write_spec


def test_an_existing_run_is_never_overwritten_without_force(cli, finished_run, tmp_path):
    # Protection: prepare_run_dir refuses a non-empty folder without --force (library and CLI); with
    # --force, the old run's own files go (before: its metrics were appended to) and nothing else.
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    with pytest.raises(RunDirExists):
        train(tiny("trot"), run, device="cpu", tensorboard=False)
    (run / "checkpoints" / "model_000099.pt").write_bytes((run / "checkpoints" / "latest.pt").read_bytes())
    (run / "notes.txt").write_text("mine\n")
    before = snapshot(run)
    result = cli(*tiny_train(write_spec(tmp_path), run))
    assert result.exit_code == 2 and "--force" in result.output
    assert snapshot(run) == before
    result = cli(
        *tiny_train(write_spec(tmp_path), run),
        "--force",
    )
    assert result.exit_code == 0, result.output
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 1
    assert not (run / "checkpoints" / "model_000099.pt").exists()
    assert (run / "notes.txt").read_text() == "mine\n"
    assert load_checkpoint(run / "checkpoints" / "latest.pt")["iteration"] == 1


@pytest.mark.slow
def test_eval_replaces_an_evaluation_only_with_force(cli, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(RESULTS / "trot" / "controller.pt", run / "controller.pt")
    (run / "eval.json").write_text('{"the": "evaluation a report cites"}\n')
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
    result = cli(*tiny_train(write_spec(tmp_path), run))
    assert result.exit_code == 130, result.output
    assert "nothing was saved" in result.output
    assert not run.exists()
    mine = tmp_path / "mine"  # a folder with the user's own file keeps it
    mine.mkdir()
    (mine / "notes.txt").write_text("mine\n")
    result = cli(
        *tiny_train(write_spec(tmp_path), mine),
        "--force",
    )
    assert result.exit_code == 130, result.output
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_a_folder_without_a_checkpoint_is_not_offered_for_resume(cli, tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "spec.yaml").write_text("name: x\n")
    result = cli("train", write_spec(tmp_path), "--device", "cpu", "--out", run)
    out = " ".join(result.output.split())
    assert result.exit_code == 2 and "holds no checkpoint" in out and "--force" in out, out


def test_a_second_writer_of_a_run_folder_is_refused_and_changes_nothing(cli, tmp_path):
    # Protection: prepare_run_dir's RunLock (an flock on the folder), taken before anything in the folder
    # changes. Without it --force deletes the first writer's files under it, and a second --resume is accepted.
    from hgait_warp.training.run_lock import RunLock

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "metrics.jsonl").write_text('{"iteration": 1}\n')
    (run / "checkpoints" / "model_000100.pt").write_bytes(b"the first writer's")
    spec_file = write_spec(tmp_path)
    before = {p.name: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    held = RunLock(run)  # the first writer (flock: another open file description conflicts, in-process too)
    try:
        result = cli(*tiny_train(spec_file, run), "--force")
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
    spec_file = write_spec(tmp_path, tiny("trot", iterations=2))
    run = tmp_path / "run"
    result = cli(
        "train", spec_file, "--device", "cpu", "--num-envs", "4", "--max-time", "600", "--no-tensorboard", "--out", run
    )
    assert result.exit_code == 0, result.output

    assert load_spec(run / "spec.yaml").train.iterations == 2
    assert load_checkpoint(run / "checkpoints" / "latest.pt")["iteration"] == 2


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
