"""The diagnostics under tools/ keep working: train_high_level.py trains a high level over a frozen low
level and reports the period it picks per command; reward_vs_period.py scores held periods;
profile_iteration.py times and profiles a training iteration; compare_rsl_rl.py trains both learners;
noisy_reward.py gives the mean period that clamped exploration noise prefers; footfall_fine.py times footfalls to a
physics step."""

from __future__ import annotations

import gzip
import importlib.metadata
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from gaitspec.io import load_spec

ROOT = Path(__file__).resolve().parents[1]


def untrained_pace_controller(path: Path) -> Path:
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.export import export_controller
    from hgait_warp.training.runner import Runner

    spec = load_spec(ROOT / "specs" / "pace.yaml")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 2, "rollout_steps": 10})})
    return export_controller(Runner(spec, GaitEnv(spec, 2, "cpu")), path / "controller.pt")


def load_tool(name: str):
    """A tools/ script as a module (its functions, without running main)."""
    import importlib.util

    module_spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    tool = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(tool)
    return tool


def run_tool(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_train_high_level_over_a_frozen_low_level(tmp_path):
    spec = load_spec(ROOT / "specs" / "pace.yaml")
    controller = untrained_pace_controller(tmp_path)
    proc = run_tool(
        str(ROOT / "tools" / "train_high_level.py"),
        str(controller),
        "--iterations",
        "1",
        "--envs",
        "2",
        "--cost-scale",
        "0.97",  # at the budget schedule's k_c_final: held, so no schedule bound applies
        "--set",
        "policy.high.noise_hold=4",
        "--set",
        "ppo_high.epochs=1",
        "--set",
        "ppo_high.bounds_loss_coef=10",
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    line = json.loads(proc.stdout.strip().splitlines()[-1])
    assert line["iteration"] == 1
    assert set(line["period_at"]) == {"0.3", "0.6", "0.9", "1.2", "1.5"}
    lo, hi = spec.cpg.period
    assert all(0 < p < 2 * hi for p in line["period_at"].values())


def test_train_high_level_names_a_bad_override_without_a_traceback(tmp_path, monkeypatch, capsys):
    controller = untrained_pace_controller(tmp_path)
    argv = ["train_high_level.py", str(controller), "--set", "policy.high.noise_hold=-1"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as stop:
        load_tool("train_high_level").main()
    assert stop.value.code == 2  # argparse's usage error
    assert "policy.high.noise_hold" in capsys.readouterr().err


def test_reward_vs_period_scores_each_held_period(tmp_path):
    controller = untrained_pace_controller(tmp_path)
    proc = run_tool(
        str(ROOT / "tools" / "reward_vs_period.py"),
        str(controller),
        "--command",
        "0.6",
        "--periods",
        "0.2,0.5",
        "--envs",
        "2",
        "--seconds",
        "1",
        "--warmup",
        "0.5",
        "--set",
        "costs.linear_velocity_error=forward",
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]  # after Warp's banner
    assert [line["period"] for line in lines] == [0.2, 0.5]
    for line in lines:
        assert len(line["terms"]) == 10 and line["velocity_yz"] >= 0
        # an untrained walker may fall (reward - penalty on that step); otherwise reward = sum of the shares
        assert line["reward"] <= sum(line["terms"].values()) + 1e-3


def test_reward_vs_period_noise_redraws_the_clamped_period_every_hold(tmp_path):
    tool = load_tool("reward_vs_period")
    spec = load_spec(ROOT / "specs" / "pace.yaml")  # CPG range 0.1-1.2 s, control_dt 0.01
    draws = {}
    for mean in (0.15, 0.6):
        period, on_step = tool.noisy_period(spec, mean, 0.2, 0.05, 64, 7, "cpu")
        seen = [period.clone()]
        for done in range(1, 11):
            on_step(done, 10)
            seen.append(period.clone())
        # a new draw after every 5 steps (0.05 s), held in between
        assert all(torch.equal(seen[i], seen[i - 1]) != (i % 5 == 0) for i in range(1, 11))
        draws[mean] = torch.stack([seen[0], seen[5], seen[10]])
    gen = torch.Generator().manual_seed(7)
    eps = torch.stack([torch.randn(64, 1, generator=gen) for _ in range(3)])  # the same draws for every mean
    for mean, got in draws.items():
        torch.testing.assert_close(got, (mean + 0.2 * eps).clamp(0.1, 1.2))
    assert (draws[0.15] == 0.1).any()  # the clamp is part of what the policy meets
    controller = untrained_pace_controller(tmp_path)
    proc = run_tool(
        str(ROOT / "tools" / "reward_vs_period.py"), str(controller), "--command", "0.6", "--periods", "0.4",
        "--noise", "0.1", "--envs", "2", "--seconds", "1", "--warmup", "0.5",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    (line,) = [json.loads(x) for x in proc.stdout.splitlines() if x.startswith("{")]
    assert line["period"] == 0.4 and line["noise"] == 0.1 and line["hold"] == 1.0


def test_profile_iteration_prints_the_split_and_the_tables():
    proc = run_tool(
        str(ROOT / "tools" / "profile_iteration.py"),
        str(ROOT / "specs" / "pace.yaml"),
        "--device",
        "cpu",
        "--num-envs",
        "2",
        "--iterations",
        "2",
        "--top",
        "3",
        "--set",
        "train.rollout_steps=10",
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "rollout" in proc.stdout and "updates" in proc.stdout and "Self CPU" in proc.stdout


def test_compare_rsl_rl_trains_both_learners_and_reports_quarters(tmp_path):
    pytest.importorskip("rsl_rl")
    from hgait_warp.gait.costs import TERM_NAMES

    out = tmp_path / "compare.jsonl"
    args = (
        str(ROOT / "tools" / "compare_rsl_rl.py"),
        str(ROOT / "specs" / "baseline.yaml"),
        "--num-envs",
        "2",
        "--iterations",
        "4",
        "--seeds",
        "1",
        "--set",
        "train.rollout_steps=10",
        "--out",
        str(out),
        "--learner",
        "rsl_rl",
        "--learner",
        "scalar=hgait policy.low.std_type=scalar",
        "--details",
    )
    proc = run_tool(*args)
    assert proc.returncode == 0, proc.stderr[-2000:]
    runs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(r["learner"], r["seed"], len(r["reward"]), len(r["tracking"])) for r in runs] == [
        ("rsl_rl", 1, 4, 4),
        ("scalar", 1, 4, 4),
    ]
    assert runs[1]["overrides"] == ["train.rollout_steps=10", "policy.low.std_type=scalar"]
    assert all(r["device"] and r["commit"] for r in runs)  # each run says where and from which code
    assert all(r["versions"]["rsl-rl-lib"] == importlib.metadata.version("rsl-rl-lib") for r in runs)  # and with what
    for r in runs:  # --details: the same per-iteration series from both learners
        details = r["details"]
        assert sorted(details) == ["kl", "lr", "std", "surrogate", "terms", "value"]
        assert all(len(series) == 4 for series in details.values())
        assert all(1e-5 <= lr <= 1e-2 for lr in details["lr"])  # the adaptive schedule's bounds
        assert all(kl >= 0 for kl in details["kl"]) and all(std > 0 for std in details["std"])
        assert all(list(terms) == list(TERM_NAMES) for terms in details["terms"])
    assert "| rsl_rl | 1 |" in proc.stdout and "| scalar | 1 |" in proc.stdout
    again = run_tool(*args)  # both runs are in the file: nothing trains again
    assert again.returncode == 0 and len(out.read_text().splitlines()) == 2
    bad = run_tool(*args[:2], "--learner", "rsl_rl ppo.epochs=2", "--out", str(out))
    assert bad.returncode == 2 and "--learner" in bad.stderr and "Traceback" not in bad.stderr


def test_compare_rsl_rl_trains_a_hierarchical_low_level_under_a_fixed_period(tmp_path):
    pytest.importorskip("rsl_rl")
    out = tmp_path / "compare.jsonl"
    # multigait: the low level of `gpu_session.sh learning-low`, without the quiet amplitude noise (rsl_rl has one
    # init std for every action)
    common = (str(ROOT / "tools" / "compare_rsl_rl.py"), str(ROOT / "specs" / "multigait.yaml"))
    sets = ("--set", "train.rollout_steps=10", "--set", "cpg.amplitude_std=null")
    args = (*common, "--num-envs", "2", "--iterations", "2", "--seeds", "1", *sets)
    proc = run_tool(*args, "--period", "0.4", "--out", str(out), "--learner", "rsl_rl", "--learner", "hgait")
    assert proc.returncode == 0, proc.stderr[-2000:]
    runs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(r["learner"], r["period"], len(r["reward"])) for r in runs] == [("rsl_rl", 0.4, 2), ("hgait", 0.4, 2)]
    missing = run_tool(*args, "--out", str(out))
    assert missing.returncode == 2 and "--period: a hierarchical spec needs one" in missing.stderr
    flat = run_tool(str(ROOT / "tools" / "compare_rsl_rl.py"), str(ROOT / "specs" / "baseline.yaml"), "--period", "0.4")
    assert flat.returncode == 2 and "end_to_end spec has no CPG period" in flat.stderr


def test_compare_rsl_rl_quarter_means_by_hand():
    tool = load_tool("compare_rsl_rl")
    quarter_means, summarise = tool.quarter_means, tool.summarise
    values = [float(i) for i in range(1, 21)]  # 20 iterations: quarters end at 5, 10, 15, 20
    assert quarter_means(values) == [3.0, 8.0, 13.0, 18.0]  # means of 1-5, 6-10, 11-15, 16-20
    runs = [{"learner": "a", "seed": s, "reward": [v * s for v in values], "tracking": values} for s in (1, 2, 3)]
    stats = summarise(runs)["a"]
    assert stats["seeds"] == [1, 2, 3] and stats["reward"][0] == (6.0, 3.0, 9.0)  # median, min, max


@pytest.mark.skipif(not any(map(shutil.which, ("c++", "g++"))), reason="torch.compile on the CPU needs a C++ compiler")
def test_bench_act_times_the_act_path_the_learners_would_take():
    # The compiled variant must store what the learners' own act stores, or its time says nothing.
    bench_act = load_tool("bench_act")
    spec = load_spec(ROOT / "specs" / "multigait.yaml")
    stored = []
    for compiled in (False, True):
        run, _, low = bench_act.rollout_fn(spec, 8, "cpu", compiled)
        run()
        stored.append([low.storage.obs, low.storage.actions, low.storage.log_probs, low.storage.returns])
    for a, b in zip(*stored):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("tool", sorted(p.name for p in (ROOT / "tools").glob("*.py")))
def test_every_tool_starts(tool):
    # The tools import the library by module path: a move in hgait_warp must take them along.
    proc = run_tool(str(ROOT / "tools" / tool), "--help")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "usage:" in proc.stdout


def test_openloop_cpg_stands_at_zero_amplitude_and_walks_backward_on_thighs_alone():
    # results/experiments.md: a thigh swing without lifted calves walks the robot backward, whichever A's sign
    import numpy as np

    tool = load_tool("openloop_cpg")
    spec = load_spec(ROOT / "specs" / "trot.yaml")
    phase = np.asarray(spec.gaits["trot"].phase, dtype=float)
    still = tool.walk(spec, phase, amplitude=0.0, period=0.5, lift=0.0, seconds=1.0)
    assert abs(still["speed"]) < 0.05 and still["fell_at"] is None
    assert still["stance_contact"] == still["swing_contact"] == 1.0  # the nominal pose: four feet down
    for amplitude in (0.6, -0.6):
        swing = tool.walk(spec, phase, amplitude=amplitude, period=0.5, lift=0.0, seconds=2.0)
        assert swing["speed"] < -0.3, amplitude


def test_openloop_cpg_measures_the_thighs_amplitude_and_lag_of_a_known_swing():
    # targets a sin(w t + phi_i); joints 0.4 a sin(w t + phi_i - 30 deg) + an offset: amplitude 0.4 a, 30 deg late
    import numpy as np

    tool = load_tool("openloop_cpg")
    period, a, phase = 0.4, 0.3, np.array([0.0, np.pi, np.pi, 0.0])
    w = 2 * np.pi / period
    swings = [
        (t, a * np.sin(w * t + phase), 0.4 * a * np.sin(w * t + phase - np.radians(30)) + 0.02)
        for t in np.arange(1, 201) * 0.01
    ]
    amplitude, lag = tool._thigh_following(swings, period, phase)
    assert amplitude == pytest.approx(0.4 * a, rel=1e-9) and lag == pytest.approx(30.0, abs=1e-7)


def test_power_by_joint_spectrum_splits_the_stride_from_the_jitter():
    # one joint: 0.3 sin at the gait frequency plus 0.1 sin at 4x it; the other still. Whole cycles, so no
    # leakage: the share above 2.5x the gait frequency is 0.1^2 / (0.3^2 + 0.1^2) = 0.1, std sqrt(0.05)
    import numpy as np

    tool = load_tool("power_by_joint")
    period, dt = 0.2, 0.01
    t = np.arange(300) * dt  # 15 cycles
    w = 2 * np.pi / period
    targets = np.stack([0.3 * np.sin(w * t) + 0.1 * np.sin(4 * w * t) - 1.0, np.full_like(t, 0.5)], axis=1)
    std, high = tool.target_spectrum(targets, period, dt)
    assert std[0] == pytest.approx(np.sqrt(0.05), rel=1e-9) and std[1] == pytest.approx(0.0, abs=1e-12)
    assert high[0] == pytest.approx(0.1, rel=1e-9) and high[1] == 0.0


def test_power_by_joint_counts_the_steps_whose_thigh_targets_sit_at_nominal():
    # A = 0 (the ReLU clipped): every thigh target at the nominal angle; the calves may move
    import numpy as np

    tool = load_tool("power_by_joint")
    spec = load_spec(ROOT / "specs" / "multigait.yaml")
    q0 = spec.robot.nominal
    still = [q0.thigh, q0.calf - 0.2] * 4
    swing = [q0.thigh + 0.01, q0.calf, q0.thigh, q0.calf, q0.thigh, q0.calf, q0.thigh - 0.01, q0.calf]
    targets = np.array([still, swing, still, still])
    assert tool.zero_amplitude_share(targets, spec) == 0.75


def test_power_by_joint_swing_splits_each_joint_kind_by_its_legs_contact():
    # two legs of (thigh, calf); leg 0 on the ground at steps 0-1, leg 1 at steps 2-3. Hand-computed: the thighs'
    # stance steps are (leg 0: power 4, done 1 at steps 0-1) and (leg 1: 2, 2 at steps 2-3), averaged over 4 steps
    # and 2 legs: stance done (1+1+2+2)/8 = 0.75, absorbed (3+3+0+0)/8 = 0.75; swing done 0, absorbed (3+3+4+4)/8
    import numpy as np

    tool = load_tool("power_by_joint")
    contact = np.array([[1, 0], [1, 0], [0, 1], [0, 1]], dtype=bool)
    thigh0 = [(4, 1), (4, 1), (3, 0), (3, 0)]  # leg 0's thigh: (power, done) per step
    thigh1 = [(4, 0), (4, 0), (2, 2), (2, 2)]
    power = np.zeros((4, 4))
    done = np.zeros((4, 4))
    power[:, 0], done[:, 0] = zip(*thigh0)
    power[:, 2], done[:, 2] = zip(*thigh1)
    speed = np.tile([-1.0, 5.0, 3.0, 7.0], (4, 1))  # |q̇| 1 / 3 for the thighs, whatever the contact
    damping = np.tile([2.0, 0.0, 4.0, 0.0], (4, 1))  # stance (2+2+4+4)/8, swing the same
    out = tool.split_by_contact(power, done, damping, speed, contact, ["thigh", "calf"])
    assert out["thigh"]["stance"] == pytest.approx((0.75, 0.75)) and out["thigh"]["swing"] == pytest.approx((0.0, 1.75))
    assert out["thigh"]["speed"] == pytest.approx((2.0, 2.0)) and out["calf"]["stance"] == (0.0, 0.0)
    assert out["thigh"]["damping"] == pytest.approx((1.5, 1.5))
    total = sum(out["thigh"]["stance"]) + sum(out["thigh"]["swing"])
    assert total == pytest.approx(power[:, [0, 2]].mean())  # stance + swing is the joint's power


def test_power_by_joint_swing_apex_counts_only_whole_swings():
    import numpy as np

    tool = load_tool("power_by_joint")
    # leg 0: in the air at steps 1-3 (apex 0.07) and from step 6 to the end (not landed: left out); leg 1 never lifts
    contact = np.array([[1, 1], [0, 1], [0, 1], [0, 1], [1, 1], [1, 1], [0, 1], [0, 1]], dtype=bool)
    height = np.array(
        [[0.02, 0.02], [0.05, 0.02], [0.07, 0.02], [0.04, 0.02], [0.02, 0.02], [0.02, 0.02]] + [[0.09, 0.02]] * 2
    )
    assert tool.swing_apexes(height, contact) == [0.07]


def test_power_by_joint_set_walks_the_controller_under_the_changed_spec():
    # --set robot.kd=0: the PD in plain MuJoCo has no damping term, so none is dissipated; a bad field is named
    import numpy as np

    from gaitspec.overrides import apply_overrides
    from hgait_warp.analysis import play

    tool = load_tool("power_by_joint")
    controller, spec, _ = play.load(ROOT / "results" / "multigait")
    player = play.Player(controller, apply_overrides(spec, ["robot.kd=0.0"]))
    r = tool.power_by_joint(player, 0.6, seconds=0.2, warmup=0.1)
    assert player.robot.kd == 0.0 and np.all(r["joint_damping"] == 0.0) and r["power"].sum() > 0
    proc = run_tool(str(ROOT / "tools" / "power_by_joint.py"), "results/multigait", "--set", "robot.kdd=1")
    assert proc.returncode == 2 and "unknown key 'kdd'; did you mean 'kd'?" in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_power_by_joint_spectrum_refuses_an_end_to_end_controller(tmp_path):
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.export import export_controller
    from hgait_warp.training.runner import Runner

    spec = load_spec(ROOT / "specs" / "baseline.yaml")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 2, "rollout_steps": 10})})
    path = export_controller(Runner(spec, GaitEnv(spec, 2, "cpu")), tmp_path / "controller.pt")
    proc = run_tool(str(ROOT / "tools" / "power_by_joint.py"), str(path), "--spectrum", "--commands", "0.3")
    assert proc.returncode == 2 and "end-to-end; it has no gait period" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_contact_softness_refuses_a_time_constant_under_two_physics_steps():
    proc = run_tool(str(ROOT / "tools" / "contact_softness.py"), "results/multigait", "--timeconsts", "0.02,0.001")
    assert proc.returncode == 2 and "below twice the physics step" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stdout == ""  # checked before any walking


def test_bench_normalizer_candidate_keeps_the_statistics_and_the_tool_runs():
    tool = load_tool("bench_normalizer")
    from hgait_warp.ppo.normalizer import batch_stats

    gen = torch.Generator().manual_seed(0)
    x = torch.randn(64, 5, generator=gen) * 3 + 1
    x[7, 2] = float("nan")  # a diverged world's row, masked out
    mask = torch.ones(64, dtype=torch.bool)
    mask[7] = mask[40] = False
    n, mean, m2 = batch_stats(x, mask)
    n_c, mean_c, m2_c = tool.batch_stats_matmul(x, mask)
    ref = x[mask].double()  # float64 two-pass reference over the kept rows
    assert n_c == n == 62
    torch.testing.assert_close(mean_c, ref.mean(0), rtol=1e-14, atol=0)
    torch.testing.assert_close(m2_c, ((ref - ref.mean(0)) ** 2).sum(0), rtol=1e-12, atol=0)
    torch.testing.assert_close(m2_c, m2, rtol=1e-12, atol=0)
    torch.testing.assert_close(mean_c, mean, rtol=1e-14, atol=0)

    proc = run_tool(
        str(ROOT / "tools" / "bench_normalizer.py"),
        str(ROOT / "specs" / "multigait.yaml"),
        "--device",
        "cpu",
        "--num-envs",
        "8",
        "--repeats",
        "2",
        "--candidate",
        "matmul",
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [r["learner"] for r in rows] == ["low", "high"]
    assert all(r["current_us"] > 0 and r["candidate_us"] > 0 and r["max_rel_diff"] < 1e-12 for r in rows)


def test_bench_normalizer_warp_update_matches_a_float64_reference():
    # the fused candidate (two Warp kernels) against numpy in float64: masked and non-finite rows left out,
    # the running count, mean and M2 over three batches, and forward's float32 mean and std
    import numpy as np

    from hgait_warp.ppo.normalizer import EmpiricalNormalization

    tool = load_tool("bench_normalizer")
    gen = torch.Generator().manual_seed(0)
    norm, seen = EmpiricalNormalization(5), []
    for step in range(3):
        x = torch.randn(40, 5, generator=gen) * (step + 1) + 3
        x[4, 2] = float("nan") if step == 1 else x[4, 2]
        mask = (torch.rand(40, generator=gen) > 0.25).float()
        tool.warp_update(norm, x, mask)
        keep = (mask > 0) & torch.isfinite(x).all(1)
        seen.append(x[keep].double().numpy())
    ref = np.concatenate(seen)
    n, mean, m2 = norm.stats()
    assert n.item() == len(ref)
    np.testing.assert_allclose(mean.numpy(), ref.mean(0), rtol=1e-12)
    np.testing.assert_allclose(m2.numpy(), ((ref - ref.mean(0)) ** 2).sum(0), rtol=1e-10)
    used_mean, used_std = norm.applied()
    np.testing.assert_allclose(used_mean.numpy(), ref.mean(0).astype(np.float32), rtol=1e-6)
    np.testing.assert_allclose(used_std.numpy(), ref.std(0).astype(np.float32), rtol=1e-6)


def test_gpu_session_packs_runs_in_parts_that_come_back_whole(tmp_path):
    # what comes back from the device's $OUT is cut at 16 MiB a file: pack_runs splits, cat + tar restores
    script = (ROOT / "tools" / "gpu_session.sh").read_text()
    start = script.index("pack_runs() {")
    (tmp_path / "pack.sh").write_text(script[start : script.index("\n}\n", start) + 3])
    checkpoint = tmp_path / "runs" / "a" / "checkpoints" / "latest.pt"
    checkpoint.parent.mkdir(parents=True)
    data = os.urandom(17 << 20)  # incompressible: two parts
    checkpoint.write_bytes(data)
    (tmp_path / "runs" / "sweep.json").write_text("{}")
    (tmp_path / "out").mkdir()
    cmd = "set -uo pipefail; source pack.sh; pack_runs runs/*/checkpoints/latest.pt > /dev/null"
    subprocess.run(["bash", "-c", cmd], cwd=tmp_path, env={**os.environ, "OUT": str(tmp_path / "out")}, check=True)
    parts = sorted((tmp_path / "out").glob("runs.tar.gz.*"))
    assert len(parts) == 2 and all(p.stat().st_size <= 15 << 20 for p in parts)
    back = tmp_path / "back"
    back.mkdir()
    subprocess.run(["bash", "-c", f"cat {tmp_path}/out/runs.tar.gz.* | tar xz"], cwd=back, check=True)
    assert (back / "runs" / "a" / "checkpoints" / "latest.pt").read_bytes() == data
    assert (back / "runs" / "sweep.json").read_text() == "{}"


def test_gpu_lean_tree_moves_only_committed_sweeps_aside_and_back(tmp_path):
    # the device calls carry the working tree: results/sweeps leaves it for them, and git can always restore it
    def git(*args):
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=tmp_path, check=True)

    (tmp_path / "tools").mkdir()
    shutil.copy(ROOT / "tools" / "gpu_lean_tree.sh", tmp_path / "tools")
    run_file = tmp_path / "results" / "sweeps" / "s" / "eval.json"
    run_file.parent.mkdir(parents=True)
    run_file.write_text("{}")
    git("init", "-q")
    git("add", ".")
    git("commit", "-qm", "x")

    def lean(step):
        return subprocess.run(["bash", "tools/gpu_lean_tree.sh", step], cwd=tmp_path, capture_output=True, text=True)

    assert lean("aside").returncode == 0 and not run_file.exists()
    assert (tmp_path / ".gpu" / "sweeps-aside" / "s" / "eval.json").read_text() == "{}"
    again = lean("aside")
    assert again.returncode == 1 and "back" in again.stderr  # one folder aside at a time
    assert lean("back").returncode == 0 and run_file.read_text() == "{}"
    run_file.write_text('{"changed": 1}')
    dirty = lean("aside")
    assert dirty.returncode == 1 and "uncommitted" in dirty.stderr and run_file.exists()
    assert lean("back").returncode == 1 and lean("sideways").returncode == 2


def test_period_line_draws_line_is_the_command_draws_centre():
    # trot: periods 0.1-1.0 s over commands 0.1-1.5 m/s; by hand at 0.3 m/s: 1.0 - 0.9 * 0.2 / 1.4
    tool = load_tool("period_line")
    spec = load_spec(ROOT / "specs" / "trot.yaml")
    line = tool.draws_line(spec, [0.1, 0.3, 1.5, 2.0])
    assert line == pytest.approx([1.0, 1.0 - 0.9 * 0.2 / 1.4, 0.1, 0.1], abs=1e-12)
    # a widened CPG range with the draws kept on 0.1-1.0 s (quiet-j's trot-T12): the draws' range sets the line
    from gaitspec.overrides import apply_overrides

    wide = apply_overrides(spec, ["cpg.period=[0.1,1.2]", "train.random_period.period=[0.1,1.0]"])
    assert tool.draws_line(wide, [0.3]) == pytest.approx([1.0 - 0.9 * 0.2 / 1.4], abs=1e-12)


def test_period_line_prints_each_controllers_clamped_mean(capsys, monkeypatch):
    tool = load_tool("period_line")
    monkeypatch.setattr(sys, "argv", ["period_line.py", str(ROOT / "results" / "trot"), "--commands", "0.1,0.9"])
    tool.main()
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.startswith("{")]
    assert [r["controller"] for r in rows] == [str(ROOT / "results" / "trot"), "the draws' line"]
    low, high = load_spec(ROOT / "specs" / "trot.yaml").cpg.period
    assert all(low <= p <= high for p in rows[0]["period"]) and rows[0]["period"][0] > rows[0]["period"][1]


def test_eval_overrides_sweep_passes_its_seconds_and_reports_the_sweep(monkeypatch, tmp_path, capsys):
    import hgait_warp.analysis.evaluate as evaluate_module

    asked = {}

    def fake_evaluate(run, device, **kwargs):  # the evaluation itself is the test above's
        asked.update(kwargs)
        return {"per_command": [{"command": 0.6}], "sweep": {"tracking_error": 0.123}}

    monkeypatch.setattr(evaluate_module, "evaluate", fake_evaluate)
    assert load_tool("eval_overrides").main([str(tmp_path), "--commands", "0.6", "--sweep", "7"]) == 0
    line = json.loads(capsys.readouterr().out)
    assert asked["sweep_seconds"] == 7.0 and line["sweep_tracking_error"] == 0.123


def test_eval_overrides_changes_only_what_it_sets_and_names_a_bad_field(tmp_path, capsys):
    from hgait_warp.analysis.evaluate import evaluate

    run = untrained_pace_controller(tmp_path)
    tool = load_tool("eval_overrides")
    opts = "--commands 0.6 --envs 2 --seconds 1 --warmup 0.5".split() + ["--out", str(tmp_path / "lines.jsonl")]
    assert tool.main([str(run), *opts]) == 0
    assert tool.main([str(run), *opts, "--set", "cpg.amplitude_min=0.5"]) == 0
    plain, floored = (json.loads(line) for line in (tmp_path / "lines.jsonl").read_text().splitlines())
    direct = evaluate(run, "cpu", commands=(0.6,), envs_per_command=2, seconds=1.0, warmup=0.5, sweep_seconds=0.0)
    assert plain["overrides"] == [] and floored["overrides"] == ["cpg.amplitude_min=0.5"]
    assert plain["per_command"][0]["tracking_error"] == direct["per_command"][0]["tracking_error"]
    assert "sweep_tracking_error" not in plain
    # an untrained policy's A sits near the transform's middle; a floor of 0.5 rad swings the thighs harder
    assert floored["per_command"][0]["power"] != plain["per_command"][0]["power"]
    capsys.readouterr()
    assert tool.main([str(run), *opts, "--set", "cpg.amplitude_mni=0.5"]) == 2
    assert "amplitude_mni" in capsys.readouterr().err


def test_noisy_reward_against_hand_computed_cases(tmp_path):
    tool = load_tool("noisy_reward")
    held, tent = [0.1, 0.2, 0.3], [0.0, 1.0, 0.0]  # R(T) = 1 - 10 |T - 0.2|, beyond the ends too
    # far from the clamp, symmetric noise: E[R] = 1 - 10 E|T - 0.2| = 1 - 10 std sqrt(2 / pi) at mean 0.2
    assert tool.noisy_reward(0.2, 0.02, 0.0, 1.2, held, tent) == pytest.approx(1 - 0.2 * (2 / math.pi) ** 0.5, abs=1e-4)
    mean, _ = tool.best_mean(0.02, 0.0, 1.2, held, tent)
    assert mean == pytest.approx(0.2, abs=0.003)
    # the clamp at the best period: every sample below it runs at the best, so the best mean lies below it
    mean, value = tool.best_mean(0.05, 0.2, 1.2, held, tent)
    assert mean < 0.2 and value == pytest.approx(1.0, abs=1e-3)
    # a reward that falls off 4x faster above its best than below: the noise pulls the mean down
    skewed = [0.6, 1.0, -0.6]  # slopes +4 and -16 per 0.1 s
    mean, _ = tool.best_mean(0.05, 0.0, 1.2, held, skewed)
    assert mean < 0.19
    lines = tmp_path / "rvp.jsonl"
    lines.write_text("".join(json.dumps({"period": t, "reward": r}) + "\n" for t, r in [(0.3, 0.0), (0.2, 1.0)]))
    out = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "noisy_reward.py"), str(lines), "--floor", "0.2", "--stds", "0.05"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    row = json.loads(out)
    assert row["at_clamp"] and row["period"] == 0.2 and row["reward_best_period"] == 0.2


def test_footfall_fine_measures_both_rates_of_one_walk():
    proc = run_tool(
        str(ROOT / "tools" / "footfall_fine.py"), str(ROOT / "results" / "multigait"), "--commands", "1.2",
        "--seconds", "2", "--warmup", "0.5",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    row = json.loads(proc.stdout)
    assert row["command"] == 1.2 and row["gait"] == "bound"
    coarse, fine = row["control_rate"], row["physics_rate"]
    assert coarse["expected_footfall_phase"] == fine["expected_footfall_phase"] == [0.0, 0.0, 0.5, 0.5]
    # the same touchdowns, timed to a control step (10 ms) or a physics step (2.5 ms)
    assert fine["stride_period"] == pytest.approx(coarse["stride_period"], abs=0.01)
    for a, b in zip(coarse["footfall_phase"], fine["footfall_phase"]):
        assert min(abs(a - b), 1 - abs(a - b)) <= 0.01 / fine["stride_period"] + 1e-9


def test_cpg_period_means_clamped_are_the_periods_the_eval_measured():
    # The CPG policy sees the command alone, so at a held command its mean period clamped to the CPG range is the
    # period the GPU eval recorded at every step (eval.json, per command).
    proc = run_tool(str(ROOT / "tools" / "cpg_period_means.py"), str(ROOT / "results" / "multigait"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    row = json.loads(proc.stdout)
    lo, hi = row["cpg_period"]
    evaluated = json.loads((ROOT / "results" / "multigait" / "eval.json").read_text())["per_command"]
    for c in evaluated:
        assert min(max(row["mean_period"][f"{c['command']:g}"], lo), hi) == pytest.approx(c["period"], abs=2e-4)


def test_cpg_period_means_of_a_checkpoint_are_its_cpg_learners_means(tmp_path):
    # a training checkpoint (not an exported controller): its CPG learner rebuilt on the CPU gives the live learner's
    # means, its normaliser's statistics included (moved off their initial values here, so a lost one shows)
    import torch

    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.checkpoint import save_checkpoint
    from hgait_warp.training.runner import Runner
    from tests.tiny_runs import tiny

    tool = load_tool("cpg_period_means")
    spec = tiny("multigait")
    runner = Runner(spec, GaitEnv(spec, 4, "cpu"))
    high = runner.high
    with torch.no_grad():
        for param in high.actor_critic.parameters():
            param.add_(0.1 * torch.randn_like(param))
    assert high.obs_normalizer is not None
    high.obs_normalizer.update(torch.rand(64, 1) * 1.5)
    path = tmp_path / "latest.pt"
    save_checkpoint(path, runner.state_dict())
    commands = [0.3, 0.9, 1.5]
    means, loaded_spec, iteration = tool.checkpoint_means(str(path), commands)
    with torch.no_grad():
        live = high.act_inference(torch.tensor(commands).unsqueeze(1)).squeeze(1).tolist()
    assert means == pytest.approx(live, rel=1e-6) and loaded_spec.hash() == spec.hash() and iteration == 0


def test_ship_run_supersedes_another_spec_and_links_the_seeds(tmp_path):
    # results/ as the repository keeps it: the shipped controller, its seeds as links (seed 1 the shipped folder),
    # a sweep's runs; shipping a run of another spec moves the old one aside under its commit, not over it
    ship_run = load_tool("ship_run")
    results, source = tmp_path / "results", ROOT / "results"

    def place(src: Path, dest: Path) -> Path:
        dest.mkdir(parents=True)
        for name in ("controller.pt", "spec.yaml", "provenance.json", "eval.json"):
            shutil.copy(src / name, dest / name)
        return dest

    old = place(source / "superseded" / "multigait-b339dfd", results / "multigait")
    old_s2 = place(source / "sweeps" / "quiet-zb" / "multigait-sharp-hs10-s2", results / "sweeps" / "a" / "old-s2")
    ship_run.link(old, results / "seeds" / "multigait" / "seed-1")
    ship_run.link(old_s2, results / "seeds" / "multigait" / "seed-2")
    new_s1 = place(source / "sweeps" / "quiet-ze" / "multigait-hdelay-s1", results / "sweeps" / "b" / "new-s1")
    new_s2 = place(source / "sweeps" / "quiet-ze" / "multigait-hdelay-s2", results / "sweeps" / "b" / "new-s2")
    old_bytes = (old / "controller.pt").read_bytes()

    ship_run.ship(new_s1, "multigait", main=True, force=False, results=results)
    moved = results / "superseded" / "multigait-b339dfd"  # the old one's provenance commit
    assert (moved / "controller.pt").read_bytes() == old_bytes
    old_seeds = results / "seeds" / "multigait-b339dfd"
    assert (old_seeds / "seed-1").resolve() == moved.resolve()
    assert (old_seeds / "seed-2").resolve() == old_s2.resolve()
    assert (results / "multigait" / "controller.pt").read_bytes() == (new_s1 / "controller.pt").read_bytes()
    seed_1 = results / "seeds" / "multigait" / "seed-1"
    assert (
        os.readlink(seed_1) == os.path.join("..", "..", "multigait")
        and not (results / "seeds/multigait/seed-2").exists()
    )

    ship_run.ship(new_s2, "multigait", main=False, force=False, results=results)  # a seed inside results/: a link
    assert (results / "seeds" / "multigait" / "seed-2").resolve() == new_s2.resolve()
    with pytest.raises(SystemExit, match="seed-2: exists"):
        ship_run.ship(new_s2, "multigait", main=False, force=False, results=results)
    with pytest.raises(SystemExit, match="of the same spec"):  # another seed of the shipped spec needs --force
        ship_run.ship(new_s2, "multigait", main=True, force=False, results=results)
    elsewhere = place(new_s2, tmp_path / "runs" / "x")  # a run outside results/: copied
    (elsewhere / "metrics.jsonl").write_text('{"iteration": 0}\n')
    ship_run.ship(elsewhere, "trot", main=False, force=False, results=results)
    copied = results / "seeds" / "trot" / "seed-2"
    assert not copied.is_symlink() and (copied / "eval.json").read_bytes() == (new_s2 / "eval.json").read_bytes()
    packed = (copied / "metrics.jsonl.gz").read_bytes()  # as `gzip -n`: no name flag, a zero timestamp
    assert gzip.decompress(packed) == b'{"iteration": 0}\n' and packed[3] & 0x08 == 0 and packed[4:8] == bytes(4)
    ship_run.copy_run(copied, tmp_path / "again")  # a run shipped already keeps its packed metrics as they are
    assert (tmp_path / "again" / "metrics.jsonl.gz").read_bytes() == packed
