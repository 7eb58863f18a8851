"""``hgait bench``: physics ceiling, env step, gait kernels vs eager torch, training, memory.

Every figure of one env count is measured in the same process on the same model, so the ratios
are the numbers that matter; absolute numbers always carry the device name.
"""

from __future__ import annotations

import gc
import importlib.metadata
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import mujoco_warp as mjw
import torch
import warp as wp

from gaitspec import GaitSpec
from hgait_warp.sim.device import replayed
from hgait_warp.sim.world import LaikagoWorld


@dataclass
class BenchRow:
    num_envs: int
    physics_steps_per_s: float  # graph-captured mujoco_warp.step alone, world-steps/s
    env_steps_per_s: float  # full low-level step (decimated physics + state + gait kernels + obs)
    env_vs_physics: float  # env steps/s × decimation / physics steps/s
    gait_kernels_ms: float  # the compiled gait kernels of one low-level step
    eager_torch_ms: float  # the same math as eager torch ops
    kernels_speedup: float  # eager / kernels
    kernels_share_of_step: float  # kernels / env step time
    train_env_steps_per_s: float  # full PPO iterations (rollout + update)
    train_vs_physics: float  # train env steps/s × decimation / physics steps/s
    rollout_ms: float  # one iteration's rollout: env steps + policy act + storage + logging
    rollout_env_ms: float  # of which the env steps (rollout steps × the env step time above)
    rollout_eager_ms: float  # the same rollout op by op, without the rollout's CUDA graph (CPU: = rollout_ms)
    update_ms: float  # one iteration's PPO updates (both levels)
    update_eager_ms: float  # the same updates op by op, without their CUDA graphs (CPU: = update_ms)
    bytes_per_env: float  # device memory of env + learners at training's peak (CUDA: graph pools included), per env
    max_envs_estimate: int  # device memory free at start / bytes per env: the most envs that train
    randomized_env_steps_per_s: float = (
        math.nan
    )  # the env step with domain randomisation (the spec's, else BENCH_RANDOMIZATION)
    nominal_env_steps_per_s: float = math.nan  # the env step with it off
    randomization_cost: float = math.nan  # randomised / nominal step time - 1
    # the ceiling's bare mujoco_warp.step from the training's own states after its iterations (walking, contacts of
    # every gait phase) instead of the standing pose: what the rollout's physics costs, and training's share of it
    physics_at_training_states_per_s: float = math.nan
    train_vs_physics_at_training_states: float = math.nan


def array_bytes(*objects, _seen: set | None = None) -> int:
    """Bytes held by the Warp arrays and torch tensors reachable from ``objects`` (attributes, dicts,
    lists, modules, optimizers), each counted once: the device memory an env and its learners own."""
    seen = set() if _seen is None else _seen
    total = 0
    for obj in objects:
        if id(obj) in seen or obj is None or isinstance(obj, (str, bytes, int, float, bool)):
            continue
        seen.add(id(obj))
        if isinstance(obj, wp.array):
            total += obj.capacity if obj.is_contiguous else obj.size * wp.types.type_size_in_bytes(obj.dtype)
        elif isinstance(obj, torch.Tensor):
            if obj.untyped_storage().data_ptr() not in seen:
                seen.add(obj.untyped_storage().data_ptr())
                total += obj.untyped_storage().nbytes()
        elif isinstance(obj, torch.nn.Module):
            total += array_bytes(*obj.state_dict(keep_vars=True).values(), _seen=seen)
        elif isinstance(obj, torch.optim.Optimizer):
            total += array_bytes(*[v for st in obj.state.values() for v in st.values()], _seen=seen)
        elif isinstance(obj, dict):
            total += array_bytes(*obj.values(), _seen=seen)
        elif isinstance(obj, (list, tuple)):
            total += array_bytes(*obj, _seen=seen)
        elif hasattr(obj, "__dict__") and type(obj).__module__.split(".")[0] in ("hgait_warp", "mujoco_warp", "types"):
            total += array_bytes(*vars(obj).values(), _seen=seen)
    return total


def _free_host_memory() -> int:
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def _sync(device: str) -> None:
    wp.synchronize_device(device)
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def timed(fn: Callable[[], None], device: str, repeats: int, warmup: int = 2) -> float:
    """Seconds per call of ``fn`` (after ``warmup`` calls)."""
    for _ in range(warmup):
        fn()
    _sync(device)
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    _sync(device)
    return (time.perf_counter() - start) / repeats


# ---------------------------------------------------------------- the world alone
BENCH_CHUNK_SECONDS = 0.1  # simulated time between the (untimed) resets of a benchmark


def timed_chunks(fn, calls: int, calls_per_chunk: int, reset, device: str) -> float:
    """Seconds spent in ``calls`` calls of ``fn``, in chunks of ``calls_per_chunk`` that each start
    from ``reset()`` (untimed), so every chunk measures the same standing, feet-only contact load.
    On CUDA ``fn`` is captured once as a CUDA graph (after a warm-up call that loads every module)
    and replayed; on the CPU it is called directly."""
    dev = wp.get_device(device)
    with wp.ScopedDevice(dev):
        run = replayed(fn, device)
        run()
        elapsed, done = 0.0, 0
        while done < calls:
            k = min(calls_per_chunk, calls - done)
            reset()
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            for _ in range(k):
                run()
            wp.synchronize_device(dev)
            elapsed += time.perf_counter() - t0
            done += k
        return elapsed


def physics_ceiling(spec: GaitSpec, num_envs: int, device: str = "cpu", steps: int = 200, **world_options) -> float:
    """Physics steps per second (summed over worlds) of bare ``mjw.step`` (graph-captured on CUDA)
    on the Laikago world: no PD kernel (ctrl stays 0), no state kernels. Every 0.1 s of simulated
    time the worlds go back to the nominal pose (untimed), so the load is that of a standing robot."""
    world = LaikagoWorld(spec, num_envs, device=device, **world_options)
    all_worlds = wp.ones(num_envs, dtype=int, device=world.device)
    return bare_step_rate(world, steps, lambda: world.reset_worlds(all_worlds))


def bare_step_rate(world: LaikagoWorld, steps: int, reset: Callable[[], None]) -> float:
    """Physics steps per second (summed over worlds) of ``steps`` bare ``mjw.step`` calls, in chunks of
    BENCH_CHUNK_SECONDS of simulated time that each start from ``reset()`` (untimed)."""
    chunk = max(1, round(BENCH_CHUNK_SECONDS / world.sim_dt))
    elapsed = timed_chunks(lambda: mjw.step(world.m, world.d), steps, chunk, reset, world.device)
    return world.num_envs * steps / elapsed


# What mujoco_warp.step reads of the previous step: restoring these restores the next step bit for bit (the step
# state, and the applied forces that a push writes, which a checkpoint need not carry).
PHYSICS_STATE = (*LaikagoWorld.STEP_STATE, "qfrc_applied", "xfrc_applied")


def snapshot_physics(world: LaikagoWorld) -> Callable[[], None]:
    """A copy of every world's physics state; the returned function writes it back."""
    saved = {name: wp.clone(getattr(world.d, name)) for name in PHYSICS_STATE}

    def restore() -> None:
        for name, array in saved.items():
            wp.copy(getattr(world.d, name), array)

    return restore


def physics_from_current_states(world: LaikagoWorld, steps: int) -> float:
    """Physics steps per second (summed over worlds) of bare ``mjw.step`` as ``physics_ceiling`` times it, but each
    0.1 s chunk starting from the worlds' states at the call (ctrl held) instead of the standing pose: the contact
    load of whatever brought them there. The states are restored afterwards."""
    restore = snapshot_physics(world)
    rate = bare_step_rate(world, steps, restore)
    restore()
    return rate


def world_step_rate(spec: GaitSpec, num_envs: int, device: str = "cpu", steps: int = 200, **world_options) -> float:
    """Physics steps per second (summed over worlds) of the full control step, ``simulate()`` (PD +
    decimation x step) then ``update_state()``, holding the nominal targets; reset as in
    ``physics_ceiling``. ``steps`` physics steps are rounded to whole control steps."""
    world = LaikagoWorld(spec, num_envs, device=device, **world_options)
    all_worlds = wp.ones(num_envs, dtype=int, device=world.device)

    def control_step():
        world.simulate()
        world.update_state()

    calls = max(1, steps // world.decimation)
    chunk = max(1, round(BENCH_CHUNK_SECONDS / (world.sim_dt * world.decimation)))
    elapsed = timed_chunks(control_step, calls, chunk, lambda: world.reset_worlds(all_worlds), world.device)
    world.check_overflow()
    return num_envs * calls * world.decimation / elapsed


def iteration_split(runner, device: str, iterations: int = 1) -> tuple[float, float]:
    """Seconds of a training iteration's rollout and of its two PPO updates, synced at the boundary
    (mean over ``iterations``; each rollout fills the storage that its update then empties)."""
    rollout = update = 0.0
    for _ in range(iterations):
        rollout += timed(runner.rollout, device, 1, warmup=0)
        update += timed(runner.update, device, 1, warmup=0)
    return rollout / iterations, update / iterations


def eager_gait_step(env) -> Callable[[], None]:
    """The gait math of one low-level step (``GaitEnv.gait_kernels``: joint targets, costs c1-c10 and
    reward, observation) as plain eager torch ops on the env's own tensors: the baseline the compiled
    kernels are measured against (hierarchical specs without observation noise; a test holds it to
    the kernels)."""
    k, t, w = env.constants, env.torch, env.world.torch
    if not k.hierarchical or env.kernels.observation_noise is not None:
        raise ValueError("the eager-torch comparison covers hierarchical specs without observation noise")
    dev = t.action.device
    q0 = torch.tensor(k.q0, device=dev)
    weights, ease = torch.tensor(k.weights, device=dev), torch.tensor(k.weight_ease, device=dev)
    e_z = torch.tensor([0.0, 0.0, 1.0], device=dev)
    per_leg = k.nj // 4
    thigh = per_leg - 2
    amplitude = (torch.relu, torch.abs, torch.nn.functional.softplus)[k.amplitude]

    def kern(x: torch.Tensor) -> torch.Tensor:  # the logistic kernel of c1 and c2
        e = torch.exp(-x.abs())
        return e / (1 + e) ** 2

    def step() -> None:
        a = t.action
        phase = (t.freq.double() * t.step.double() * k.control_dt + t.psi.double()).unsqueeze(1) + t.offset.double()
        theta = torch.remainder(phase, 2 * math.pi).float()
        theta = torch.where(theta >= 2 * math.pi, torch.zeros_like(theta), theta)
        stance = torch.cos(theta) > 0
        targets = q0.repeat(a.shape[0], 1).view(-1, 4, per_leg)
        targets[:, :, thigh] += k.action_scale * amplitude(a[:, :1]).clamp_min(k.amplitude_min) * torch.sin(theta)
        targets[:, :, thigh + 1] += k.action_scale * a[:, 1:5]
        if per_leg == 3:
            targets[:, :, 0] += k.action_scale * a[:, 5:9]
        kc = t.cost_scale
        c1 = -kern(k.angular_sharpness * kc * (w.ang_vel_w**2).sum(1))
        err = (w.lin_vel_w[:, 0] - t.command).abs()
        if not k.linear_forward_only:
            err = err + w.lin_vel_w[:, 1:].abs().sum(1)
        c2 = -kern(k.linear_sharpness[0] * err) - kern(k.linear_sharpness[1] * err)
        c3 = kc * ((w.tau * w.qd).abs().sum(1) if k.torque_power else w.tau.norm(dim=1))
        c4 = kc * (w.qd.abs().sum(1) if k.joint_speed_abs else (w.qd**2).sum(1))
        vz = w.foot_vel[..., 2]
        vt = w.foot_vel[..., :2].norm(dim=2)
        g = (w.foot_contact != 0) & (w.foot_pos[..., 2] < k.contact_height)
        c5 = kc * (vz**2).sum(1)
        c6 = kc * (torch.clamp(k.clearance_height - w.foot_pos[..., 2], min=0) ** 2 * vt * ~g).sum(1)
        c7 = kc * (vt * g).sum(1)
        c8 = kc * (w.up_b - e_z).norm(dim=1)
        c9 = kc * (a - t.prev_action).norm(dim=1)
        c10 = -0.25 * (g == stance).float().sum(1)
        terms = torch.stack([c1, c2, c3, c4, c5, c6, c7, c8, c9, c10], 1)
        w_kc = weights + ease * torch.clamp((1.0 - kc) / (1.0 - k.k_c0), min=0.0)
        reward = -k.time_scale * (terms * w_kc).sum(1) - k.termination_penalty * w.fell.float()
        parts = [
            w.base_height.unsqueeze(1),
            w.up_b,
            w.q,
            w.lin_vel_b,
            w.ang_vel_b,
            w.qd,
            (2 * math.pi / t.freq).unsqueeze(1),
            theta / (2 * math.pi),
        ]
        if k.num_gaits > 1:
            parts.append(torch.nn.functional.one_hot(t.gait.long(), k.num_gaits).float())
        if k.low_observes_command:
            parts.append(t.command.unsqueeze(1))
        t.theta.copy_(theta)
        t.stance.copy_(stance)
        t.reward.copy_(reward)
        t.terms.copy_(terms)
        t.obs.copy_(torch.cat(parts, 1))
        w.targets.copy_(targets.view(-1, k.nj))

    return step


# Everything the randomisation does per step and at resets, for specs that randomise nothing themselves.
BENCH_RANDOMIZATION = {
    "friction": (0.4, 1.2),
    "trunk_mass_scale": (0.8, 1.3),
    "trunk_com_offset": ((-0.03, 0.03),) * 3,
    "motor_strength": (0.9, 1.1),
    "kp_scale": (0.9, 1.1),
    "kd_scale": (0.9, 1.1),
    "latency": (0, 2),
    "pushes": {"interval": 1.0, "velocity": (0.0, 0.5)},
    "observation_noise": {
        "base_height": 0.01,
        "up": 0.05,
        "joint_pos": 0.01,
        "lin_vel": 0.1,
        "ang_vel": 0.2,
        "joint_vel": 1.5,
    },
}


def randomization_rates(spec: GaitSpec, num_envs: int, device: str, repeats: int, t_env: float) -> tuple[float, float]:
    """Env steps/s (randomised, nominal) of ``spec``'s env step: with its randomisation (or, if it has
    none, ``BENCH_RANDOMIZATION``) and without; ``t_env`` is the step time of ``spec`` as given."""
    from gaitspec.randomization import Randomization
    from hgait_warp.analysis.robustness import under
    from hgait_warp.sim.env import GaitEnv

    randomized = spec.randomization.active
    other = under(spec, None if randomized else Randomization.model_validate(BENCH_RANDOMIZATION))
    env = GaitEnv(other, num_envs, device=device)
    t_other = timed(env.step, device, repeats)
    del env
    t_on, t_off = (t_env, t_other) if randomized else (t_other, t_env)
    return num_envs / t_on, num_envs / t_off


def bench_one(
    spec: GaitSpec, num_envs: int, device: str, repeats: int, train_iterations: int, compile_updates: bool = False
) -> BenchRow:
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.runner import Runner

    # Bare mjw.step on a world of its own (freed before the memory figures), reset every 0.1 s so that
    # its contact load is the env's (standing robots; the env resets the fallen): without resets the
    # unpowered robots sink, and the contacts of robots lying down read the ceiling low.
    physics_rate = physics_ceiling(spec, num_envs, device, steps=repeats * spec.timing.decimation)
    _sync(device)
    cuda = device.startswith("cuda")
    free_before = torch.cuda.mem_get_info(torch.device(device))[0] if cuda else _free_host_memory()
    wp_before = wp.get_mempool_used_mem_current(device) if cuda else 0
    torch_before = torch.cuda.memory_reserved(torch.device(device)) if cuda else 0
    if cuda:
        torch.cuda.reset_peak_memory_stats(torch.device(device))
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": num_envs})})
    env = GaitEnv(spec, num_envs, device=device)
    # op by op timed beside it (rollout_eager_ms, update_eager_ms)
    runner = Runner(spec, env, cuda_graph=True, compile_updates=compile_updates)
    dec = spec.timing.decimation

    t_env = timed(env.step, device, repeats)

    t_kernels = timed(replayed(env.gait_kernels, device), device, repeats)
    t_eager = timed(eager_gait_step(env), device, repeats)

    for _ in range(2):  # compile, warm up the update path, capture the rollout graph (CUDA)
        runner.step()
    _sync(device)
    start = time.perf_counter()
    for _ in range(train_iterations):
        runner.step()
    _sync(device)
    t_train = (time.perf_counter() - start) / (train_iterations * spec.train.rollout_steps)
    t_rollout, t_update = iteration_split(runner, device)  # where one more iteration's time goes
    if cuda:  # training's peak: the graphs' private pools and torch's cache count, as they do toward an OOM
        used = (wp.get_mempool_used_mem_current(device) - wp_before) + (
            torch.cuda.max_memory_reserved(torch.device(device)) - torch_before
        )
    else:  # the CPU has no allocator statistics: add up the arrays themselves
        used = array_bytes(env, runner)
    graph_users = [runner, *runner.learners()]  # the graphs' gain, in the same run: one iteration op by op
    graphed = [user.cuda_graph for user in graph_users]
    for user in graph_users:
        user.cuda_graph = False
    t_rollout_eager, t_update_eager = iteration_split(runner, device)
    for user, on in zip(graph_users, graphed):
        user.cuda_graph = on

    bytes_per_env = used / num_envs
    loaded_rate = physics_from_current_states(env.world, steps=repeats * dec)  # after the memory figures: it copies
    del runner, env  # the randomised env below would otherwise sit beside them: at the largest count, no room
    gc.collect()
    if cuda:
        torch.cuda.empty_cache()
    rand_rate, nominal_rate = randomization_rates(spec, num_envs, device, repeats, t_env)
    env_rate = num_envs / t_env
    train_rate = num_envs / t_train
    row = BenchRow(
        num_envs=num_envs,
        physics_steps_per_s=physics_rate,
        env_steps_per_s=env_rate,
        env_vs_physics=env_rate * dec / physics_rate,
        gait_kernels_ms=t_kernels * 1e3,
        eager_torch_ms=t_eager * 1e3,
        kernels_speedup=t_eager / t_kernels,
        kernels_share_of_step=t_kernels / t_env,
        train_env_steps_per_s=train_rate,
        train_vs_physics=train_rate * dec / physics_rate,
        rollout_ms=t_rollout * 1e3,
        rollout_env_ms=t_env * spec.train.rollout_steps * 1e3,
        rollout_eager_ms=t_rollout_eager * 1e3,
        update_ms=t_update * 1e3,
        update_eager_ms=t_update_eager * 1e3,
        bytes_per_env=bytes_per_env,
        max_envs_estimate=int(free_before / bytes_per_env) if bytes_per_env > 0 else 0,
        randomized_env_steps_per_s=rand_rate,
        nominal_env_steps_per_s=nominal_rate,
        randomization_cost=nominal_rate / rand_rate - 1.0,
        physics_at_training_states_per_s=loaded_rate,
        train_vs_physics_at_training_states=train_rate * dec / loaded_rate,
    )
    return row


def versions(packages: tuple[str, ...] = ("warp-lang", "mujoco", "mujoco-warp", "torch")) -> dict[str, str]:
    """The installed version of each distribution in ``packages`` ("not installed" where missing)."""
    out = {}
    for pkg in packages:
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            try:  # MuJoCo's bindings also come as the bare "mujoco-core" distribution
                out[pkg] = importlib.metadata.version(f"{pkg}-core")
            except importlib.metadata.PackageNotFoundError:
                out[pkg] = "not installed"
    return out


def run_bench(
    spec: GaitSpec,
    env_counts: list[int],
    device: str,
    repeats: int = 50,
    train_iterations: int = 3,
    on_row: Callable[[BenchRow], None] | None = None,
    compile_updates: bool = False,
) -> dict:
    rows = []
    try:
        for n in env_counts:
            row = bench_one(spec, n, device, repeats, train_iterations, compile_updates)
            rows.append(row)
            if on_row is not None:
                on_row(row)
    except (RuntimeError, ValueError, MemoryError) as exc:  # an env count that does not fit: keep the others
        raise BenchFailed(str(exc), result_of(spec, device, compile_updates, rows)) from exc
    return result_of(spec, device, compile_updates, rows)


class BenchFailed(RuntimeError):
    """A bench that stopped at an env count; ``partial`` is the result of the counts measured before it."""

    def __init__(self, message: str, partial: dict):
        super().__init__(message)
        self.partial = partial


def result_of(spec: GaitSpec, device: str, compile_updates: bool, rows: list[BenchRow]) -> dict:
    """The bench's JSON: the machine, the code and the spec, then one row per env count."""
    from hgait_warp.provenance import device_name, git_commit

    return {
        "device": device_name(device),
        "device_id": device,
        "versions": versions(),
        "commit": git_commit(),
        "spec": spec.name,
        "spec_hash": spec.hash(),
        "decimation": spec.timing.decimation,
        "rollout_steps": spec.train.rollout_steps,
        "compiled_updates": compile_updates,  # Runner(compile_updates): the learners' losses torch.compile'd
        "rows": [asdict(r) for r in rows],
    }


def merge(results: list[dict]) -> dict:
    """One result from several runs of ``run_bench`` (each env count in its own process, so that one that does not
    fit leaves the others): their rows by env count; every run must share device, commit, spec and options."""
    same = ("device", "commit", "spec_hash", "decimation", "rollout_steps", "compiled_updates")
    first = results[0]
    for i, other in enumerate(results[1:], start=1):
        for key in same:
            if other.get(key) != first.get(key):
                raise ValueError(f"result {i}: {key} {other.get(key)!r} differs from the first's {first.get(key)!r}")
    rows = sorted((row for r in results for row in r["rows"]), key=lambda row: row["num_envs"])
    counts = [row["num_envs"] for row in rows]
    if len(set(counts)) != len(counts):
        raise ValueError(f"an env count is measured twice: {counts}")
    return {**{k: v for k, v in first.items() if k != "incomplete"}, "rows": rows}


def plot(result: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    n = [r["num_envs"] for r in rows]
    dec = result["decimation"]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(n, [r["physics_steps_per_s"] / dec for r in rows], "k--o", label="physics ceiling (control steps/s)")
    ax.plot(n, [r["env_steps_per_s"] for r in rows], "-o", label="env step")
    ax.plot(n, [r["train_env_steps_per_s"] for r in rows], "-o", label="training (rollout + PPO)")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("parallel envs")
    ax.set_ylabel("env steps / s")
    ax.set_title(f"hgait bench · {result['spec']} · {result['device']}")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
