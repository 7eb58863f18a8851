"""What Warp prints: by default nothing of its greeting and per-module load lines, one line on stderr
when kernels are being compiled, and its warnings and errors on stderr as always; ``verbose`` brings
every message back, on stderr, so stdout carries only a command's own (machine) output.

``configure`` takes effect before Warp initialises, without importing it: a command that never
touches Warp (``hgait validate``) does not pay for its import.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from typing import TextIO

COMPILE_NOTICE = "compiling Warp kernels (first run ≈ 40 s; cached in the kernel cache afterwards)"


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


def apply(warp_module, verbose: bool) -> None:
    """Route an imported (not yet initialised) Warp's messages through ``WarpLogger``."""
    wp = warp_module
    if hasattr(wp, "set_logger") and hasattr(wp, "LOG_INFO"):
        wp.config.log_level = wp.LOG_INFO  # module loads reach the logger, which keeps them quiet
        wp.set_logger(WarpLogger(verbose))
    else:  # older Warp: no logger to route through
        wp.config.quiet = not verbose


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
