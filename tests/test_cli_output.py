"""What the CLI prints: Warp quiet by default (its messages on stderr with --verbose), machine output
alone on stdout, one notice when kernels compile."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hgait_warp.sim.warp_log import COMPILE_NOTICE, NO_DRIVER_LINE, WarpLogger, without_native_line

ROOT = Path(__file__).resolve().parents[1]


def test_quiet_logger_says_compiling_once_and_nothing_else():
    out = io.StringIO()
    log = WarpLogger(verbose=False, stream=out)
    log.info("Warp 1.19.0 initialized:\n   Devices: ...")
    log.info("Module hgait_warp.sim.world dbceacc load on device 'cpu' took 0.74 ms  (cached)")
    log.info("Module a 1234567 load on device 'cpu' took 3962.79 ms  (compiled)")
    log.info("Module b 7654321 load on device 'cpu' took 3000.00 ms  (compiled)")
    log.debug("details")
    assert out.getvalue() == COMPILE_NOTICE + "\n"


def test_verbose_logger_passes_everything():
    out = io.StringIO()
    log = WarpLogger(verbose=True, stream=out)
    log.info("Module a load (cached)")
    log.debug("d")
    log.error("boom")
    assert out.getvalue().splitlines() == ["Module a load (cached)", "d", "Warp Error: boom"]


def test_the_native_no_driver_line_alone_is_dropped(capfd):
    """What native code writes to descriptor 2 during Warp's start passes on, less the no-driver line; the
    function's result and exceptions pass through."""

    def native_start(fail: bool):
        os.write(2, f"Warp CUDA warning: {NO_DRIVER_LINE}. GPU execution will not be available.\n".encode())
        os.write(2, b"Warp CUDA error: something else\n")
        if fail:
            raise RuntimeError("start failed")
        return 7

    assert without_native_line(native_start, NO_DRIVER_LINE)(False) == 7
    assert capfd.readouterr().err == "Warp CUDA error: something else\n"
    with pytest.raises(RuntimeError, match="start failed"):
        without_native_line(native_start, NO_DRIVER_LINE)(True)
    assert capfd.readouterr().err == "Warp CUDA error: something else\n"


def _eval(tmp_path, out: str, *flags):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("HGAIT_VERBOSE", None)
    args = [
        sys.executable,
        "-m",
        "cli",
        *flags,
        "eval",
        str(ROOT / "results" / "baseline"),
        "--device",
        "cpu",
        "--envs",
        "1",
        "--seconds",
        "1",
        "--warmup",
        "0.5",
        "--sweep",
        "0",
        "--json",
        "--out",
        str(tmp_path / out),
    ]
    return subprocess.run(args, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)


@pytest.mark.slow
def test_eval_json_stdout_parses_and_verbose_goes_to_stderr(tmp_path):
    quiet = _eval(tmp_path, "quiet.json")
    assert quiet.returncode == 0, quiet.stderr[-2000:]
    assert json.loads(quiet.stdout)["controller"] == "baseline"  # the whole of stdout is the JSON
    assert "Module " not in quiet.stderr and "initialized" not in quiet.stderr
    assert NO_DRIVER_LINE not in quiet.stderr  # on a CPU-only machine; a GPU machine prints no such line
    loud = _eval(tmp_path, "loud.json", "--verbose")
    assert loud.returncode == 0, loud.stderr[-2000:]
    assert json.loads(loud.stdout)["controller"] == "baseline"
    assert "Module " in loud.stderr and "initialized" in loud.stderr


def test_validate_does_not_import_warp():
    code = (
        "import sys; from typer.testing import CliRunner; from cli.main import app;"
        f"r = CliRunner().invoke(app, ['validate', {str(ROOT / 'specs' / 'trot.yaml')!r}]);"
        "print(r.exit_code, 'warp' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert out.stdout.split() == ["0", "False"], out.stderr[-2000:]


def test_an_error_message_keeps_a_long_path_in_one_piece():
    """A path longer than the terminal is not folded across lines, so it can be copied (the terminal wraps)."""
    from typer.testing import CliRunner

    from cli.main import app

    path = "/tmp/" + "a-rather-long-folder-name-" * 4 + "/specs/missing-spec.yaml"
    result = CliRunner().invoke(app, ["train", path])
    assert result.exit_code == 2
    assert f"{path}:1:1: cannot read the file" in result.output
