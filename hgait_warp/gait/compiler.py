"""The spec → Warp kernel compiler.

``compile_gait(spec)`` gathers the spec's constants (``constants.py``) and builds the kernels of
``cpg.py``, ``costs.py``, ``episode.py`` and ``observations.py`` as closures over them, so the phase
table, band edges, weights and parameters are compile-time constants. Kernels are cached by the
constants' identity: the same spec twice compiles once, and specs that differ in any baked number
get their own kernels (Warp hashes the captured constants into each module's name).

As in MuJoCo Warp (and ``sim/state_kernels.py``), a kernel's parameters come in three groups: the
model (launch-time constants such as a seed), the per-env data it only reads (``_in``), and the data
it writes (``_out``, read first or not), in the order of the launch's ``inputs=`` and ``outputs=``.
A parameter's stem is the name of the env buffer passed to it (``GaitEnv.buf``, ``LaikagoWorld``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from gaitspec import GaitSpec
from hgait_warp.gait.constants import GaitConstants, gait_constants
from hgait_warp.gait.costs import make_costs
from hgait_warp.gait.cpg import make_joint_targets, make_select_gait, make_synchronize
from hgait_warp.gait.episode import make_advance_episode
from hgait_warp.gait.observations import make_observation_noise, make_observe_low


@dataclass(frozen=True)
class GaitKernels:
    constants: GaitConstants
    select_gait: Any
    synchronize: Any
    joint_targets: Any
    costs: Any
    advance_episode: Any
    observe_low: Any
    observation_noise: Any = None  # None: the spec adds no observation noise

    def modules(self) -> list:
        """The Warp modules of the kernels an env launches (one per factory-made kernel; the synchronizer
        only in a hierarchical controller), for ``wp.force_load``."""
        skip = {"constants"} | (set() if self.constants.hierarchical else {"synchronize"})
        kernels = (getattr(self, f.name) for f in fields(self) if f.name not in skip)
        return [k.module for k in kernels if k is not None]


_CACHE: dict[str, GaitKernels] = {}


def compile_gait(spec: GaitSpec) -> GaitKernels:
    """The kernels specialised to ``spec`` (built once per distinct set of constants)."""
    k = gait_constants(spec)
    key = k.key()
    if key not in _CACHE:
        _CACHE[key] = GaitKernels(
            constants=k,
            select_gait=make_select_gait(k),
            synchronize=make_synchronize(k),
            joint_targets=make_joint_targets(k),
            costs=make_costs(k),
            advance_episode=make_advance_episode(k),
            observe_low=make_observe_low(k),
            observation_noise=make_observation_noise(k),
        )
    return _CACHE[key]


def compiled_count() -> int:
    """How many distinct kernel sets this process has built."""
    return len(_CACHE)
