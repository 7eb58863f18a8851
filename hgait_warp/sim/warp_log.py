"""What Warp prints: by default nothing of its greeting and per-module load lines, one line on stderr
when kernels are being compiled, and its warnings and errors on stderr as always (less its native
"no CUDA driver" line on a CPU-only machine, which the commands say in their own words); ``verbose``
brings every message back, on stderr, so stdout carries only a command's own (machine) output.

``configure`` takes effect before Warp initialises, without importing it: a command that never
touches Warp (``hgait validate``) does not pay for its import.
"""

from __future__ import annotations

import functools
import importlib.abc
import importlib.machinery
import os
import sys
import tempfile
from typing import TextIO

COMPILE_NOTICE = "compiling Warp kernels (first run ≈ 40 s; cached in the kernel cache afterwards)"
# printed by Warp's native library (fprintf, so no logger sees it) whenever a machine has no GPU driver
NO_DRIVER_LINE = "Could not find or load the NVIDIA CUDA driver"


class WarpLogger:
    """A Warp logger (``wp.set_logger``): info/debug on ``stream`` only when ``verbose``; else just
    one notice at the first module Warp had to compile."""

    def __init__(self, verbose: bool = False, stream: TextIO | None = None):
        self.verbose = verbose
        self.stream = stream
        self.compiling_noticed = False

    def _write(self, message: str) -> None:
        out = self.stream or sys.stderr
        out.write(message + "\n")
        out.flush()

    def debug(self, message: str) -> None:
        if self.verbose:
            self._write(message)

    def info(self, message: str) -> None:
        if self.verbose:
            self._write(message)
        elif "(compiled)" in message and not self.compiling_noticed:
            self.compiling_noticed = True
            self._write(COMPILE_NOTICE)

    def warning(self, message: str, category=None, stacklevel: int = 1) -> None:
        from warp._src.logger import LoggerBasic

        LoggerBasic().warning(message, category, stacklevel + 1)

    def error(self, message: str) -> None:
        self._write("Warp Error: " + message)


def without_native_line(fn, line: str):
    """``fn`` with what it writes to file descriptor 2 passed on to stderr, less the lines holding ``line``."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        sys.stderr.flush()
        saved = os.dup(2)
        with tempfile.TemporaryFile() as caught:
            os.dup2(caught.fileno(), 2)
            try:
                return fn(*args, **kwargs)
            finally:
                sys.stderr.flush()
                os.dup2(saved, 2)
                os.close(saved)
                caught.seek(0)
                kept = [t for t in caught.read().decode(errors="replace").splitlines(True) if line not in t]
                sys.stderr.write("".join(kept))
                sys.stderr.flush()

    return wrapped


def apply(warp_module, verbose: bool) -> None:
    """Route an imported (not yet initialised) Warp's messages through ``WarpLogger``."""
    wp = warp_module
    if hasattr(wp, "set_logger") and hasattr(wp, "LOG_INFO"):
        wp.config.log_level = wp.LOG_INFO  # module loads reach the logger, which keeps them quiet
        wp.set_logger(WarpLogger(verbose))
    else:  # older Warp: no logger to route through
        wp.config.quiet = not verbose
    runtime = getattr(getattr(getattr(wp, "_src", None), "context", None), "Runtime", None)
    if not verbose and runtime is not None and not hasattr(runtime.__init__, "__wrapped__"):
        runtime.__init__ = without_native_line(runtime.__init__, NO_DRIVER_LINE)  # the driver probe runs here


class _AfterImport(importlib.abc.MetaPathFinder):
    """Runs ``apply`` right after ``import warp`` executes, whoever imports it first."""

    def __init__(self, verbose: bool):
        self.verbose = verbose

    def find_spec(self, name, path, target=None):
        if name != "warp":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return spec
        loader, verbose = spec.loader, self.verbose

        class Loader(importlib.abc.Loader):
            def create_module(self, s):
                return loader.create_module(s)

            def exec_module(self, module):
                loader.exec_module(module)
                apply(module, verbose)

        spec.loader = Loader()
        return spec


def configure(verbose: bool = False) -> None:
    """Quiet Warp (or, ``verbose``, all of it on stderr) for this process, before it initialises."""
    for finder in [f for f in sys.meta_path if isinstance(f, _AfterImport)]:
        sys.meta_path.remove(finder)
    if "warp" in sys.modules:
        apply(sys.modules["warp"], verbose)
    else:
        sys.meta_path.insert(0, _AfterImport(verbose))
