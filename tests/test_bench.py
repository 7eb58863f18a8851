"""``hgait bench --device cpu --num-envs 8 --json`` runs at CI size and its JSON carries every figure
issue 7 asks for: physics ceiling, env step and its ratio, gait kernels vs eager torch and their
share, training throughput and its ratio, memory per env — plus device, versions, commit, spec hash."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cli.bench import DEFAULT_SPEC
from cli.main import app
from gaitspec.io import load_spec
from gaitspec.overrides import apply_overrides

ROW_FIELDS = {
    "num_envs",
    "physics_steps_per_s",
    "env_steps_per_s",
    "env_vs_physics",
    "gait_kernels_ms",
    "eager_torch_ms",
    "kernels_speedup",
    "kernels_share_of_step",
    "train_env_steps_per_s",
    "train_vs_physics",
    "rollout_ms",
    "rollout_env_ms",
    "rollout_eager_ms",
    "update_ms",
    "update_eager_ms",
    "bytes_per_env",
    "max_envs_estimate",
    "randomized_env_steps_per_s",
    "nominal_env_steps_per_s",
    "randomization_cost",
    "physics_at_training_states_per_s",
    "train_vs_physics_at_training_states",
}


def test_bench_json_on_the_cpu(tmp_path):
    plot = tmp_path / "bench.png"
    result = CliRunner().invoke(
        app,
        [
            "bench",
            "--device",
            "cpu",
            "--num-envs",
            "8",
            "--repeats",
            "2",
            "--train-iterations",
            "1",
            "--json",
            "--plot",
            str(plot),
            "--set",
            "ppo.normalizer_update=update",  # a variant: the rollout without the normaliser's per-act update
            "--set",
            "train.rollout_steps=10",  # a short rollout: the same phases in a third of the time
        ],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout[result.stdout.index("{") :])
    for key in ("device", "versions", "commit", "spec", "spec_hash", "decimation", "rows"):
        assert key in data
    variant = apply_overrides(load_spec(DEFAULT_SPEC), ["ppo.normalizer_update=update", "train.rollout_steps=10"])
    assert data["spec_hash"] == variant.hash() != load_spec(DEFAULT_SPEC).hash()
    assert set(data["versions"]) == {"warp-lang", "mujoco", "mujoco-warp", "torch"}
    (row,) = data["rows"]
    assert set(row) == ROW_FIELDS
    assert row["num_envs"] == 8
    for key in ROW_FIELDS - {"num_envs", "randomization_cost"}:  # a cost near 0 may come out either side
        assert row[key] > 0, key
    # memory: at least the env's own float32 observation buffer, at most something sane
    assert 34 * 4 < row["bytes_per_env"] < 50e6
    # the ratios are what the figures say they are
    dec = data["decimation"]
    assert abs(row["env_vs_physics"] - row["env_steps_per_s"] * dec / row["physics_steps_per_s"]) < 1e-9
    assert abs(row["kernels_speedup"] - row["eager_torch_ms"] / row["gait_kernels_ms"]) < 1e-9
    loaded = row["train_env_steps_per_s"] * dec / row["physics_at_training_states_per_s"]
    assert abs(row["train_vs_physics_at_training_states"] - loaded) < 1e-9
    cost = row["nominal_env_steps_per_s"] / row["randomized_env_steps_per_s"] - 1
    assert abs(row["randomization_cost"] - cost) < 1e-9
    assert row["nominal_env_steps_per_s"] == row["env_steps_per_s"]  # multigait randomises nothing itself
    # the split of an iteration: its env part is the rollout's steps at the env step time measured above
    # (compared exactly: comparing it with the separately timed rollout was a timing test, and it failed
    # once on a busy 2-core machine, 1905 ms against 1.5 x 1072 ms)
    steps = variant.train.rollout_steps
    assert (
        abs(row["rollout_env_ms"] - steps * 1e3 * row["num_envs"] / row["env_steps_per_s"])
        < 1e-6 * row["rollout_env_ms"]
    )
    assert plot.stat().st_size > 0


def test_the_training_state_ceiling_restarts_each_chunk_from_the_same_states_bit_for_bit():
    # physics_from_current_states times chunks that each start from a snapshot of the worlds: the chunks load the
    # physics alike only if the restore brings back everything mujoco_warp.step reads, and the worlds must be
    # left as they were (the bench times it in the middle of a trained env)
    import mujoco_warp as mjw
    import numpy as np
    import torch
    import warp as wp

    from hgait_warp.analysis.bench import PHYSICS_STATE, physics_from_current_states, snapshot_physics
    from hgait_warp.sim.env import GaitEnv

    env = GaitEnv(load_spec(DEFAULT_SPEC), 4, device="cpu", seed=3)
    gen = torch.Generator().manual_seed(1)
    for _ in range(20):  # walking states: feet in and out of contact, torques, warm starts
        env.step(torch.randn(4, env.num_actions, generator=gen))
    world, d = env.world, env.world.d

    def state() -> dict:
        return {name: getattr(d, name).numpy().copy() for name in PHYSICS_STATE}

    before = state()
    restore = snapshot_physics(world)
    runs = []
    for _ in range(2):
        for _ in range(6):
            mjw.step(world.m, d)
        runs.append(state())
        restore()
    for name in PHYSICS_STATE:
        np.testing.assert_array_equal(runs[0][name], runs[1][name], err_msg=name)
        np.testing.assert_array_equal(state()[name], before[name], err_msg=name)
    assert not np.array_equal(runs[0]["qpos"], before["qpos"])  # the steps did move the robots
    assert physics_from_current_states(world, steps=8) > 0
    wp.synchronize()
    for name in PHYSICS_STATE:
        np.testing.assert_array_equal(state()[name], before[name], err_msg=name)


def test_bench_rejects_bad_env_counts():
    result = CliRunner().invoke(app, ["bench", "--device", "cpu", "--num-envs", "eight"])
    assert result.exit_code == 2
    assert "Traceback" not in result.output
    result = CliRunner().invoke(app, ["bench", "--device", "cpu", "--set", "ppo.normaliser_update=update"])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "ppo.normaliser_update" in result.output


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides",
    [
        [],  # the bench's spec as shipped (c2 of the forward error, squared joint speeds, relu amplitude)
        [
            "robot.dof=12",
            "costs.linear_velocity_error=full",
            "costs.joint_speed_norm=abs",
            "costs.torque_norm=power",
            "cpg.amplitude=softplus",
            "cpg.amplitude_min=0.05",
        ],
    ],
    ids=["multigait", "every-option"],
)
def test_the_eager_torch_step_computes_what_the_gait_kernels_compute(overrides):
    # The bench's kernels-vs-eager figure compares like with like only while both compute the same math.
    import torch

    from gaitspec.overrides import apply_overrides
    from hgait_warp.analysis.bench import eager_gait_step
    from hgait_warp.sim.env import GaitEnv

    spec = apply_overrides(load_spec(DEFAULT_SPEC), overrides)
    env = GaitEnv(spec, 6, device="cpu", seed=2)
    gen = torch.Generator().manual_seed(0)
    for _ in range(7):  # a state away from the nominal pose: moving feet, torques, a CPG mid-cycle
        env.step(torch.randn(6, env.num_actions, generator=gen))
    env.torch.action.copy_(torch.randn(6, env.num_actions, generator=gen))
    outputs = ("theta", "stance", "terms", "reward", "obs")
    env.gait_kernels()
    kernels = {name: getattr(env.torch, name).clone() for name in outputs}
    kernels["targets"] = env.world.torch.targets.clone()
    eager_gait_step(env)()
    eager = {name: getattr(env.torch, name).clone() for name in outputs}
    eager["targets"] = env.world.torch.targets.clone()
    for name, value in kernels.items():
        torch.testing.assert_close(eager[name], value, rtol=1e-4, atol=1e-5, check_dtype=False, msg=name)


def test_merged_bench_runs_keep_every_row_in_env_order_and_refuse_another_machine(tmp_path):
    # tools/merge_bench.py: the scale phase benches each env count in its own process, then merges
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent.parent / "tools"))
    import merge_bench

    def result(counts, device="NVIDIA H100 80GB HBM3"):
        rows = [
            {"num_envs": n, "physics_steps_per_s": 4.0 * n, "env_steps_per_s": n, "train_env_steps_per_s": n / 2}
            for n in counts
        ]
        return {
            "device": device,
            "commit": "abc",
            "spec": "multigait",
            "spec_hash": "h",
            "decimation": 4,
            "rollout_steps": 50,
            "compiled_updates": False,
            "rows": rows,
        }

    files = []
    for i, counts in enumerate(([262144], [4096, 65536], [16384])):
        files.append(tmp_path / f"bench-{i}.json")
        files[-1].write_text(json.dumps(result(counts)))
    out, fig = tmp_path / "scale.json", tmp_path / "scale.png"
    assert merge_bench.main([*map(str, files), "--out", str(out), "--plot", str(fig)]) == 0
    merged = json.loads(out.read_text())
    assert [r["num_envs"] for r in merged["rows"]] == [4096, 16384, 65536, 262144]
    assert merged["device"] == "NVIDIA H100 80GB HBM3" and fig.stat().st_size > 0

    other = tmp_path / "h200.json"
    other.write_text(json.dumps(result([524288], device="NVIDIA H200")))
    assert merge_bench.main([str(files[0]), str(other), "--out", str(tmp_path / "bad.json")]) == 1
    assert not (tmp_path / "bad.json").exists()
    twice = tmp_path / "twice.json"
    twice.write_text(json.dumps(result([16384])))
    assert merge_bench.main([str(files[2]), str(twice), "--out", str(tmp_path / "bad.json")]) == 1


def test_a_bench_that_fails_at_one_env_count_keeps_the_counts_before_it(tmp_path, monkeypatch):
    # e.g. CUDA out of memory at the largest count: the JSON keeps the measured rows, says why it stopped, exit 1
    from dataclasses import fields

    from hgait_warp.analysis import bench as lib

    def bench_one(spec, n, *args):
        if n > 4:
            raise RuntimeError("CUDA out of memory. Tried to allocate 3.12 GiB")
        return lib.BenchRow(**{f.name: n if f.name == "num_envs" else 1.0 for f in fields(lib.BenchRow)})

    monkeypatch.setattr(lib, "bench_one", bench_one)
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(app, ["bench", "--device", "cpu", "--num-envs", "4,8,16", "--out", str(out)])
    assert result.exit_code == 1
    assert "benchmark failed: CUDA out of memory" in result.output and "Traceback" not in result.output
    partial = json.loads(out.read_text())
    assert [row["num_envs"] for row in partial["rows"]] == [4]
    assert partial["incomplete"].startswith("CUDA out of memory") and partial["spec"] == "multigait"
