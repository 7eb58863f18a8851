"""Multi-GPU training logic, on the CPU: 2 gloo processes (torch.multiprocessing spawn).

- PPO level: after a few updates of both learners, the parameters are identical on both ranks and equal
  (to float tolerance) those of one process updated on the union of the two ranks' batches.
- Runner level: a 2-rank training run finishes, writes its files once (rank 0), and its learners are
  identical on both ranks; SIGINT to rank 0 alone stops both ranks at the same iteration with a checkpoint;
  a 2-rank run resumes on 1 process, and a 1-process run on 2 (through ``hgait train --gpus 2``).
"""

from __future__ import annotations

import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from gaitspec.learning import Policy, Ppo
from hgait_warp.ppo import PPO, ActorCritic, Batch, EmpiricalNormalization
from hgait_warp.ppo.modules import gaussian_log_prob
from hgait_warp.training import distributed as hd

ROOT = Path(__file__).resolve().parents[1]
WORLD = 2


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def join_group(rank: int, world: int, port: int) -> str:
    """What torchrun does for a worker: its variables; then hgait's own setup reads them."""
    os.environ.update(
        RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port)
    )
    torch.set_num_threads(1)
    device = hd.setup("cpu")
    assert (hd.rank(), hd.world_size(), hd.is_main()) == (rank, world, rank == 0)
    return device


# =========================================================================== PPO: ranks = one process on the union
# The dataset: for each of ITERS iterations and each learner, a rollout of T steps of WORLD * N envs, with
# observations, action noise, rewards, dones, timeouts and a valid mask (rank 1 has more invalid samples,
# so that its share of the valid samples differs from rank 0's). Rank r holds the env columns
# [r N, (r + 1) N); the single process holds all of them.
#
# Why the two must agree: per minibatch, rank r takes minibatch k of its own permutation (its generator); the
# single process takes the union of the ranks' minibatch k (the same permutations, see union_minibatches).
# The ranks' gradients are averaged after each rank weighted its loss (a mean over its valid samples) by
# world * its valid count / the union's, so the average is the gradient of the mean over the union's valid
# samples; the advantages are normalised with the union's mean and std, and the adaptive lr reads the
# union's mean KL (all from one all-reduce, ppo.union_batch_stats). Clipping the same gradient gives the same
# step, and Adam on the same steps gives the same parameters; only the order of float sums differs.
# The observation normalisers see their rank's rows and merge them before the update (all_reduce_stats):
# their statistics are the union's. (Here the rollouts are normalised with the statistics of the last merge,
# so that the stored batch is well defined; the runner also lets a rank's own new samples in during a rollout.)
T, N, ITERS = 6, 5, 3
CFG = Ppo(learning_rate=3e-3, schedule="adaptive", desired_kl=0.01, epochs=2, minibatches=3, max_grad_norm=1.0)
LEVELS = {"low": (4, 3), "high": (2, 1)}  # obs_dim, action_dim


def make_dataset() -> dict:
    rng = np.random.default_rng(7)
    data = {}
    for level, (obs_dim, act_dim) in LEVELS.items():
        for it in range(ITERS):
            e = WORLD * N
            valid = np.ones((T, e), dtype=np.float32)
            valid[rng.integers(0, T, 2), rng.integers(0, N, 2)] = 0.0  # rank 0: up to 2 invalid
            valid[rng.integers(0, T, 6), N + rng.integers(0, N, 6)] = 0.0  # rank 1: up to 6
            data[level, it] = {
                "obs": (rng.normal(size=(T, e, obs_dim)) * [1.0, 3.0, 0.5, 2.0][:obs_dim] + 1.0).astype(np.float32),
                "noise": rng.normal(size=(T, e, act_dim)).astype(np.float32),
                "rewards": rng.normal(size=(T, e)).astype(np.float32),
                "dones": (rng.random((T, e)) < 0.1).astype(np.float32),
                "timeouts": (rng.random((T, e)) < 0.05).astype(np.float32),
                "valid": valid,
                "last_obs": rng.normal(size=(e, obs_dim)).astype(np.float32),
            }
    return data


def make_learners(num_envs: int, seed: int) -> dict[str, PPO]:
    torch.manual_seed(0)  # the same initial networks everywhere
    policy = Policy()
    nets = {
        "low": policy.low.model_copy(update={"hidden": [16, 16]}),
        "high": policy.high.model_copy(update={"hidden": [8]}),
    }
    out = {}
    for i, (level, (obs_dim, act_dim)) in enumerate(LEVELS.items()):
        ac = ActorCritic.from_spec(nets[level], None, obs_dim, act_dim)
        norm = EmpiricalNormalization(obs_dim, clip=CFG.obs_clip)
        reducer = None
        if hd.distributed():
            from hgait_warp.ppo import all_reduce_grads as reducer
        out[level] = PPO(ac, CFG, num_envs, T, obs_dim, act_dim, "cpu", norm, grad_reducer=reducer, seed=seed + 10 * i)
    return out


@torch.no_grad()
def collect(learner: PPO, d: dict, cols: slice) -> None:
    """Fill the storage as act()/process_env_step() would, with the dataset's noise instead of the generator's."""
    obs_all = torch.as_tensor(d["obs"][:, cols])
    for t in range(T):
        obs = learner.normalize(obs_all[t])
        mean = learner.actor_critic.actor(obs)
        std = learner.actor_critic.std.expand_as(mean)
        actions = mean + std * torch.as_tensor(d["noise"][t, cols])
        value = learner.actor_critic.value(obs)
        learner.storage.add(
            obs,
            actions,
            gaussian_log_prob(actions, mean, std),
            value,
            mean,
            std,
            torch.as_tensor(d["rewards"][t, cols]),
            torch.as_tensor(d["dones"][t, cols]),
            torch.as_tensor(d["timeouts"][t, cols]),
            torch.as_tensor(d["valid"][t, cols]),
        )
    learner.compute_returns(torch.as_tensor(d["last_obs"][cols]))
    learner.obs_normalizer.update(obs_all.reshape(-1, obs_all.shape[-1]))


def train_learners(learners: dict[str, PPO], data: dict, cols: slice) -> list[dict]:
    lrs = []
    for it in range(ITERS):
        for level, learner in learners.items():
            collect(learner, data[level, it], cols)
            learner.obs_normalizer.all_reduce_stats()  # no-op in one process
            stats = learner.update()
            assert stats["skipped_steps"] == 0 and not stats["nan_restored"]
            lrs.append(stats["lr"])
    return lrs


def snapshot(learners: dict[str, PPO], lrs: list[float]) -> dict:
    return {
        "params": {lvl: {k: v.clone() for k, v in l.actor_critic.state_dict().items()} for lvl, l in learners.items()},
        "adam": {lvl: [s["exp_avg_sq"].clone() for s in l.optimizer.state.values()] for lvl, l in learners.items()},
        "norm": {lvl: [t.clone() for t in l.obs_normalizer.stats()] for lvl, l in learners.items()},
        "lrs": lrs,
    }


def _ppo_worker(rank: int, port: int, data: dict, out_dir: str) -> None:
    join_group(rank, WORLD, port)
    try:
        learners = make_learners(N, seed=100 + rank)  # each rank its own generator (minibatch order)
        lrs = train_learners(learners, data, slice(rank * N, (rank + 1) * N))
        torch.save(snapshot(learners, lrs), Path(out_dir) / f"rank{rank}.pt")
    finally:
        hd.teardown()


def union_minibatches(learner: PPO, level_index: int) -> None:
    """Make the single process draw, per epoch and minibatch k, the union of the ranks' minibatches k: the
    permutations the ranks' generators draw, mapped from a rank's [T, N] to the union's [T, WORLD N]."""
    generators = [torch.Generator().manual_seed(100 + r + 10 * level_index) for r in range(WORLD)]
    s = learner.storage

    def mini_batch_generator(num_minibatches, num_epochs, _generator, reshuffle=True):
        assert reshuffle, "this stand-in draws a permutation per epoch (ppo.shuffle: epoch)"
        total = T * WORLD * N
        flat = Batch(
            s.obs.reshape(total, -1),
            s.actions.reshape(total, -1),
            s.values.reshape(total),
            s.advantages.reshape(total),
            s.returns.reshape(total),
            s.log_probs.reshape(total),
            s.mus.reshape(total, -1),
            s.sigmas.reshape(total, -1),
            s.valid.reshape(total),
        )
        for _ in range(num_epochs):
            parts = []
            for r, g in enumerate(generators):
                perm = torch.randperm(T * N, generator=g)
                t, e = perm // N, perm % N  # rank r's sample (t, e) is the union's (t, r N + e)
                parts.append(torch.tensor_split(t * WORLD * N + r * N + e, num_minibatches))
            for k in range(num_minibatches):
                idx = torch.cat([p[k] for p in parts])
                yield Batch(*(x[idx] for x in flat))

    s.mini_batch_generator = mini_batch_generator


def test_two_ranks_equal_one_process_on_the_union(tmp_path):
    torch.set_num_threads(1)
    data = make_dataset()
    mp.spawn(_ppo_worker, args=(free_port(), data, str(tmp_path)), nprocs=WORLD, join=True)
    ranks = [torch.load(tmp_path / f"rank{r}.pt") for r in range(WORLD)]

    # identical on both ranks, bit for bit (the same all-reduced gradients, the same Adam steps)
    for section in ("params", "adam", "norm"):
        for level in LEVELS:
            a, b = ranks[0][section][level], ranks[1][section][level]
            for x, y in zip(a.values() if isinstance(a, dict) else a, b.values() if isinstance(b, dict) else b):
                assert torch.equal(x, y), (section, level)
    assert ranks[0]["lrs"] == ranks[1]["lrs"]

    # = one process on the union
    learners = make_learners(WORLD * N, seed=0)
    initial = snapshot(learners, [])
    for i, learner in enumerate(learners.values()):
        union_minibatches(learner, i)
    lrs = train_learners(learners, data, slice(0, WORLD * N))
    single = snapshot(learners, lrs)
    assert single["lrs"] == ranks[0]["lrs"]
    assert len(set(lrs)) > 1  # the adaptive lr moved, identically
    for lvl in LEVELS:
        moved = 0
        for key, value in single["params"][lvl].items():
            torch.testing.assert_close(ranks[0]["params"][lvl][key], value, rtol=1e-5, atol=1e-6, msg=f"{lvl}/{key}")
            moved += not torch.allclose(value, initial["params"][lvl][key], rtol=1e-3, atol=1e-3)
        assert moved >= 4, lvl  # the updates did something worth comparing
        for x, y in zip(ranks[0]["norm"][lvl], single["norm"][lvl]):
            torch.testing.assert_close(x, y, rtol=1e-10, atol=1e-10)


# =========================================================================== the runner and train()
def tiny_spec(**train):
    from gaitspec.io import load_spec

    spec = load_spec(ROOT / "specs" / "multigait.yaml")  # hierarchical: both learners
    data = spec.model_dump()
    data["train"] = {
        **data["train"],
        "num_envs": 4,
        "rollout_steps": 10,
        "iterations": 3,
        "checkpoint_every": 100,
        **train,
    }
    return type(spec).model_validate(data)


def _train_worker(rank: int, port: int, spec_yaml: str, run_dir: str, out_dir: str, resume: bool) -> None:
    import warp as wp
    from rich.console import Console

    import hgait_warp.training.runner as runner_module
    from gaitspec.io import spec_from_yaml
    from hgait_warp.training.train import Interrupted, train

    wp.config.log_level = wp.LOG_WARNING
    device = join_group(rank, WORLD, port)
    runners = []

    class Recorded(runner_module.Runner):  # train() builds its Runner from the module: keep a handle on it
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            runners.append(self)

    runner_module.Runner = Recorded
    console = Console(file=io.StringIO(), width=200)
    outcome = "finished"
    try:
        train(
            spec_from_yaml(spec_yaml), Path(run_dir), device=device, resume=resume, console=console, tensorboard=False
        )
    except Interrupted as exc:
        outcome = f"interrupted:{exc.signum}"
    finally:
        r = runners[0]
        torch.save(
            {
                "outcome": outcome,
                "iteration": r.iteration,
                "env_steps": r.env_steps,
                "cost_scale": r.cost_scale,
                "low": r.low.state_dict(),
                "high": r.high.state_dict(),
                "qpos": r.env.world.d.qpos.numpy().copy(),
                "printed": console.file.getvalue(),
            },
            Path(out_dir) / f"rank{rank}.pt",
        )
        hd.teardown()


def spawn_training(spec, run_dir: Path, out_dir: Path, resume: bool = False, join: bool = True):
    from gaitspec.io import dump_spec

    out_dir.mkdir(parents=True, exist_ok=True)
    return mp.spawn(
        _train_worker, args=(free_port(), dump_spec(spec), str(run_dir), str(out_dir), resume), nprocs=WORLD, join=join
    )


def assert_same_learners(a: dict, b: dict) -> None:
    for level in ("low", "high"):
        for part in ("model", "normalizer"):
            for key, value in a[level][part].items():
                if torch.is_tensor(value):
                    assert torch.equal(value, b[level][part][key]), (level, part, key)
        for (ka, sa), (kb, sb) in zip(a[level]["optimizer"]["state"].items(), b[level]["optimizer"]["state"].items()):
            assert all(torch.equal(sa[k], sb[k]) for k in sa), (level, ka)
        assert a[level]["lr"] == b[level]["lr"]


@pytest.fixture(scope="module")
def two_rank_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("two_ranks")
    start = time.perf_counter()
    spawn_training(tiny_spec(), root / "run", root / "ranks")
    print(f"2-rank training run: {time.perf_counter() - start:.1f} s")
    return root / "run", [torch.load(root / "ranks" / f"rank{r}.pt", weights_only=False) for r in range(WORLD)]


def test_two_rank_training_run(two_rank_run):
    run_dir, ranks = two_rank_run
    assert [r["outcome"] for r in ranks] == ["finished"] * WORLD
    assert_same_learners(ranks[0], ranks[1])
    assert ranks[0]["iteration"] == ranks[1]["iteration"] == 3
    assert ranks[0]["env_steps"] == ranks[1]["env_steps"] == 3 * 10 * 4 * WORLD  # every rank's worlds count
    # each rank its own worlds and noise
    assert not np.array_equal(ranks[0]["qpos"], ranks[1]["qpos"])
    assert not torch.equal(ranks[0]["low"]["generator"], ranks[1]["low"]["generator"])
    # rank 0 alone writes and prints: one set of files, one line per iteration
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["latest.pt"]
    files = {"spec.yaml", "metrics.jsonl", "checkpoints", "controller.pt", "controller.onnx", "provenance.json"}
    assert {p.name for p in run_dir.iterdir()} == files
    lines = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [x["iteration"] for x in lines] == [1, 2, 3]
    assert "it     3/3" in ranks[0]["printed"] and ranks[1]["printed"] == ""
    assert json.loads((run_dir / "provenance.json").read_text())["world_size"] == WORLD
    payload = torch.load(run_dir / "checkpoints" / "latest.pt", weights_only=False)
    assert payload["world_size"] == WORLD and len(payload["rank_states"]) == WORLD - 1
    assert_same_learners(payload, ranks[0])
    own = payload["rank_states"][0]  # rank 1's worlds and generators travel with rank 0's file
    np.testing.assert_array_equal(own["env"]["world.qpos"], ranks[1]["qpos"])
    assert torch.equal(own["noise_states"][0]["generator"], ranks[1]["low"]["generator"])


def test_sigint_on_rank_0_stops_both_ranks(tmp_path):
    spec = tiny_spec(iterations=10_000, checkpoint_every=1)
    context = spawn_training(spec, tmp_path / "run", tmp_path / "ranks", join=False)
    metrics = tmp_path / "run" / "metrics.jsonl"
    deadline = time.monotonic() + 60
    while not (metrics.exists() and len(metrics.read_text().splitlines()) >= 2):
        assert time.monotonic() < deadline, "the run did not start"
        time.sleep(0.2)
    os.kill(context.processes[0].pid, signal.SIGINT)  # rank 0 only; rank 1 must not wait forever
    deadline = time.monotonic() + 60
    while not context.join(timeout=1):
        assert time.monotonic() < deadline, "a rank did not stop after SIGINT on rank 0"
    ranks = [torch.load(tmp_path / "ranks" / f"rank{r}.pt", weights_only=False) for r in range(WORLD)]
    assert [r["outcome"] for r in ranks] == [f"interrupted:{int(signal.SIGINT)}"] * WORLD
    assert ranks[0]["iteration"] == ranks[1]["iteration"] >= 2
    assert_same_learners(ranks[0], ranks[1])
    payload = torch.load(tmp_path / "run" / "checkpoints" / "latest.pt", weights_only=False)
    assert payload["iteration"] == ranks[0]["iteration"]


def test_resume_on_another_number_of_processes(two_rank_run, tmp_path):
    import shutil

    import warp as wp
    from rich.console import Console

    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.runner import Runner
    from hgait_warp.training.train import train

    wp.config.log_level = wp.LOG_WARNING
    run_dir, ranks = two_rank_run
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    spec = tiny_spec(iterations=4)
    latest = run / "checkpoints" / "latest.pt"
    payload = torch.load(latest, weights_only=False)

    # 2 ranks -> 1: learners, normalisers, curriculum and counters restored; the worlds start afresh
    runner = Runner(spec, GaitEnv(spec, 4, "cpu"))
    fresh_qpos = runner.env.world.d.qpos.numpy().copy()
    runner.load(latest)
    assert_same_learners(runner.state_dict(), payload)
    assert (runner.iteration, runner.env_steps, runner.cost_scale) == (3, payload["env_steps"], payload["cost_scale"])
    np.testing.assert_array_equal(runner.env.world.d.qpos.numpy(), fresh_qpos)  # not rank 0's saved worlds
    result = train(
        spec, run, device="cpu", resume=True, tensorboard=False, export=False, console=Console(file=io.StringIO())
    )
    assert result.iterations == 4 and result.env_steps == payload["env_steps"] + 10 * 4
    one = torch.load(latest, weights_only=False)
    assert one["world_size"] == 1 and one["rank_states"] is None

    # 1 -> 2 ranks, through the launcher: hgait train --gpus 2 (torchrun, gloo on the CPU)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    cmd = [
        sys.executable,
        "-m",
        "cli",
        "train",
        str(run / "spec.yaml"),
        "--device",
        "cpu",
        "--gpus",
        "2",
        "--resume",
        str(run),
        "--iterations",
        "5",
        "--no-tensorboard",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    two = torch.load(latest, weights_only=False)
    assert two["iteration"] == 5 and two["world_size"] == 2 and len(two["rank_states"]) == 1
    assert two["env_steps"] == one["env_steps"] + 10 * 4 * 2
    # rank 1 re-seeded its generators (it loaded rank 0's): the two ranks draw different noise
    assert not torch.equal(two["low"]["generator"], two["rank_states"][0]["noise_states"][0]["generator"])
    lines = [json.loads(x)["iteration"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert lines == [1, 2, 3, 4, 5]
    assert "it     5/5" in proc.stdout + proc.stderr
