"""Checkpoints that survive Ctrl-C and kill -9: written to a temp file, fsynced, renamed into place.

Loading one never runs code from it: run folders are shared, downloaded and copied between machines, and
a pickle can call anything. ``torch.load(weights_only=True)`` admits only tensors and plain data, plus
the few NumPy types the env's state is saved as (``SAFE_GLOBALS``); anything else is refused.
"""

from __future__ import annotations

import io
import os
import pickle
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch


class CheckpointError(Exception):
    """A checkpoint that is missing, unreadable, unsafe to load, or from another spec."""


# The env's state (env.state_dict) holds NumPy arrays of plain numbers: what unpickling one needs.
_reconstruct = np.ndarray.__reduce__(np.zeros(1))[0]  # numpy._core (NumPy 2) or numpy.core (1.x)
SAFE_GLOBALS = [
    _reconstruct,
    (_reconstruct, "numpy.core.multiarray._reconstruct"),  # as a NumPy 1.x run wrote it
    (_reconstruct, "numpy._core.multiarray._reconstruct"),
    np.ndarray,
    np.dtype,
    bytes,
    *(
        type(np.dtype(t))
        for t in [
            np.bool_,
            np.int8,
            np.int16,
            np.int32,
            np.int64,
            np.uint8,
            np.uint16,
            np.uint32,
            np.uint64,
            np.float16,
            np.float32,
            np.float64,
        ]
    ),
]


def safe_torch_load(path: Path, what: str, map_location: str = "cpu") -> Any:
    """``torch.load`` that cannot run code: ``CheckpointError`` names ``path`` for a file that holds
    anything but tensors, plain data and NumPy arrays of numbers, or that does not load at all."""
    try:
        with torch.serialization.safe_globals(SAFE_GLOBALS):
            payload = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        if "Weights only load failed" in str(exc):
            found = re.search(r"GLOBAL (\S+)", str(exc))
            raise CheckpointError(
                f"{path}: refused to load: it holds {found.group(1) if found else 'an object'}, not only tensors "
                f"and plain data, and unpickling it could run code; an {what} never does"
            ) from None
        raise CheckpointError(f"{path}: not a readable {what} (UnpicklingError: {exc})") from None
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a truncated or foreign file
        raise CheckpointError(f"{path}: not a readable {what} ({type(exc).__name__}: {exc})") from None
    if _has_objects(payload):
        raise CheckpointError(f"{path}: refused to load: it holds an array of Python objects; an {what} never does")
    return payload


def _has_objects(x: Any) -> bool:
    if isinstance(x, dict):
        return any(_has_objects(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return any(_has_objects(v) for v in x)
    return isinstance(x, np.ndarray) and x.dtype.hasobject


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` so that ``path`` holds either its old content or all of the new, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)  # mkstemp's 0600 would hide checkpoints from the group
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)  # make the rename itself durable
        finally:
            os.close(dir_fd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path: Path, map_location: str = "cpu") -> dict[str, Any]:
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    if path.is_dir():
        raise CheckpointError(f"{path}: is a directory, expected a checkpoint file")
    payload = safe_torch_load(path, "hgait checkpoint", map_location)
    if not isinstance(payload, dict) or payload.get("format") != "hgait-checkpoint-1":
        raise CheckpointError(f"{path}: not an hgait checkpoint")
    return payload
