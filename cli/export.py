"""``hgait export RUN_OR_CONTROLLER``: the trained controller as one ONNX graph (or TorchScript)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from cli.common import FAILURE, check_output_file, fail

FORMATS = {"onnx": ".onnx", "torchscript": ".pt"}


def export(
    controller: Annotated[Path, typer.Argument(metavar="RUN_OR_CONTROLLER", help="run folder or controller.pt")],
    format: Annotated[
        str, typer.Option("--format", help="onnx (one graph: normalisers, policies, CPG) or torchscript")
    ] = "onnx",
    out: Annotated[
        Optional[Path], typer.Option(help="output file (default: beside controller.pt, controller.onnx)")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="overwrite an existing output file")] = False,
) -> None:
    """Export a trained controller for a robot or another simulator. ONNX: one graph with the
    observation normalisers, both policies and the CPG logic, its state as explicit inputs and
    outputs, and the joint order, PD gains, action scale, time steps and spec in its metadata."""
    if format not in FORMATS:
        fail(f"--format {format!r}: use onnx or torchscript")
    from hgait_warp.analysis.evaluate import ControllerNotFound, resolve_controller

    try:
        source = resolve_controller(controller)
    except ControllerNotFound as exc:
        fail(str(exc))
    target = out if out is not None else source.with_suffix(FORMATS[format])
    if target.resolve() == source.resolve():
        fail(f"--out {target}: that is the controller being exported; name another file")
    check_output_file("--out", target, force)
    from gaitspec.io import SpecError
    from hgait_warp.training.controller_file import ControllerFileError
    from hgait_warp.training.onnx_export import export_file

    try:
        export_file(source, target, format)
    except ControllerFileError as exc:  # a foreign file, or one that would run code
        fail(str(exc))
    except SpecError as exc:  # the spec.yaml inside it does not validate
        fail(f"{source}: not an hgait controller (its spec.yaml: {exc})")
    except (RuntimeError, ValueError, KeyError) as exc:
        fail(f"{source}: export failed ({type(exc).__name__}: {exc})", FAILURE)
    print(target)
