"""The OpenGL backend of MuJoCo's offscreen renderer: MUJOCO_GL if set, else the first of EGL and OSMesa
that renders in a fresh interpreter (probing in a subprocess: a missing OSMesa makes ``import mujoco``
itself fail, and PyOpenGL's platform cannot change once it is loaded)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

GL_BACKENDS = ("egl", "osmesa")
NO_GL = "no OpenGL backend for offscreen rendering: install EGL (libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL"


class RenderError(RuntimeError):
    """This machine cannot render or write the requested output (the inputs were fine)."""


class NoGLBackend(RenderError):
    pass


_PROBE = r"""
import os, sys
import mujoco
m = mujoco.MjModel.from_xml_string(
    "<mujoco><worldbody><light pos='0 0 2'/><geom type='sphere' size='.1'/></worldbody></mujoco>")
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, height=16, width=16)
r.update_scene(d)
img = r.render()
r.close()
sys.stdout.write("ok %d\n" % int(img.max()))
sys.stdout.flush()
os._exit(0)  # skip the GL libraries' exit handlers (OSMesa's can fail at interpreter exit)
"""


def probe_gl_backend(name: str, timeout: float = 60.0) -> str | None:
    """None if ``MUJOCO_GL=name`` renders offscreen in a fresh interpreter, else why not (one line)."""
    env = {**os.environ, "MUJOCO_GL": name}
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return f"no answer in {timeout:g} s"
    except OSError as exc:
        return f"cannot start {sys.executable}: {exc}"
    if proc.stdout.startswith("ok"):
        return None
    lines = [line.strip() for line in proc.stderr.splitlines() if line.strip()]
    reason = lines[-1] if lines else f"exit status {proc.returncode}"
    return reason if len(reason) <= 200 else reason[:197] + "..."


def select_gl_backend() -> str:
    """The offscreen GL backend to use, made active in this process (MUJOCO_GL if set, else EGL,
    else OSMesa); raises NoGLBackend with one clear message when none works."""
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested:
        reason = probe_gl_backend(requested)
        if reason is not None:
            raise NoGLBackend(
                f"MUJOCO_GL={requested} cannot render offscreen ({reason}); unset MUJOCO_GL to try "
                f"{' and '.join(GL_BACKENDS)}, or install EGL (libegl1) or OSMesa (libosmesa6)"
            )
        _activate(requested)
        return requested
    reasons = []
    for name in GL_BACKENDS:
        reason = probe_gl_backend(name)
        if reason is None:
            _activate(name)
            return name
        reasons.append(f"{name}: {reason}")
    raise NoGLBackend(f"{NO_GL} (tried {'; '.join(reasons)})")


def _activate(name: str) -> None:
    """Make ``mujoco.Renderer`` use backend ``name`` in this process. Before ``import mujoco`` setting
    MUJOCO_GL is enough; after it (mujoco picked its default, GLFW, at import) the renderer's
    GLContext class is swapped for the backend's own."""
    os.environ["MUJOCO_GL"] = name
    modules = [
        sys.modules[m]
        for m in ("mujoco.rendering.classic.gl_context", "mujoco.gl_context", "mujoco")
        if m in sys.modules
    ]
    if not modules:
        return
    chosen = getattr(modules[0], "_MUJOCO_GL", None)
    current = getattr(modules[0], "GLContext", None)
    if chosen == name and current is not None and "Missing" not in getattr(current, "__name__", ""):
        return
    if name not in GL_BACKENDS:  # glfw, glx...: only MuJoCo's own import-time choice can load these
        raise NoGLBackend(f"mujoco was imported before MUJOCO_GL={name} was set; set it before starting Python")
    try:
        context = importlib.import_module(f"mujoco.{name}").GLContext
    except Exception as exc:  # PyOpenGL already loaded for another platform, a missing library...
        raise NoGLBackend(
            f"cannot switch this process to MUJOCO_GL={name} ({type(exc).__name__}: {exc}); "
            f"set MUJOCO_GL={name} before starting Python"
        ) from None
    for module in modules:
        module.GLContext = context
