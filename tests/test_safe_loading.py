"""Loading a run folder never runs code from it: checkpoints and controllers whose pickles would are refused,
and what is refused by design still loads everything hgait writes.

Each test names, in a comment, the protection it checks: without it the test fails.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import pytest
import torch

from gaitspec.io import save_spec
from hgait_warp.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from tests.tiny_runs import RESULTS, tiny, write_spec


class _MakesAFile:
    """A pickle payload that creates ``path`` when unpickled by a loader that runs code."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _evil_controller(source: Path, target: Path, marker: Path) -> Path:
    """``source`` with its data.pkl replaced by a pickle that creates ``marker``."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name.endswith("/data.pkl"):
                data = pickle.dumps(_MakesAFile(marker), protocol=2)
            dst.writestr(name, data)
    return target


def test_a_checkpoint_whose_pickle_runs_code_is_refused_and_runs_nothing(cli, tmp_path):
    # Protection: load_checkpoint's torch.load(weights_only=True) with only NumPy's array types allowed.
    # With weights_only=False (before) the resume unpickles the payload and creates the file.
    marker = tmp_path / "created-by-the-checkpoint"
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    spec_file = write_spec(tmp_path)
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
