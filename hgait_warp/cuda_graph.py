"""CUDA graphs for code that never syncs with the host: run it op by op once, capture it the second time,
replay the capture from then on — one launch instead of thousands of small ones."""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Callable, Iterator, Sequence
from typing import Generic, TypeVar

import torch

T = TypeVar("T")
Capture = Callable[[Callable[[], T], Sequence[torch.Generator]], tuple[torch.cuda.CUDAGraph, T]]


class GraphCaptureError(RuntimeError):
    """Capturing a function into a CUDA graph failed (it synced with the host, or used an op that
    cannot be captured)."""


@contextlib.contextmanager
def collector_held() -> Iterator[None]:
    """Collect garbage now and hold the collector off until the block ends. A capture breaks if a CUDA graph
    that has become garbage (a learner's or runner's: they sit in reference cycles) is freed inside it, and
    the cyclic collector may run at any allocation; torch's own ``torch.cuda.graph`` collects first too."""
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def capture(fn: Callable[[], T], generators: Sequence[torch.Generator] = ()) -> tuple[torch.cuda.CUDAGraph, T]:
    """Capture ``fn``'s torch ops on the current stream (on a side stream if that is the default one, which
    cannot capture). Returns (graph, what fn returned): ``replay()``
    reruns every op on the same memory, and fn's returned tensors hold each replay's results.
    ``generators`` (torch generators fn draws from) are registered with the graph: each replay draws new
    numbers, and their states advance as they would op by op, so checkpoints resume exactly."""
    graph = torch.cuda.CUDAGraph()
    for generator in generators:
        graph.register_generator_state(generator)
    stream = torch.cuda.current_stream()
    with collector_held(), torch.cuda.graph(graph, stream=None if stream == torch.cuda.default_stream() else stream):
        result = fn()
    return graph, result


class Graphed(Generic[T]):
    """``fn`` as a CUDA graph: the first call runs it op by op (lazy initialisations — cuBLAS handles,
    optimiser state, Warp modules — stay out of the graph), the second captures and replays it, later
    calls replay. Each call returns fn's result; after a replay these are the graph's own tensors, which
    the next replay overwrites. ``capture_fn`` may wrap ``capture`` (Warp's launches: device.capture_graph);
    ``what`` names fn in the GraphCaptureError a failed capture raises."""

    def __init__(
        self, what: str, fn: Callable[[], T], generators: Sequence[torch.Generator] = (), capture_fn: Capture = capture
    ):
        self.what, self.fn, self.generators, self.capture_fn = what, fn, list(generators), capture_fn
        self.graph: torch.cuda.CUDAGraph | None = None
        self._result: T | None = None
        self._warmed_up = False

    def __call__(self) -> T:
        if self.graph is None:
            if not self._warmed_up:
                self._warmed_up = True
                return self.fn()
            try:
                self.graph, self._result = self.capture_fn(self.fn, self.generators)
            except RuntimeError as exc:
                raise GraphCaptureError(f"capturing {self.what} into a CUDA graph failed ({exc})") from exc
        self.graph.replay()
        return self._result
