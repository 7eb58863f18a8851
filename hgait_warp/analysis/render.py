"""Render a trained controller walking: a frame strip (PNG), a GIF or an MP4.

Three steps, each usable alone:

1. ``record``: one GaitEnv world driven by the controller at a fixed command, exactly as
   ``evaluate.rollout`` drives its worlds; the MuJoCo ``qpos`` of every control step is kept (on the
   device, copied to the host once at the end). A fall ends the recording (the env would reset the
   world to the standing pose on the next step).
2. ``render_frames``: the recorded ``qpos`` replayed into a plain ``mujoco.MjData`` (``mj_forward``)
   of a *visual twin* of the simulated model — the same MJCF with a checker floor, a skybox, a light
   that follows the robot and coloured links, checked to have the sim model's kinematic tree — and
   drawn by MuJoCo's offscreen ``mujoco.Renderer`` from a side-view camera whose look-at point
   tracks the trunk.
3. ``save_strip`` / ``save_video``: the frames as one annotated image, or as a video if a writer is
   installed (GIF: Pillow or imageio; MP4: an ffmpeg binary, from imageio-ffmpeg or PATH).

The OpenGL backend is chosen by ``gl_backend.select_gl_backend``.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hgait_warp.analysis.gl_backend import RenderError

STRIP_SUFFIXES = (".png",)
VIDEO_SUFFIXES = (".gif", ".mp4")

# camera: side view from the robot's right (-y), looking at +y; the robot walks left to right
CAMERA_DISTANCE = 1.9  # m
CAMERA_AZIMUTH = 90.0  # deg
CAMERA_ELEVATION = -12.0  # deg
CAMERA_HEIGHT = 0.3  # m, height of the look-at point (fixed: the trunk's bobbing stays visible)

_LINK_RGBA = {  # by geom-name suffix
    "trunk": (0.86, 0.46, 0.16, 1.0),
    "hip": (0.22, 0.22, 0.25, 1.0),
    "thigh": (0.30, 0.30, 0.34, 1.0),
    "calf": (0.42, 0.42, 0.46, 1.0),
    "foot": (0.08, 0.08, 0.08, 1.0),
}


class NoVideoWriter(RenderError):
    pass


# --------------------------------------------------------------------------- recording
@dataclass
class Recording:
    """What one rendered rollout kept: ``qpos[k]`` is the state at ``t = k * dt``."""

    qpos: np.ndarray  # (T + 1, nq)
    gait: np.ndarray  # (T + 1,) gait index (into spec.gait_names) of the step that led there
    dt: float
    command: float
    fell_at: float | None  # time of the fall that ended the recording, s
    name: str  # the controller's spec name
    spec: object  # GaitSpec
    mjm: object  # the simulated mujoco.MjModel

    @property
    def duration(self) -> float:
        return (len(self.qpos) - 1) * self.dt

    def gait_name(self, index: int) -> str:
        names = self.spec.gait_names
        g = int(self.gait[index])
        return names[g] if len(names) > 1 and 0 <= g < len(names) else ""


def record(controller, spec, command: float, seconds: float, device: str) -> Recording:
    """One env at ``command`` m/s for ``seconds`` (as ``evaluate.rollout``: deterministic actions, no
    timeout or command resampling inside the window); stops at a fall."""
    import torch

    from hgait_warp.analysis.robustness import under
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.sim.play_loop import evaluation_spec, play

    dt = spec.timing.control_dt
    cpg = spec.timing.cpg_decimation
    steps = max(1, int(round(seconds / dt)))
    steps = int(math.ceil(steps / cpg)) * cpg
    spec = evaluation_spec(spec, steps)
    spec = under(spec, None)  # as hgait eval: the nominal robot, whatever the training randomised
    env = GaitEnv(spec, 1, device=device)
    env.fix_command(torch.tensor([command], dtype=torch.float32, device=device))
    env.reset()
    t, w = env.torch, env.world.torch
    qpos = torch.zeros((steps + 1, w.qpos.shape[1]), dtype=torch.float32, device=device)
    gait = torch.zeros(steps + 1, dtype=torch.int32, device=device)
    fell = torch.zeros(steps, dtype=torch.bool, device=device)
    qpos[0] = w.qpos[0]
    gait[0] = t.gait[0]
    for step in play(env, controller, steps):
        qpos[step + 1] = w.qpos[0]
        gait[step + 1] = t.gait[0]
        fell[step] = t.done[0].bool() & ~t.timeout[0].bool()
    qpos, gait, fell = qpos.cpu().numpy().astype(np.float64), gait.cpu().numpy(), fell.cpu().numpy()
    fell_at = None
    if fell.any():  # the world was reset to the standing pose in the step it fell: keep what came before
        first = int(np.argmax(fell))
        qpos, gait = qpos[: first + 1], gait[: first + 1]
        fell_at = (first + 1) * dt
    gait[0] = gait[1] if len(gait) > 1 else gait[0]
    return Recording(
        qpos=qpos,
        gait=gait,
        dt=dt,
        command=float(command),
        fell_at=fell_at,
        name=spec.name,
        spec=spec,
        mjm=env.world.mjm,
    )


def video_indices(rec: Recording, fps: float) -> np.ndarray:
    """Indices into ``rec.qpos`` of the frames at ``t = k / fps`` within the recording."""
    count = int(math.floor(rec.duration * fps + 1e-9)) + 1
    return np.minimum(np.round(np.arange(count) / fps / rec.dt).astype(int), len(rec.qpos) - 1)


def strip_indices(rec: Recording, frames: int) -> np.ndarray:
    """``frames`` indices spread evenly over the recording, first and last state included."""
    return np.round(np.linspace(0, len(rec.qpos) - 1, frames)).astype(int)


# --------------------------------------------------------------------------- rendering
def _replace_once(text: str, old: str, new: str) -> str:
    if text.count(old) != 1:
        raise RuntimeError(
            f"render: the Laikago MJCF changed (expected one {old!r}); update hgait_warp/analysis/render.py"
        )
    return text.replace(old, new)


def visual_model(spec, width: int, height: int, sim_model=None):
    """The Laikago model of ``spec`` dressed for rendering: checker floor, skybox, a light that follows
    the robot, coloured links, an offscreen buffer of at least ``width`` x ``height``. Its kinematic
    tree is the sim model's (checked against ``sim_model`` when given), so the sim's qpos replays as is."""
    import mujoco

    from hgait_warp.sim.robot import laikago_mjcf

    xml = laikago_mjcf(spec.robot, spec.timing)
    dressing = f"""
  <visual>
    <global offwidth="{max(width, 640)}" offheight="{max(height, 480)}"/>
    <quality shadowsize="4096" offsamples="4"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
    <map znear="0.01" zfar="60"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.70 0.88" rgb2="0.95 0.97 1.0"
             width="256" height="256"/>
    <texture name="checker" type="2d" builtin="checker" rgb1="0.86 0.86 0.82" rgb2="0.58 0.62 0.66"
             mark="edge" markrgb="0.3 0.3 0.3" width="256" height="256"/>
    <material name="floor" texture="checker" texrepeat="2 2" texuniform="true" reflectance="0.0"/>
  </asset>"""
    xml = _replace_once(xml, "</default>", "</default>" + dressing)
    xml = _replace_once(xml, '<geom name="floor" ', '<geom name="floor" material="floor" ')
    xml = _replace_once(
        xml,
        '<freejoint name="root"/>',
        '<freejoint name="root"/>\n      <light name="key" mode="trackcom" pos="0.6 -1.2 2.4" '
        'dir="-0.25 0.5 -1" diffuse="0.65 0.65 0.62" specular="0.1 0.1 0.1" cutoff="50" '
        'castshadow="true"/>',
    )
    model = mujoco.MjModel.from_xml_string(xml)
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        rgba = _LINK_RGBA.get(name.rsplit("_", 1)[-1])
        if rgba is not None:
            model.geom_rgba[g] = rgba
    if sim_model is not None:
        same = (
            model.nq == sim_model.nq
            and model.nbody == sim_model.nbody
            and model.njnt == sim_model.njnt
            and np.allclose(model.body_pos, sim_model.body_pos)
            and np.allclose(model.body_quat, sim_model.body_quat)
            and np.array_equal(model.jnt_qposadr, sim_model.jnt_qposadr)
        )
        if not same:
            raise RuntimeError("render: the visual model's kinematic tree differs from the simulated one")
    return model


def render_frames(rec: Recording, indices, width: int, height: int) -> np.ndarray:
    """(F, height, width, 3) uint8 images of ``rec.qpos[indices]``, side view tracking the trunk."""
    import mujoco

    model = visual_model(rec.spec, width, height, rec.mjm)
    data = mujoco.MjData(model)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.distance, camera.azimuth, camera.elevation = CAMERA_DISTANCE, CAMERA_AZIMUTH, CAMERA_ELEVATION
    option = mujoco.MjvOption()
    frames = np.zeros((len(indices), height, width, 3), dtype=np.uint8)
    renderer = mujoco.Renderer(model, height=height, width=width)
    try:
        for i, k in enumerate(indices):
            data.qpos[:] = rec.qpos[k]
            mujoco.mj_forward(model, data)
            camera.lookat[:] = (data.qpos[0], data.qpos[1], CAMERA_HEIGHT)  # the trunk, at a fixed height
            renderer.update_scene(data, camera=camera, scene_option=option)
            renderer.render(out=frames[i])
    finally:
        renderer.close()
    return frames


# --------------------------------------------------------------------------- annotation and output
def title(rec: Recording) -> str:
    kind = rec.spec.controller.replace("_", "-")
    return f"{rec.name} ({kind}) · v* = {rec.command:.2f} m/s"


def _text_overlay(height: int, width: int, items) -> np.ndarray:
    """(height, width, 4) float RGBA in [0, 1]: text boxes drawn by matplotlib (Agg, no pyplot state)
    on a transparent canvas. ``items``: (x, y, text, ha, va, fontsize in px) with x, y in pixels
    from the top left."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    fig.patch.set_alpha(0.0)
    canvas = FigureCanvasAgg(fig)
    box = dict(boxstyle="round,pad=0.3", facecolor="black", alpha=0.55, linewidth=0)
    for x, y, text, ha, va, size_px in items:
        fig.text(x / width, 1.0 - y / height, text, ha=ha, va=va, color="white", fontsize=size_px * 72 / dpi, bbox=box)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba(), dtype=np.float32) / 255.0
    out = np.zeros((height, width, 4), dtype=np.float32)  # Agg may round the canvas size by a pixel
    h, w = min(height, rgba.shape[0]), min(width, rgba.shape[1])
    out[:h, :w] = rgba[:h, :w]
    return out


def _blend(image: np.ndarray, overlay: np.ndarray) -> np.ndarray:
    alpha = overlay[..., 3:4]
    mixed = image.astype(np.float32) * (1.0 - alpha) + overlay[..., :3] * 255.0 * alpha
    return np.clip(np.round(mixed), 0, 255).astype(np.uint8)


STRIP_COLUMNS = 4  # frames per row of a strip: 8 frames of 640 x 360 read as a 2 x 4 grid, not a 5120 px row


def strip_grid(count: int, columns: int = STRIP_COLUMNS) -> tuple[int, int]:
    """(rows, columns) of a strip of ``count`` frames: at most ``columns`` a row, filled row by row."""
    cols = max(1, min(count, columns))
    return -(-count // cols), cols


def strip_image(rec: Recording, frames: np.ndarray, indices) -> np.ndarray:
    """The frames in a grid (``strip_grid``: row by row, (rows * height, columns * width, 3)), with
    the title and each frame's time (and gait); an empty cell of the last row stays dark."""
    count, height, width, _ = frames.shape
    rows, cols = strip_grid(count)
    strip = np.full((rows * height, cols * width, 3), 40, dtype=frames.dtype)
    for i, frame in enumerate(frames):
        r, c = divmod(i, cols)
        strip[r * height : (r + 1) * height, c * width : (c + 1) * width] = frame
    for c in range(1, cols):  # thin dark lines between frames
        strip[:, c * width - 1 : c * width + 1] = (40, 40, 40)
    for r in range(1, rows):
        strip[r * height - 1 : r * height + 1] = (40, 40, 40)
    size = max(9.0, height / 24)
    items = [
        (8, 8, title(rec) + (f" · fell at {rec.fell_at:.2f} s" if rec.fell_at is not None else ""), "left", "top", size)
    ]
    for i, k in enumerate(indices):
        r, c = divmod(i, cols)
        label = f"t = {k * rec.dt:.2f} s"
        gait = rec.gait_name(k)
        items.append(
            (
                (c + 1) * width - 8,
                (r + 1) * height - 8,
                f"{label} · {gait}" if gait else label,
                "right",
                "bottom",
                size * 0.8,
            )
        )
    return _blend(strip, _text_overlay(strip.shape[0], strip.shape[1], items))


def save_strip(rec: Recording, frames: np.ndarray, indices, path: Path) -> np.ndarray:
    from matplotlib.image import imsave

    image = strip_image(rec, frames, indices)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    imsave(path, image, format="png")
    return image


def _pil():
    try:
        from PIL import Image

        return Image
    except ImportError:
        return None


def _imageio():
    try:
        import imageio.v2 as imageio

        return imageio
    except ImportError:
        return None


def _ffmpeg() -> str | None:
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:  # not installed, or its binary is missing
        return shutil.which("ffmpeg")


def video_writer(suffix: str) -> str:
    """Which writer makes a ``suffix`` video here ('pillow', 'imageio' or an ffmpeg path); raises
    NoVideoWriter saying what to install otherwise."""
    suffix = suffix.lower()
    if suffix == ".gif":
        if _pil() is not None:
            return "pillow"
        if _imageio() is not None:
            return "imageio"
        raise NoVideoWriter(
            "cannot write a .gif: neither Pillow nor imageio is installed (pip install pillow); "
            "--out FILE.png writes a frame strip instead"
        )
    if suffix == ".mp4":
        exe = _ffmpeg()
        if exe:
            return exe
        gif = " or FILE.gif" if (_pil() or _imageio()) is not None else ""
        raise NoVideoWriter(
            "cannot write an .mp4: no ffmpeg found (pip install imageio-ffmpeg, or install "
            f"ffmpeg); --out FILE.png{gif} works here"
        )
    raise ValueError(f"{suffix}: not a video format ({', '.join(VIDEO_SUFFIXES)})")


def video_frames(rec: Recording, frames: np.ndarray) -> np.ndarray:
    _, height, width, _ = frames.shape
    overlay = _text_overlay(height, width, [(8, 8, title(rec), "left", "top", max(9.0, height / 24))])
    return np.stack([_blend(f, overlay) for f in frames])


def save_video(rec: Recording, frames: np.ndarray, fps: float, path: Path) -> str:
    """Write the annotated frames as a GIF or MP4; returns the writer used."""
    path = Path(path)
    writer = video_writer(path.suffix)
    frames = video_frames(rec, frames)
    path.parent.mkdir(parents=True, exist_ok=True)
    if writer == "pillow":
        image = _pil()
        pictures = [image.fromarray(f).quantize(colors=255, method=image.Quantize.MEDIANCUT) for f in frames]
        pictures[0].save(
            path,
            save_all=True,
            append_images=pictures[1:],
            duration=max(20, round(1000 / fps)),
            loop=0,
            optimize=False,
            disposal=1,
        )
    elif writer == "imageio":
        _imageio().mimsave(path, list(frames), duration=1.0 / fps, loop=0)
    else:  # an ffmpeg binary: raw RGB frames through a pipe, H.264 for any player
        _, height, width, _ = frames.shape
        cmd = [
            writer,
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{width}x{height}",
            "-r",
            f"{fps:g}",
            "-i",
            "-",
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-movflags",
            "+faststart",
            str(path),
        ]
        proc = subprocess.run(cmd, input=np.ascontiguousarray(frames).tobytes(), capture_output=True)
        if proc.returncode != 0:
            lines = proc.stderr.decode(errors="replace").strip().splitlines()
            raise RenderError(f"ffmpeg failed writing {path}: {lines[-1] if lines else proc.returncode}")
    return writer if writer in ("pillow", "imageio") else "ffmpeg"


def default_output(controller_path: Path, name: str, command: float, suffix: str = ".png") -> Path:
    return Path(controller_path).parent / f"render-{name}-v{command:.2f}{suffix}"
