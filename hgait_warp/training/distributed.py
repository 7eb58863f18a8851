"""Multi-GPU training with torch.distributed: one process per GPU, started by torchrun.

``hgait train SPEC --gpus N`` replaces itself with
``python -m torch.distributed.run --standalone --nproc-per-node N -m cli train SPEC ...`` (``launch``);
``torchrun --standalone --nproc-per-node N -m cli train SPEC ...`` is the same run. Each process reads
torchrun's RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR and MASTER_PORT and joins the group (``setup``):
NCCL on ``cuda:LOCAL_RANK``, gloo on the CPU (N CPU processes: for tests and demos).

What each rank does (the whole contract, implemented in runner.py, ppo/ppo.py and train.py):

- **Its own worlds.** ``num_envs`` is per rank ("same envs per GPU"): N GPUs simulate N × num_envs
  worlds and the PPO batch of an iteration is N times larger (the minibatch count stays the spec's,
  so each minibatch is N times larger too). Rank r seeds its worlds (command RNG, resets) with
  ``seed + r`` and its learners' generators (action noise, minibatch order) with ``seed + 2r`` (low) and
  ``seed + 2r + 1`` (high), so that rank 0 is exactly a one-GPU run and no two streams coincide.
- **Identical learners.** Both policies start equal (torch's global seed, then a broadcast from rank 0);
  every optimiser step all-reduces (averages) the gradients; the statistics a step depends on — the
  minibatch's valid count, its mean KL (the adaptive lr) and its advantage mean and std (advantage
  normalisation) — are those of the union of the ranks' minibatches, from one all-reduce, and each rank's
  loss is weighted by its share of the valid samples. A step on N ranks is therefore the step one process
  would take on the union of their minibatches (tests/test_distributed.py), and the parameters, the Adam
  moments, the learning rate, the NaN guard's decisions stay identical on every rank.
- **Shared normalisers.** Each rank's observation normalisers merge their new samples into the shared
  statistics once per iteration, before the update (``EmpiricalNormalization.all_reduce_stats``).
- **One writer.** Only rank 0 prepares the run folder, writes metrics, TensorBoard, checkpoints, the
  exported controller and provenance, and prints; the logged rewards, costs and gait shares are summed
  over all ranks (losses are rank 0's own minibatches').
- **Stopping together.** Every iteration ends with an all-reduce of a stop flag (SIGINT/SIGTERM on any
  rank, or the time limit), so all ranks leave the loop at the same iteration; rank 0 then saves the
  checkpoint and everyone waits for it (a barrier) before exiting.
- **Checkpoints.** One file: rank 0's state at the top level (the one-GPU format) plus every other rank's
  worlds, episode counters and learners' noise states (generator and held draw; ``rank_states``).
  Resuming on the same number of GPUs (and envs) restores each rank exactly; on a different number,
  the learners, normalisers, curriculum and counters are restored, every rank's worlds start afresh,
  and ranks > 0 re-seed their generators.
"""

from __future__ import annotations

import importlib.util
import os
import pickle
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, NoReturn, TypeVar

import torch
import torch.distributed as dist
from torch import Tensor, nn

T = TypeVar("T")

TORCHRUN_VARS = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


# --------------------------------------------------------------------------- who am I
def launched() -> bool:
    """This process was started by torchrun (or anything else that sets its variables)."""
    return "RANK" in os.environ and "WORLD_SIZE" in os.environ


def env_rank() -> int:
    """The rank from the environment, before the group is joined (0 outside torchrun)."""
    return int(os.environ.get("RANK", "0"))


def env_world_size() -> int:
    """The world size from the environment, before the group is joined (1 outside torchrun)."""
    return int(os.environ.get("WORLD_SIZE", "1"))


def initialized() -> bool:
    return dist.is_available() and dist.is_initialized()


def rank() -> int:
    return dist.get_rank() if initialized() else 0


def world_size() -> int:
    return dist.get_world_size() if initialized() else 1


def is_main() -> bool:
    return rank() == 0


def distributed() -> bool:
    """More than one process takes part: the collectives below do something."""
    return world_size() > 1


# --------------------------------------------------------------------------- setup and teardown
def setup(device: str) -> str:
    """Join the process group torchrun describes (a no-op outside torchrun); return this rank's device.

    CUDA: backend NCCL, device ``cuda:LOCAL_RANK`` (whatever index ``device`` named). CPU: gloo.
    """
    if not launched() or initialized():
        return device
    local = int(os.environ.get("LOCAL_RANK", "0"))
    kwargs: dict[str, Any] = {"rank": int(os.environ["RANK"]), "world_size": int(os.environ["WORLD_SIZE"])}
    if device.startswith("cuda"):
        if local >= torch.cuda.device_count():
            raise RuntimeError(f"LOCAL_RANK {local}: this host has {torch.cuda.device_count()} CUDA device(s)")
        device = f"cuda:{local}"
        torch.cuda.set_device(local)  # torch's, NCCL's and the object collectives' device
        import warp as wp

        wp.set_device(device)  # Warp's default too (the env names its device everywhere; belt and braces)
        backend = "nccl"
    else:
        backend = "gloo"
    dist.init_process_group(backend, init_method="env://", **kwargs)
    return device


def teardown() -> None:
    if initialized():
        dist.destroy_process_group()


def quiet_unless_main(*consoles) -> None:
    """Ranks > 0 print nothing: silence the given rich consoles and Warp's messages."""
    if env_rank() == 0:
        return
    for console in consoles:
        console.quiet = True
    import warp as wp

    wp.config.quiet = True  # Warp < 1.19
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = wp.LOG_WARNING  # Warp >= 1.19: no greeting, no module-load lines


# --------------------------------------------------------------------------- collectives
def _device_of_group() -> torch.device:
    """Where collectives' tensors must live: the current CUDA device under NCCL, else the CPU."""
    if initialized() and dist.get_backend() == "nccl":
        return torch.device("cuda", torch.cuda.current_device())
    return torch.device("cpu")


def barrier() -> None:
    if distributed():
        dist.barrier()


def on_main(fn: Callable[[], T]) -> T:
    """Run ``fn`` on rank 0 only and hand its result to every rank; an exception it raises is raised on
    every rank (so that rank 0's "run folder exists" does not leave the others waiting forever)."""
    if not distributed():
        return fn()
    box: list[Any] = [None]
    if is_main():
        try:
            box[0] = ("ok", fn())
        except Exception as exc:  # noqa: BLE001 - re-raised below, on every rank
            try:
                pickle.dumps(exc)
            except Exception:  # noqa: BLE001
                exc = RuntimeError(f"{type(exc).__name__}: {exc}")
            box[0] = ("error", exc)
    dist.broadcast_object_list(box, src=0, device=_device_of_group())
    kind, value = box[0]
    if kind == "error":
        raise value
    return value


def max_over_ranks(values: Iterable[float]) -> list[float]:
    """Element-wise maximum of a few numbers over all ranks (the stop flag)."""
    values = list(values)
    if not distributed():
        return values
    t = torch.tensor(values, dtype=torch.float64, device=_device_of_group())
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return t.tolist()


def sum_over_ranks(tensors: dict[str, Tensor]) -> dict[str, Tensor]:
    """The sum over all ranks of each tensor of a dict (same keys and shapes everywhere), in one all-reduce."""
    if not distributed():
        return tensors
    items = list(tensors.items())
    flat = torch.cat([t.detach().reshape(-1).to(torch.float64) for _, t in items])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    out, offset = {}, 0
    for key, t in items:
        out[key] = flat[offset : offset + t.numel()].view(t.shape).to(t.dtype)
        offset += t.numel()
    return out


def gather_to_main(obj: Any) -> list[Any] | None:
    """Every rank's ``obj`` as a list on rank 0 (None on the others)."""
    if not distributed():
        return [obj]
    out = [None] * world_size() if is_main() else None
    dist.gather_object(obj, out, dst=0)  # under NCCL through the current CUDA device (setup set it)
    return out


def broadcast_modules(modules: Iterable[nn.Module | None]) -> None:
    """Make every rank's parameters and buffers equal to rank 0's."""
    if not distributed():
        return
    for module in modules:
        if module is None:
            continue
        for t in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(t.data, src=0)


# --------------------------------------------------------------------------- the launcher
def torchrun_command(nproc: int, cli_args: list[str]) -> list[str]:
    """``python -m torch.distributed.run --standalone --nproc-per-node N -m cli ARGS``; --standalone picks
    a free port on this host, so that two runs side by side do not collide."""
    return [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        f"--nproc-per-node={nproc}",
        "-m",
        "cli",
        *cli_args,
    ]


def launch(nproc: int, cli_args: list[str]) -> NoReturn:
    """Replace this process with torchrun running ``hgait ARGS`` on ``nproc`` processes.

    An exec, not a child: the terminal's Ctrl-C and a ``kill`` reach torchrun directly, which forwards them
    to the workers (and gives them 30 s to save a checkpoint); the exit status is torchrun's.
    """
    env = dict(os.environ)
    root = str(Path(importlib.util.find_spec("cli").origin).parents[1])  # where cli lives, installed or not
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    env.setdefault("OMP_NUM_THREADS", "1")  # torchrun's own default, without its warning
    argv = torchrun_command(nproc, cli_args)
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(argv[0], argv, env)
