"""Devices: Warp and torch on one CUDA stream, so kernels and torch ops are ordered without syncs."""

from __future__ import annotations

import torch
import warp as wp

_configured: dict[str, object] = {}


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
