"""Devices: Warp and torch on one CUDA stream, so kernels and torch ops are ordered without syncs and one
CUDA graph can hold both."""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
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
    """Load Warp ``modules`` on ``device``, compiling on a cold kernel cache in parallel (one thread per module
    up to the core count) rather than one by one at each module's first launch; from a warm cache this only
    loads what the first launch would have loaded. Each is a ``wp.Module``, a module name, or a
    ``(wp.Module, block_dim)`` pair from ``dry_launches`` (a tiled kernel's module loads for its block size)."""
    wp.init()
    dev = wp.get_device(device)
    by_block: dict[int | None, dict[wp.Module, None]] = {}
    for m in modules:
        module, block_dim = m if isinstance(m, tuple) else (m, None)
        if isinstance(module, str):
            if module not in sys.modules:  # a name not imported is left to load, or not, at its first launch
                continue
            module = wp.get_module(module)
        if block_dim is not None and (dev.context, block_dim) in module.execs:  # loaded: no thread pool for it
            continue
        by_block.setdefault(block_dim, {})[module] = None
    workers = os.cpu_count() or 1
    for block_dim, group in by_block.items():  # one block size at a time, its modules in parallel
        # the largest first (kernels and functions as their size), so that no long compile starts last
        ordered = sorted(group, key=lambda m: -(len(m.kernels) + len(m.functions)))
        n = min(len(ordered), workers)
        wp.force_load(device=device, modules=ordered, block_dim=block_dim, max_workers=n if n > 1 else 0)


def dry_launches(device: str, fn: Callable[[], object]) -> list[tuple[wp.Module, int]]:
    """The (module, block size) of every kernel ``fn()`` launches on ``device``, found without launching any:
    ``fn`` runs with ``wp.launch`` and ``wp.launch_tiled`` recording instead, and ``wp.capture_while`` and
    ``wp.capture_if`` running each body once. For graph-capturable code (no host read steers its launches) on
    data it may leave wrong, a throwaway copy: on a cold cache its modules then compile in parallel
    (``preload_modules``) instead of one by one at their first launch."""
    from warp._src.context import _resolve_launch_block_dim

    found: dict[tuple[wp.Module, int], None] = {}

    def record(kernel, dim, *args, block_dim=None, device=None, **kwargs):
        sizes = dim if isinstance(dim, (tuple, list)) else (dim,)
        if math.prod(sizes) > 0:  # Warp loads nothing for an empty launch
            found[(kernel.module, _resolve_launch_block_dim(wp.get_device(device), block_dim))] = None

    def record_tiled(kernel, *args, dim, block_dim, device=None, **kwargs):
        record(kernel, dim, block_dim=block_dim, device=device)

    def body_once(condition, while_body, stream=None, **kwargs):
        if callable(while_body):
            while_body(**kwargs)

    def both_branches(condition, on_true=None, on_false=None, stream=None, **kwargs):
        for branch in (on_true, on_false):
            if callable(branch):
                branch(**kwargs)

    stand_ins = {
        "launch": record,
        "launch_tiled": record_tiled,
        "capture_while": body_once,
        "capture_if": both_branches,
    }
    real = {name: getattr(wp, name) for name in stand_ins}
    try:
        for name, stand_in in stand_ins.items():
            setattr(wp, name, stand_in)
        with wp.ScopedDevice(device):
            fn()
    finally:
        for name, fn_real in real.items():
            setattr(wp, name, fn_real)
    return list(found)


@contextmanager
def matmul_precision(level: str) -> Iterator[None]:
    """torch's float32 matmul precision at ``level`` inside (``train.matmul_precision``), as it was after: the
    setting is the process's, and an evaluation beside a training run keeps its own."""
    before = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision(level)
    try:
        yield
    finally:
        torch.set_float32_matmul_precision(before)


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
