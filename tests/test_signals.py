"""Signals: Ctrl-C and SIGTERM during training save a checkpoint and exit 130 / 143, during start-up print no
traceback, during the export wait for the controller and its provenance.

Each test names, in a comment, the protection it checks: without it the test fails.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hgait_warp.training.checkpoint import load_checkpoint
from tests.tiny_runs import PROC_ENV, ROOT, tiny_train, write_spec


def hgait_process(*args, **popen) -> subprocess.Popen:
    """``python -m cli ARGS`` in its own process, stdout and stderr together as text."""
    command = [sys.executable, "-m", "cli", *map(str, args)]
    return subprocess.Popen(
        command, cwd=ROOT, env=PROC_ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **popen
    )


def start_training(spec_file: Path, run: Path) -> subprocess.Popen:
    options = ["--device", "cpu", "--num-envs", 4, "--iterations", 100000, "--checkpoint-every", 100000]
    return hgait_process("train", spec_file, *options, "--no-tensorboard", "--out", run)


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


def test_sigint_and_sigterm_save_a_checkpoint_exit_cleanly_and_resume(tmp_path):
    # Protection: train()'s signal handlers (finish the iteration, save, raise Interrupted) and the
    # CLI's exit code 128 + signal. Without them SIGINT is a KeyboardInterrupt traceback and SIGTERM
    # kills the process (exit -15) without a checkpoint.
    spec = write_spec(tmp_path)
    procs = {sig: start_training(spec, tmp_path / sig.name) for sig in (signal.SIGINT, signal.SIGTERM)}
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
        resumed[sig] = hgait_process(
            "train", spec, "--device", "cpu", "--no-tensorboard", "--resume", run, "--iterations", stopped[sig] + 1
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


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_while_the_cli_starts_prints_no_traceback(tmp_path):
    # Protection: cli/main.py's guard around the command imports and train's KeyboardInterrupt handler
    # around its start-up. Before: a KeyboardInterrupt traceback from the middle of an import.
    # All at once, each interrupted at its own delay after the common start: together they are slower than one
    # alone, so the delays reach from the imports to the first iteration (5 and 8 s: the late phases under load).
    spec_file = write_spec(tmp_path)
    delays = (0.15, 0.3, 0.5, 0.7, 0.9, 1.2, 2.0, 3.0, 5.0, 8.0)
    start = time.monotonic()
    procs = {
        delay: hgait_process(
            "train",
            spec_file,
            "--device",
            "cpu",
            "--out",
            tmp_path / f"run-{delay}",
            # as from a terminal: a shell's background job (`cmd &`, how CI may be launched) inherits SIGINT
            # ignored, and Python then keeps ignoring it until train installs its own handler
            preexec_fn=_default_sigint,
        )
        for delay in delays
    }
    for delay, proc in procs.items():
        time.sleep(max(0.0, start + delay - time.monotonic()))
        proc.send_signal(signal.SIGINT)
    for delay, proc in procs.items():
        out, _ = proc.communicate(timeout=120)
        assert "Traceback" not in out, f"after {delay} s:\n{out}"
        assert proc.returncode in (130, -signal.SIGINT), f"after {delay} s: exit {proc.returncode}\n{out}"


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
        *tiny_train(write_spec(tmp_path), run),
    )
    out = " ".join(result.output.split())
    assert "nothing was saved" not in out and "Traceback" not in out
    assert result.exit_code == 0, out
    assert "saving the checkpoint and the controller first" in out
    assert (run / "controller.pt").is_file()
    assert json.loads((run / "provenance.json").read_text())["iterations"] == 1
    assert load_checkpoint(run / "checkpoints" / "latest.pt")["iteration"] == 1
