"""Training on Warp's CPU device: learning runs of the hierarchical and end-to-end controllers, exact
resume (library and CLI), bootstrapped timeouts, the curriculum, and the high level's summed reward.

Every env here is small (4-64 worlds, 10-20 low-level steps per iteration): on the CPU an iteration
costs about the same for 4 or 64 worlds (launch overhead dominates), so the learning runs use more.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp

from gaitspec.io import load_spec, save_spec
from hgait_warp.sim.env import GaitEnv
from hgait_warp.training.checkpoint import load_checkpoint
from hgait_warp.training.runner import Runner
from hgait_warp.training.train import train

wp.config.quiet = True
ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"


def make_spec(name: str, **sections):
    """A shipped spec with some fields of some sections replaced, e.g. train={"num_envs": 8}."""
    spec = load_spec(SPECS / f"{name}.yaml")
    data = spec.model_dump()
    for section, fields in sections.items():
        if isinstance(fields, dict):
            data[section] = {**data[section], **fields}
        else:
            data[section] = fields
    return type(spec).model_validate(data)


def flat_tensors(obj, prefix: str = "") -> dict[str, object]:
    """Every leaf of a nested checkpoint payload, by its key path."""
    out: dict[str, object] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flat_tensors(v, f"{prefix}/{k}"))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            out.update(flat_tensors(v, f"{prefix}/{i}"))
    else:
        out[prefix] = obj
    return out


def assert_payloads_identical(a: dict, b: dict, skip: tuple[str, ...] = ()) -> None:
    fa, fb = flat_tensors(a), flat_tensors(b)
    assert fa.keys() == fb.keys()
    compared = 0
    for key in fa:
        if any(key.startswith(s) for s in skip):
            continue
        x, y = fa[key], fb[key]
        if torch.is_tensor(x):
            assert torch.equal(x, y), key  # bit-identical, NaN-free by construction
            compared += 1
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=key)
            compared += 1
        else:
            assert x == y, key
    assert compared > 20  # models, Adam moments, normalisers, generators, env state


# --------------------------------------------------------------------------- learning
# The episode is as long as one rollout (0.2 s = 20 low-level steps), so every iteration's mean
# reward per step is that of whole episodes started from the nominal pose: the first and the last
# iterations are then comparable (with the paper's 4 s episodes, an iteration's reward depends on
# how far into its episode it is). The curriculum still raises k_c every iteration, which only makes
# the costs larger: the improvement is there despite it. The shipped specs' PPO settings are used
# unchanged (KL-adaptive lr from 1e-3). Checked over seeds 1-3 when written (mean of the first three
# vs the last three iterations; trot: about 0.39 -> 0.52; baseline: about -0.065 -> 0.00); the tests
# use the spec's seed 1.
@pytest.mark.parametrize(
    "name, num_envs, iterations, margin",
    [("trot", 32, 10, 0.03), ("baseline", 64, 16, 0.04)],
    ids=["hierarchical-trot", "end-to-end-baseline"],
)
def test_short_training_run_improves_the_return(name, num_envs, iterations, margin):
    spec = make_spec(name, train={"num_envs": num_envs, "rollout_steps": 20}, timing={"episode_length": 0.2})
    runner = Runner(spec, GaitEnv(spec, num_envs, "cpu"))
    rewards = [runner.step().reward for _ in range(iterations)]
    first, last = np.mean(rewards[:3]), np.mean(rewards[-3:])
    assert last > first + margin, rewards
    assert runner.low.nan_restores == 0 and runner.low.skipped_steps == 0
    if runner.high is not None:
        assert runner.high.nan_restores == 0


# --------------------------------------------------------------------------- exact resume
def small_spec(name: str = "trot"):
    return make_spec(name, train={"num_envs": 4, "rollout_steps": 10, "iterations": 4, "checkpoint_every": 100})


def test_resume_through_the_library_is_bit_identical(tmp_path):
    # the iteration schedule: the half run's smaller budget would re-plan the budget schedule's k_c
    spec = small_spec("multigait")
    spec = spec.model_copy(update={"curriculum": spec.curriculum.model_copy(update={"schedule": "iteration"})})
    quiet = dict(device="cpu", tensorboard=False, export=False)
    full = train(spec, tmp_path / "full", **quiet)
    half = spec.model_copy(update={"train": spec.train.model_copy(update={"iterations": 2})})
    train(half, tmp_path / "split", **quiet)
    first = load_checkpoint(tmp_path / "split" / "checkpoints" / "latest.pt")
    assert first["iteration"] == 2
    # as if killed (-9) after logging iteration 3 but before its checkpoint, mid-way through a line:
    # the resume trains iteration 3 again, and its metrics must not appear twice
    with open(tmp_path / "split" / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"iteration": 3, "train/reward": 123.0}) + "\n" + '{"iteration": 4, "tra')
    resumed = train(spec, tmp_path / "split", resume=True, **quiet)
    assert (full.iterations, resumed.iterations) == (4, 4)
    assert full.env_steps == resumed.env_steps == 4 * 4 * 10
    a = load_checkpoint(tmp_path / "full" / "checkpoints" / "latest.pt")
    b = load_checkpoint(tmp_path / "split" / "checkpoints" / "latest.pt")
    assert a["high"] is not None
    # both learners (parameters, Adam state, normaliser, generator, lr), the env and the curriculum
    assert_payloads_identical(a, b)

    # and the training curves agree too (metrics.jsonl continues the split run)
    def metrics(run: str) -> list[dict]:
        lines = (tmp_path / run / "metrics.jsonl").read_text().splitlines()
        return [{k: v for k, v in json.loads(line).items() if k != "perf/steps_per_s"} for line in lines]

    assert [m["iteration"] for m in metrics("split")] == [1, 2, 3, 4]
    assert metrics("full") == metrics("split")


@pytest.mark.skipif(
    shutil.which("c++") is None and shutil.which("g++") is None, reason="torch.compile on the CPU needs a C++ compiler"
)
def test_compiled_updates_train_as_the_eager_ones(tmp_path):
    # --compile-updates (issue 21): both learners' losses compiled; the same run to float rounding, and it says so
    spec = small_spec("multigait")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"iterations": 2})})
    quiet = dict(device="cpu", tensorboard=False, export=False)
    for name, compiled in (("eager", False), ("compiled", True)):
        train(spec, tmp_path / name, compile_updates=compiled, **quiet)
        assert json.loads((tmp_path / name / "provenance.json").read_text())["compiled_updates"] is compiled
    a = load_checkpoint(tmp_path / "eager" / "checkpoints" / "latest.pt")
    b = load_checkpoint(tmp_path / "compiled" / "checkpoints" / "latest.pt")
    for level in ("low", "high"):
        pa, pb = a[level]["model"], b[level]["model"]
        assert pa.keys() == pb.keys()
        for key in pa:
            torch.testing.assert_close(pb[key], pa[key], rtol=1e-4, atol=1e-5, msg=f"{level} {key}")


def test_tf32_matmuls_hold_inside_the_rollout_and_the_updates_only_and_train_the_cpu_bit_for_bit(monkeypatch):
    # train.matmul_precision (issue 21): TF32 on a GPU; Warp's CPU device and torch's CPU matmuls have no TF32
    spec = small_spec("multigait")
    seen: list[tuple[str, str]] = []
    collect, update = Runner._collect, Runner._update

    def watch(name, fn):
        def wrapped(self):
            seen.append((name, torch.get_float32_matmul_precision()))
            return fn(self)

        return wrapped

    monkeypatch.setattr(Runner, "_collect", watch("rollout", collect))
    monkeypatch.setattr(Runner, "_update", watch("update", update))
    params = {}
    for level in ("highest", "high"):
        run_spec = spec.model_copy(update={"train": spec.train.model_copy(update={"matmul_precision": level})})
        torch.manual_seed(0)
        runner = Runner(run_spec, GaitEnv(run_spec, 4, "cpu", seed=0))
        seen.clear()
        for _ in range(2):
            runner.step()
        assert seen == [("rollout", level), ("update", level)] * 2
        assert torch.get_float32_matmul_precision() == "highest"  # the process's own again
        params[level] = [p.detach().clone() for ppo in runner.learners() for p in ppo.actor_critic.parameters()]
    assert all(torch.equal(a, b) for a, b in zip(params["highest"], params["high"]))
    # out of the hash at its v1 value (shipped runs keep theirs), in it otherwise
    tf32 = spec.model_copy(update={"train": spec.train.model_copy(update={"matmul_precision": "high"})})
    assert "matmul_precision" in spec._unset_since_v1()["train"] and tf32.hash() != spec.hash()


def run_cli(*commands: tuple[str, ...], timeout: float = 300) -> list[subprocess.CompletedProcess]:
    """Run ``hgait`` command lines side by side (separate processes); wait for all of them."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "200"}
    procs = [
        (
            args,
            subprocess.Popen(
                [sys.executable, "-m", "cli", *args],
                cwd=ROOT,
                env=env,
                text=True,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
            ),
        )
        for args in commands
    ]
    done = []
    for args, proc in procs:
        out, err = proc.communicate(timeout=timeout)
        done.append(subprocess.CompletedProcess(args, proc.returncode, out, err))
    return done


def test_resume_through_the_cli_is_bit_identical(tmp_path):
    # The CLI takes the budget from flags; the spec file fixes the (tiny) rollout.
    spec_file = tmp_path / "trot-small.yaml"
    # The paper's per-iteration curriculum: under schedule "budget" k_c's rate depends on the iteration
    # budget, which this test changes on resume (2, then 4), so only the same budget could resume exactly.
    save_spec(make_spec("trot", train={"rollout_steps": 10}, curriculum={"schedule": "iteration"}), spec_file)
    common = ("--device", "cpu", "--num-envs", "8", "--no-tensorboard")
    full, split = run_cli(
        ("train", str(spec_file), *common, "--iterations", "4", "--out", str(tmp_path / "full")),
        ("train", str(spec_file), *common, "--iterations", "2", "--out", str(tmp_path / "split")),
    )
    assert full.returncode == 0, full.stderr
    assert split.returncode == 0, split.stderr
    # resume without repeating --num-envs: the run's own budget (8 envs) must be kept, not the spec file's
    (resumed,) = run_cli(
        (
            "train",
            str(spec_file),
            "--device",
            "cpu",
            "--no-tensorboard",
            "--resume",
            str(tmp_path / "split"),
            "--iterations",
            "4",
        )
    )
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed" in resumed.stdout + resumed.stderr
    # the wait before training (issue 21): the imports of a launched CLI take time, and the first
    # iteration lies within the run's wall time
    provenance = json.loads((tmp_path / "full" / "provenance.json").read_text())
    startup = provenance["startup_s"]
    assert startup["imports"] > 0.0 and startup["setup"] > 0.0
    assert 0.0 < startup["first_iteration"] <= provenance["wall_time_s"] + 0.1
    for out in (full, split, resumed):
        assert "Traceback" not in out.stdout + out.stderr
    a = load_checkpoint(tmp_path / "full" / "checkpoints" / "latest.pt")
    b = load_checkpoint(tmp_path / "split" / "checkpoints" / "latest.pt")
    assert a["iteration"] == b["iteration"] == 4 and a["num_envs"] == b["num_envs"] == 8
    assert_payloads_identical(a, b)
    # the exported controllers are the same too; no ONNX graph beside them, as HGAIT_ONNX=0 (conftest) reaches the
    # launched CLI (test_onnx.py: the default writes it)
    assert (
        not (tmp_path / "full" / "controller.onnx").exists() and not (tmp_path / "split" / "controller.onnx").exists()
    )
    ca = torch.jit.load(str(tmp_path / "full" / "controller.pt"))
    cb = torch.jit.load(str(tmp_path / "split" / "controller.pt"))
    for (ka, va), (kb, vb) in zip(ca.state_dict().items(), cb.state_dict().items()):
        assert ka == kb and torch.equal(va, vb), ka


# --------------------------------------------------------------------------- one runner, instrumented
EPISODE_STEPS = 10  # 0.1 s episodes: two timeouts per 20-step rollout for a world that does not fall
K_D = 0.9  # a fast curriculum, so that k_c visibly moves


@pytest.fixture(scope="module")
def runner():
    spec = make_spec(
        "multigait",
        train={"num_envs": 8, "rollout_steps": 20, "random_period": {"fraction": 0.0}},  # every CPG sample counts
        timing={"episode_length": EPISODE_STEPS * 0.01},
        curriculum={"k_c0": 0.3, "k_d": K_D, "schedule": "iteration"},
    )
    return Runner(spec, GaitEnv(spec, 8, "cpu"))


class Recorder:
    """Wraps a learner's process_env_step and update to keep what the runner passed and stored."""

    def __init__(self, learner):
        self.learner, self.steps, self.storage = learner, [], None
        self._process, self._update = learner.process_env_step, learner.update
        learner.process_env_step = self.process_env_step
        learner.update = self.update

    def process_env_step(self, rewards, dones, timeouts=None, valid=None):
        # the flags as bool masks, whatever dtype the runner passes (the storage takes bool, int or float)
        flags = tuple(None if x is None else x.clone().bool() for x in (dones, timeouts, valid))
        self.steps.append((rewards.clone(), *flags))
        self._process(rewards, dones, timeouts, valid)

    def update(self):
        s = self.learner.storage
        self.storage = {
            k: getattr(s, k).clone() for k in ("rewards", "dones", "timeouts", "valid", "values", "advantages")
        }
        return self._update()

    def close(self):
        self.learner.process_env_step, self.learner.update = self._process, self._update


@pytest.fixture
def recorded(runner):
    low, high = Recorder(runner.low), Recorder(runner.high)
    yield runner, low, high
    low.close()
    high.close()


def test_timeouts_are_passed_to_ppo_and_bootstrapped(recorded):
    runner, low, high = recorded
    age = runner.env.torch.step.clone()  # steps since each world's reset, before this iteration
    runner.step()
    gamma = runner.spec.ppo.gamma
    expected = []
    for reward, done, timeout, valid in low.steps:
        age += 1
        assert timeout is not None, "the runner must pass the env's timeouts to PPO"
        # a world times out only when its episode reaches episode_length, and every world there ends
        # (with a timeout, or a fall at that very step); a fall before it ends it without one
        at_limit = age == EPISODE_STEPS
        assert not (timeout & ~at_limit).any() and done[at_limit].all() and done[timeout].all()
        expected.append(timeout.float())
        age = torch.where(done, torch.zeros_like(age), age)
    assert sum(t.sum() for t in expected) > 0  # the test saw timeouts
    s = low.storage
    torch.testing.assert_close(s["timeouts"], torch.stack(expected), rtol=0, atol=0)
    # GAE bootstraps a timeout: A_t = r_t + gamma * V(s_t) - V(s_t), not r_t - V(s_t) (a failure)
    at = (s["timeouts"] > 0) & (s["valid"] > 0)
    boot = s["rewards"] + gamma * s["values"] - s["values"]
    torch.testing.assert_close(s["advantages"][at], boot[at], rtol=1e-5, atol=1e-6)
    assert (boot[at] - (s["rewards"] - s["values"])[at]).abs().min() > 0
    # the high level gets its own timeouts (the first ended sub-step of its window was a timeout)
    hs = high.storage
    dec = runner.env.cpg_decimation
    for j, (_, hdone, htimeout, _) in enumerate(high.steps):
        window = low.steps[j * dec : (j + 1) * dec]
        first_end = [next((k for k in range(dec) if window[k][1][w]), None) for w in range(runner.env.num_envs)]
        for w, k in enumerate(first_end):
            assert bool(hdone[w]) == (k is not None)
            assert bool(htimeout[w]) == (k is not None and bool(window[k][2][w]))
    torch.testing.assert_close(hs["timeouts"], torch.stack([h[2].float() for h in high.steps]), rtol=0, atol=0)
    assert hs["timeouts"].sum() > 0


def test_high_level_reward_is_the_sum_of_its_sub_steps(recorded):
    runner, low, high = recorded
    runner.step()
    dec = runner.env.cpg_decimation
    assert len(high.steps) * dec == len(low.steps) == runner.spec.train.rollout_steps
    for j, (high_reward, _, _, _) in enumerate(high.steps):
        window = low.steps[j * dec : (j + 1) * dec]
        for w in range(runner.env.num_envs):
            total = torch.zeros((), dtype=torch.float32)
            for reward, done, _, _ in window:  # up to and including the first sub-step that ended
                total = total + reward[w]
                if done[w]:
                    break
            torch.testing.assert_close(high_reward[w], total, rtol=1e-6, atol=1e-6)
    assert torch.stack([h[0] for h in high.steps]).abs().sum() > 0
    torch.testing.assert_close(high.storage["rewards"], torch.stack([h[0] for h in high.steps]))


def test_curriculum_follows_k_c0_to_the_k_d_to_the_n(runner):
    runner.step()
    runner.step()
    n = runner.iteration
    assert n >= 2
    k_c = 0.3 ** (K_D**n)
    assert math.isclose(runner.cost_scale, k_c, rel_tol=1e-12)
    # the kernels read the env's buffer: it holds the same value (float32)
    assert runner.env.torch.cost_scale.item() == pytest.approx(k_c, rel=1e-6)
    # and a checkpoint carries it
    assert runner.state_dict()["cost_scale"] == runner.cost_scale


def test_the_high_level_learns_with_its_own_ppo_settings():
    # ppo_high reaches the high learner only; the low learner keeps ppo's.
    spec = make_spec("multigait", train={"num_envs": 2, "rollout_steps": 10}, ppo_high={"gamma": 0.9, "epochs": 2})
    r = Runner(spec, GaitEnv(spec, 2, "cpu"))
    assert (r.high.cfg.gamma, r.high.cfg.epochs) == (0.9, 2)
    assert (r.low.cfg.gamma, r.low.cfg.epochs) == (spec.ppo.gamma, spec.ppo.epochs)


@pytest.mark.parametrize("name", ["multigait", "baseline"])
def test_the_learners_fit_the_env_they_are_built_without(name):
    """make_learners sizes the learners from the spec alone (tools/bench_update.py builds them without an
    env): the same sizes as the env's observations, actions and CPG rate."""
    from hgait_warp.training.learners import make_learners

    spec = make_spec(name, train={"num_envs": 2, "rollout_steps": 20})
    env = GaitEnv(spec, 2, "cpu")
    low, high = make_learners(spec, 2, "cpu")
    assert (low.storage.num_envs, low.storage.num_steps) == (2, 20)
    assert (low.storage.obs_dim, low.storage.action_dim) == (env.num_obs, env.num_actions)
    if name == "baseline":
        assert high is None
        return
    assert (high.storage.num_steps, high.storage.obs_dim) == (20 // env.cpg_decimation, env.torch.obs_high.shape[1])
    assert [b.item() for b in high.action_bounds] == pytest.approx(list(spec.cpg.period))  # float32
    assert high.actor_critic.act_inference(torch.zeros(1, 1)).item() == pytest.approx(spec.cpg.initial_period)


def test_the_rollout_graph_is_off_on_the_cpu_and_a_failed_capture_names_the_flag(monkeypatch):
    """The rollout graph itself needs a GPU (tests/test_gpu.py); here: the CPU never tries it, and on a
    GPU a capture that fails stops the run with a message that says how to train without it."""
    import hgait_warp.training.runner as runner_module

    spec = make_spec("multigait", train={"num_envs": 2, "rollout_steps": 10})
    r = Runner(spec, GaitEnv(spec, 2, "cpu"), cuda_graph=True)
    assert r.cuda_graph is False
    r.cuda_graph = True  # as on a GPU

    def failing_capture(device, fn, generators):
        raise RuntimeError("operation not permitted when stream is capturing")

    monkeypatch.setattr(runner_module, "capture_graph", failing_capture)
    r.step()  # the first rollout runs op by op
    with pytest.raises(RuntimeError, match="not permitted.*train with --no-cuda-graph"):
        r.step()
