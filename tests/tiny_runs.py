"""Small specs, spec files and run snapshots for the tests of what hgait does when something goes wrong."""

from __future__ import annotations

import os
from pathlib import Path

from gaitspec.io import load_spec, save_spec

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"
RESULTS = ROOT / "results"
PROC_ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "200"}


def make_spec(name: str, **sections):
    spec = load_spec(SPECS / f"{name}.yaml")
    data = spec.model_dump()
    for section, fields in sections.items():
        data[section] = {**data[section], **fields}
    return type(spec).model_validate(data)


def tiny(name: str = "trot", **train_fields):
    return make_spec(name, train={"num_envs": 4, "rollout_steps": 10, "iterations": 1, **train_fields})


def write_spec(tmp_path: Path, spec=None) -> Path:
    path = tmp_path / "trot-tiny.yaml"
    save_spec(spec or tiny("trot"), path)
    return path


def tiny_train(spec_file: Path, out: Path, iterations: int = 1) -> list:
    """``hgait train``'s arguments for a tiny CPU run of ``spec_file`` into ``out``."""
    args = ["--device", "cpu", "--num-envs", "4", "--iterations", iterations, "--no-tensorboard", "--out", out]
    return ["train", spec_file, *args]


def snapshot(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}
