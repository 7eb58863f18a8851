"""Devices: Warp and torch on one CUDA stream, so kernels and torch ops are ordered without syncs and one
CUDA graph can hold both."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from typing import TypeVar

import torch
import warp as wp

from hgait_warp.cuda_graph import capture, collector_held

_configured: dict[str, torch.cuda.Stream] = {}
T = TypeVar("T")


def use_shared_stream(device: str) -> None:
    """Make Warp launch on a torch stream of ``device`` (a non-default one, so CUDA graphs can be
    captured on it) and make it torch's current stream. A no-op on the CPU."""
    wp.init()
    if not wp.get_device(device).is_cuda or device in _configured:
        return
    stream = torch.cuda.Stream(device=torch.device(device))
    torch.cuda.set_stream(stream)
    wp.set_stream(wp.stream_from_torch(stream), device=device)
    _configured[device] = stream


def preload_modules(device: str, modules: Sequence[object]) -> None:
    """Load Warp ``modules`` (``wp.Module`` objects or module names) on ``device``, compiling on a cold
    kernel cache in parallel (one thread per module up to the core count) rather than one by one at each
    module's first launch; from a warm cache this only loads what the first launch would have loaded."""
    wp.init()
    # a name not imported (another MuJoCo Warp's layout) is left to load, or not, at its first launch
    resolved = [
        wp.get_module(m) if isinstance(m, str) else m for m in modules if not isinstance(m, str) or m in sys.modules
    ]
    workers = min(len(resolved), os.cpu_count() or 1)
    wp.force_load(device=device, modules=resolved, max_workers=workers if workers > 1 else 0)


def resolve_device(name: str) -> str:
    """``auto`` → ``cuda:0`` when a GPU is there, else ``cpu``; checks that the device exists."""
    wp.init()
    if name == "auto":
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    if name == "cuda":
        name = "cuda:0"
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise ValueError(f"device {name!r} asked for, but Warp finds no CUDA device here (use --device cpu)")
    wp.get_device(name)  # raises for an unknown name
    return name


def capture_graph(device: str, fn: Callable[[], T], generators: Sequence[torch.Generator] = ()) -> tuple[object, T]:
    """``cuda_graph.capture`` of ``fn``'s torch ops and Warp launches together, on the shared stream of
    ``device`` (``use_shared_stream`` first). Warp is told of the capture (``external=True``) so that
    MuJoCo Warp's solver loop becomes a conditional graph node instead of a host-synced loop."""

    def fn_with_warp() -> T:
        wp.capture_begin(device=device, force_module_load=False, external=True)
        try:
            return fn()
        finally:
            wp.capture_end(device=device)

    with torch.cuda.stream(_configured[device]):
        return capture(fn_with_warp, generators)


def capture_launches(device: str, launches: Callable[[], None]) -> wp.Graph:
    """Warp's launches in ``launches()`` captured as one graph on ``device`` (``wp.capture_launch`` replays it)."""
    with collector_held(), wp.ScopedCapture(device=device) as capture:
        launches()
    return capture.graph


def replayed(fn: Callable[[], None], device: str) -> Callable[[], None]:
    """``fn`` replayed as a CUDA graph on a GPU (captured after one call that loads its modules); ``fn``
    itself on the CPU."""
    if not wp.get_device(device).is_cuda:
        return fn
    fn()
    graph = capture_launches(device, fn)
    return lambda: wp.capture_launch(graph)
