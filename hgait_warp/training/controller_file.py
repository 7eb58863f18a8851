"""Read an exported controller (``controller.pt``) without running anything from the file.

``torch.jit.load`` unpickles the archive with a pickler that can be made to run code, and then runs the
TorchScript code the archive carries: a controller from a shared or downloaded run folder must not get
either. The file is a zip archive; this reads only its tensors (``data.pkl`` through an unpickler that
admits the archive's own module records, tensors and nothing else) and its ``spec.yaml``, rebuilds the
``Controller`` from this package's code and that spec, and loads the tensors into it: what runs is
this package's code with the file's numbers.
"""

from __future__ import annotations

import io
import math
import pickle
import re
import zipfile
from pathlib import Path

import torch

from gaitspec.io import spec_from_yaml
from hgait_warp.gait.constants import gait_constants
from hgait_warp.ppo.modules import mlp

# TorchScript names the class after its module (files from before hgait_warp.training say hgait_warp.export)
# and mangles a class scripted more than once in a process (___torch_mangle_N).
CONTROLLER_CLASS = re.compile(r"__torch__\.hgait_warp\.(training\.)?export(\.___torch_mangle_\d+)?\.Controller")
_STORAGE_DTYPES = {
    "FloatStorage": torch.float32,
    "DoubleStorage": torch.float64,
    "HalfStorage": torch.float16,
    "BFloat16Storage": torch.bfloat16,
    "LongStorage": torch.int64,
    "IntStorage": torch.int32,
    "ShortStorage": torch.int16,
    "CharStorage": torch.int8,
    "ByteStorage": torch.uint8,
    "BoolStorage": torch.bool,
}


class ControllerFileError(Exception):
    """Not an hgait controller, or one that holds more than tensors and plain data."""


class _Record:
    """A TorchScript module as the archive pickles it: its attributes, nothing callable."""

    qualname = ""


def _rebuild_tensor(storage: torch.Tensor, offset: int, size, stride, requires_grad=False, hooks=None, *_):
    return storage.as_strided(tuple(size), tuple(stride), int(offset)).clone()


class _TensorsOnly(pickle.Unpickler):
    def __init__(self, data: bytes, archive: zipfile.ZipFile, prefix: str):
        super().__init__(io.BytesIO(data))
        self._archive, self._prefix, self._storages = archive, prefix, {}

    def find_class(self, module: str, name: str):
        if module == "__torch__" or module.startswith("__torch__."):
            return type(name, (_Record,), {"qualname": f"{module}.{name}"})
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            return _rebuild_tensor
        if (module, name) == ("collections", "OrderedDict"):
            return dict  # only the empty backward-hooks dict of a tensor
        if module == "torch" and name in _STORAGE_DTYPES:
            return _STORAGE_DTYPES[name]
        raise pickle.UnpicklingError(f"refused global {module}.{name}")

    def persistent_load(self, pid):
        kind, dtype, key, _location, numel = pid
        if kind != "storage" or not isinstance(dtype, torch.dtype) or not isinstance(key, str):
            raise pickle.UnpicklingError(f"refused persistent id {pid!r}")
        if key not in self._storages:
            raw = self._archive.read(f"{self._prefix}data/{key}")
            size = torch.empty((), dtype=dtype).element_size()
            if len(raw) < int(numel) * size:
                raise pickle.UnpicklingError(f"storage {key} is cut short")
            flat = torch.frombuffer(bytearray(raw[: int(numel) * size]), dtype=torch.uint8)
            self._storages[key] = flat.view(dtype) if int(numel) else torch.empty(0, dtype=dtype)
        return self._storages[key]


def _tensors(record: _Record, prefix: str = "") -> dict[str, torch.Tensor]:
    out = {}
    for name, value in vars(record).items():
        if isinstance(value, torch.Tensor):
            out[prefix + name] = value
        elif isinstance(value, _Record):
            out.update(_tensors(value, f"{prefix}{name}."))
    return out


def read_controller(path: Path) -> tuple[torch.nn.Module, str]:
    """The controller in ``path`` rebuilt from its tensors and spec (TorchScript of this package's code),
    and the spec YAML it was trained with. ``ControllerFileError`` for anything else."""
    controller, spec_yaml = read_controller_module(path)
    return torch.jit.script(controller), spec_yaml


def read_controller_module(path: Path) -> tuple[torch.nn.Module, str]:
    """``read_controller`` before scripting: the in-process ``export.Controller`` (what the ONNX export
    traces) and the spec YAML."""
    if Path(path).suffix.lower() == ".onnx":  # deployment's format: no spec inside to rebuild the policies from
        raise ControllerFileError(
            f"{path}: an ONNX controller is for deployment (onnxruntime); evaluate and play read the TorchScript "
            "controller.pt written beside it (or its run folder)"
        )
    try:
        with zipfile.ZipFile(path) as archive:
            pickles = [n for n in archive.namelist() if n.count("/") == 1 and n.endswith("/data.pkl")]
            if len(pickles) != 1:
                raise ControllerFileError(f"{path}: not an hgait controller (no TorchScript archive)")
            prefix = pickles[0][: -len("data.pkl")]
            spec_yaml = archive.read(f"{prefix}extra/spec.yaml").decode()
            root = _TensorsOnly(archive.read(pickles[0]), archive, prefix).load()
    except ControllerFileError:
        raise
    except pickle.UnpicklingError as exc:
        raise ControllerFileError(
            f"{path}: refused to load: {exc} (a controller holds only tensors and plain data)"
        ) from None
    except Exception as exc:  # noqa: BLE001 - a foreign zip, a truncated file, an archive without spec.yaml
        raise ControllerFileError(f"{path}: not an hgait controller ({type(exc).__name__}: {exc})") from None
    if not isinstance(root, _Record) or not CONTROLLER_CLASS.fullmatch(root.qualname):
        raise ControllerFileError(f"{path}: not an hgait controller (a TorchScript module of another kind)")
    spec = spec_from_yaml(spec_yaml, source=f"{path}:spec.yaml")
    try:
        controller = _rebuild(spec, root)
    except (AttributeError, TypeError, ValueError, RuntimeError) as exc:  # a record that is not a controller's
        raise ControllerFileError(
            f"{path}: not an hgait controller of its own spec ({str(exc).splitlines()[0]})"
        ) from None
    controller.requires_grad_(False)  # as export_controller scripts it
    return controller.eval(), spec_yaml


def _rebuild(spec, root: _Record) -> torch.nn.Module:
    from hgait_warp.training.export import Controller, Normalizer

    k = gait_constants(spec)

    def clip(norm: _Record) -> float:
        value = float(norm.clip)
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"observation clip {value}")
        return value

    low = spec.policy.low
    low_actor = mlp(k.num_obs_low, low.hidden, k.num_actions, low.activation, 1.0)
    low_norm = Normalizer(torch.zeros(k.num_obs_low), torch.ones(k.num_obs_low), clip(root.low_norm))
    high_actor = high_norm = None
    if k.hierarchical:
        high = spec.policy.high
        high_actor = mlp(1, high.hidden, 1, high.activation, 1.0, monotone=high.monotone)
        high_norm = Normalizer(torch.zeros(1), torch.ones(1), clip(root.high_norm))
    metadata = getattr(root, "metadata", "")
    controller = Controller(
        k, low_actor, low_norm, high_actor, high_norm, metadata if isinstance(metadata, str) else ""
    )
    controller.load_state_dict(_tensors(root), strict=True)
    return controller
