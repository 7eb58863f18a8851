"""``hgait render``: an untrained controller rendered offscreen on the CPU, and its bad inputs.

The rendering tests need an OpenGL backend for MuJoCo's offscreen renderer (EGL or OSMesa, or what
MUJOCO_GL names) and are skipped, saying so, where there is none. The bad-input tests need none.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import warp as wp
from typer.testing import CliRunner

from cli.main import app
from gaitspec.io import load_spec
from hgait_warp.analysis import gl_backend as gl
from hgait_warp.analysis import render as rd

wp.config.quiet = True
SPECS = Path(__file__).resolve().parents[1] / "specs"
W, H, FRAMES = 160, 96, 6  # 6 frames: a 2 x 4 grid with two empty cells


def invoke(*args):
    return CliRunner().invoke(app, ["render", *map(str, args)])


def clean_exit(result, code: int) -> str:
    out = " ".join(result.output.split())  # rich wraps long lines
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == code, result.output
    return out


@pytest.fixture(scope="module")
def controller(tmp_path_factory) -> Path:
    """An untrained trot controller, exported like a finished run's."""
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.export import export_controller
    from hgait_warp.training.runner import Runner

    spec = load_spec(SPECS / "trot.yaml")
    data = spec.model_dump()
    data["train"] = {**data["train"], "num_envs": 2, "rollout_steps": 10}
    spec = type(spec).model_validate(data)
    return export_controller(Runner(spec, GaitEnv(spec, 2, "cpu")), tmp_path_factory.mktemp("render") / "controller.pt")


@pytest.fixture(scope="module")
def gl_backend() -> str:
    try:
        return gl.select_gl_backend()
    except gl.NoGLBackend as exc:
        pytest.skip(f"no OpenGL backend for MuJoCo's offscreen renderer in this test environment: {exc}")


def test_png_strip_of_half_a_second(controller, gl_backend, tmp_path):
    out = tmp_path / "strip.png"
    result = invoke(
        controller,
        "--seconds",
        0.5,
        "--frames",
        FRAMES,
        "--width",
        W,
        "--height",
        H,
        "--command",
        0.6,
        "--device",
        "cpu",
        "--out",
        out,
    )
    text = clean_exit(result, 0)
    assert f"MUJOCO_GL={gl_backend}" in text and str(out) in text
    from matplotlib.image import imread

    image = imread(out)
    rows, cols = rd.strip_grid(FRAMES)
    assert image.shape[:2] == (rows * H, cols * W)  # a grid, at most STRIP_COLUMNS frames a row
    rgb = (image[..., :3] * 255).round().astype(np.uint8)
    cells = [rgb[(k // cols) * H : (k // cols + 1) * H, (k % cols) * W : (k % cols + 1) * W] for k in range(FRAMES)]
    for cell in cells:  # every frame drew a scene: floor, sky and robot, not one flat colour
        frame = cell.reshape(-1, 3)
        assert frame.std(axis=0).max() > 20
        assert len(np.unique(frame, axis=0)) > 50
    assert not np.array_equal(cells[0], cells[-1])  # the robot moved (or fell) between first and last
    empty = rgb[(rows - 1) * H + 2 : rows * H - 2, (FRAMES % cols) * W + 2 :]  # the last row's unused cells
    assert (empty == 40).all()


def test_gif_video(controller, gl_backend, tmp_path):
    try:
        writer = rd.video_writer(".gif")
    except rd.NoVideoWriter as exc:
        pytest.skip(str(exc))
    out = tmp_path / "walk.gif"
    result = invoke(
        controller, "--seconds", 0.3, "--fps", 10, "--width", 64, "--height", 48, "--device", "cpu", "--out", out
    )
    clean_exit(result, 0)
    if writer == "pillow":
        from PIL import Image

        with Image.open(out) as gif:
            assert gif.size == (64, 48) and gif.n_frames == 4  # t = 0, 0.1, 0.2, 0.3 s
    assert out.stat().st_size > 0


def test_strip_grid_rows_of_at_most_four():
    assert [rd.strip_grid(n) for n in (1, 3, 4, 5, 8, 9)] == [(1, 1), (1, 3), (1, 4), (2, 4), (2, 4), (3, 4)]


def test_default_output_is_named_after_controller_and_command(tmp_path):
    assert rd.default_output(tmp_path / "controller.pt", "trot", 0.8) == tmp_path / "render-trot-v0.80.png"


# --------------------------------------------------------------------------- bad input: exit 2, one line
@pytest.mark.parametrize(
    "args, needle",
    [
        (["{missing}"], "no such controller"),
        (["{folder}"], "no such controller"),
        (["{not_a_controller}"], "not an hgait controller"),
        (["{controller}", "--out", "x.avi"], "unknown format"),
        (["{controller}", "--out", "x"], "unknown format"),
        (["{controller}", "--fps", "0"], "--fps"),
        (["{controller}", "--fps", "1000"], "--fps"),
        (["{controller}", "--command", "0"], "--command"),
        (["{controller}", "--command", "fast"], "--command"),
        (["{controller}", "--seconds", "-1"], "--seconds"),
        (["{controller}", "--width", "0"], "--width"),
        (["{controller}", "--device", "nonsense"], "nonsense"),
    ],
)
def test_bad_input_exits_2_without_a_traceback(controller, tmp_path, args, needle):
    (tmp_path / "folder").mkdir()
    (tmp_path / "junk.pt").write_bytes(b"not a controller")
    paths = {
        "missing": tmp_path / "nope",
        "folder": tmp_path / "folder",
        "not_a_controller": tmp_path / "junk.pt",
        "controller": controller,
    }
    args = [a.format(**paths) for a in args] + ([] if "--device" in args else ["--device", "cpu"])
    text = clean_exit(invoke(*args), 2)
    assert needle.lower() in text.lower()
    assert len(text) < 400  # one message


def test_no_gl_backend_is_one_clear_message(controller, monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(gl, "probe_gl_backend", lambda name, timeout=60.0: "library not found")
    with pytest.raises(gl.NoGLBackend, match="no OpenGL backend for offscreen rendering"):
        gl.select_gl_backend()
    text = clean_exit(invoke(controller, "--device", "cpu", "--seconds", 0.1), 1)
    assert gl.NO_GL in text and "egl: library not found" in text


def test_missing_video_writer_is_one_clear_message(controller, monkeypatch, tmp_path):
    monkeypatch.setattr(rd, "_ffmpeg", lambda: None)
    with pytest.raises(rd.NoVideoWriter, match="imageio-ffmpeg"):
        rd.video_writer(".mp4")
    text = clean_exit(invoke(controller, "--device", "cpu", "--out", tmp_path / "walk.mp4"), 1)
    assert "cannot write an .mp4" in text and not (tmp_path / "walk.mp4").exists()
