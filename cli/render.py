"""``hgait render RUN_OR_CONTROLLER``: a frame strip or a short video of a controller walking."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console

from cli.common import (
    FAILURE,
    MAX_COMMAND,
    check_number,
    check_output_file,
    fail,
    load_heavy_modules,
    resolve_device_or_exit,
)

SUFFIXES = (".png", ".gif", ".mp4")


def render(
    controller: Annotated[Path, typer.Argument(metavar="RUN_OR_CONTROLLER", help="run folder or controller.pt")],
    command: Annotated[float, typer.Option(min=0.0, max=MAX_COMMAND, help="command velocity held fixed, m/s")] = 0.8,
    seconds: Annotated[float, typer.Option(min=0.05, max=120.0, help="seconds simulated")] = 3.0,
    fps: Annotated[float, typer.Option(min=1.0, max=100.0, help="video frames per second")] = 30.0,
    frames: Annotated[int, typer.Option(min=1, max=64, help="frames in a .png strip")] = 8,
    out: Annotated[
        Optional[Path],
        typer.Option(help=".png (frame strip), .gif or .mp4 (video); default RUN/render-<spec>-v<command>.png"),
    ] = None,
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N")] = "auto",
    width: Annotated[int, typer.Option(min=16, max=4096, help="frame width, px")] = 640,
    height: Annotated[int, typer.Option(min=16, max=4096, help="frame height, px")] = 360,
) -> None:
    """Roll out one robot with the controller at a fixed command velocity and render it offscreen
    (MuJoCo's renderer, EGL or OSMesa; MUJOCO_GL picks another) from a side camera that follows the
    trunk: a strip of frames as one PNG, or a GIF / MP4 video."""
    check_number("--command", command, 0.0, MAX_COMMAND, lo_open=True)
    for option, value in (("--seconds", seconds), ("--fps", fps)):
        check_number(option, value)
    if out is not None and out.suffix.lower() not in SUFFIXES:
        fail(f"--out {out}: unknown format {out.suffix or '(no extension)'!r}; use .png (frame strip), .gif or .mp4")
    load_heavy_modules()
    dev = resolve_device_or_exit(device)

    from hgait_warp.analysis import render as rd
    from hgait_warp.analysis.evaluate import ControllerNotFound, load, resolve_controller
    from hgait_warp.analysis.gl_backend import select_gl_backend

    try:
        path = resolve_controller(controller)
        policy, spec = load(path, dev)
    except ControllerNotFound as exc:
        fail(str(exc))
    rate = 1.0 / spec.timing.control_dt
    if fps > rate + 1e-9:
        fail(f"--fps {fps:g}: at most the control rate, {rate:g} Hz, for this controller")
    target = out if out is not None else rd.default_output(path, spec.name, command)
    check_output_file("--out", target)  # before the rollout and the rendering, not after
    video = target.suffix.lower() in rd.VIDEO_SUFFIXES
    lo, hi = spec.command.velocity
    console = Console(highlight=False, width=max(Console().width, 160))
    try:
        if video:
            rd.video_writer(target.suffix)  # before any work: say what to install
        backend = select_gl_backend()
    except rd.RenderError as exc:
        fail(str(exc), FAILURE)
    if not lo <= command <= hi:
        console.print(f"note: --command {command:g} is outside the {lo:g}–{hi:g} m/s the controller was trained on")
    try:
        rec = rd.record(policy, spec, command, seconds, dev)
    except RuntimeError as exc:
        fail(f"rollout failed: {exc}", FAILURE)
    indices = rd.video_indices(rec, fps) if video else rd.strip_indices(rec, frames)
    try:
        images = rd.render_frames(rec, indices, width, height)
        if video:
            rd.save_video(rec, images, fps, target)
        else:
            image = rd.save_strip(rec, images, indices, target)
    except rd.RenderError as exc:
        fail(str(exc), FAILURE)
    except OSError as exc:
        fail(f"cannot write {target}: {exc.strerror or exc}", FAILURE)
    except Exception as exc:  # mujoco.FatalError, GL errors: one line, not a traceback
        fail(f"rendering failed with MUJOCO_GL={backend}: {type(exc).__name__}: {exc}", FAILURE)
    fell = f"; fell at {rec.fell_at:.2f} s, the recording ends there" if rec.fell_at is not None else ""
    what = (
        f"{len(images)} frames at {fps:g} fps, {width}×{height}"
        if video
        else f"{len(images)} frames, {image.shape[1]}×{image.shape[0]}"
    )
    console.print(f"{rd.title(rec)}: {rec.duration:.2f} s rendered with MUJOCO_GL={backend}{fell}")
    console.print(f"written to {target} ({what})")
