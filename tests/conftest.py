"""Fixtures shared by the test modules."""

from __future__ import annotations

import os

import pytest
import torch

# The ONNX export ends every training and takes about 10 s a process on a CPU; tests that train for other reasons
# skip it (hgait train's --no-onnx, whose env var child processes inherit). test_onnx.py tests the export and the flag.
os.environ["HGAIT_ONNX"] = "0"


@pytest.fixture
def one_thread():
    """Tiny tensors: one intra-op thread is fastest, and immune to a loaded machine's oversubscription."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def cli():
    """``cli(command, *args)``: the hgait app in-process (typer's runner); ``cli.commands`` names its commands."""
    from typer.testing import CliRunner

    from cli.main import app

    def invoke(*args):
        return CliRunner().invoke(app, [str(a) for a in args])

    invoke.commands = {c.name for c in app.registered_commands}
    return invoke


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory):
    """A finished tiny trot run (4 envs, 1 iteration); tests that change it work on a copy."""
    from hgait_warp.training.train import train
    from tests.tiny_runs import tiny

    run = tmp_path_factory.mktemp("finished") / "run"
    train(tiny("trot"), run, device="cpu", tensorboard=False)
    return run
