"""Eval metrics on hand-made trajectories with known answers (CPU, NumPy only)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hgait_warp.analysis import footfalls as ff
from hgait_warp.analysis import metrics as m
from hgait_warp.analysis import velocity_sweep as vs

PI = math.pi
TROT = [PI, 0.0, 0.0, PI]
PACE = [PI, 0.0, PI, 0.0]
BOUND = [PI, PI, 0.0, 0.0]
WALK = [0.0, PI, 1.5 * PI, 0.5 * PI]
DT = 0.01


def cpg_contact(phase, steps=1000, dt=DT, period=0.5, duty=0.6, shift=0.0):
    """Contacts as the CPG schedules them: leg i is in stance for the first ``duty`` of each cycle
    of θ_i = B·t + C_i, measured from θ = −π/2 (where sin θ starts rising), so its touchdowns lag
    FR's by (C_FR − C_i)/(2π) cycles. (steps, 4) bool."""
    t = np.arange(steps) * dt + shift
    x = t[:, None] / period + (np.asarray(phase)[None, :] + PI / 2) / (2 * PI)
    frac = x - np.floor(x + 1e-9)
    return frac < duty - 1e-9


def make_traj(commands, steps=400, envs_per_command=2, **over):
    cmds = np.repeat(np.asarray(commands, float), envs_per_command)
    n = cmds.size
    traj = {
        "command": np.tile(cmds, (steps, 1)),
        "velocity": np.tile(cmds, (steps, 1)),
        "power": np.full((steps, n), 100.0),
        "period": np.full((steps, n), 0.5),
        "gait": np.zeros((steps, n), int),
        "contact": np.repeat(cpg_contact(TROT, steps)[:, None, :], n, axis=1),
        "alive": np.ones((steps, n), bool),
        "dt": DT,
        "mass": 20.0,
        "gravity": 9.81,
    }
    traj.update(over)
    return traj


# ---------------------------------------------------------------------------------- tracking


def test_tracking_error_of_a_sine_is_its_mean_absolute_value():
    steps = 400  # 4 whole periods of the sine below
    t = np.arange(steps)
    traj = make_traj([0.3, 0.9], steps=steps, envs_per_command=1)
    wobble = 0.05 * np.sin(2 * PI * t / 100)
    traj["velocity"] = traj["command"] + wobble[:, None]
    # over whole periods the mean of |sin| sampled at 100 points per period, computed by hand
    expected = np.abs(0.05 * np.sin(2 * PI * np.arange(100) / 100)).mean()
    err = m.tracking_error(traj)
    np.testing.assert_allclose(err, [expected, expected], rtol=1e-12)
    assert expected == pytest.approx(0.05 * 2 / PI, rel=1e-3)  # the continuous mean 2A/π


def test_tracking_error_with_constant_offset_warmup_and_fall():
    traj = make_traj([0.6], steps=100, envs_per_command=3)
    traj["velocity"] = traj["command"] - 0.1
    traj["velocity"][:20] = 5.0  # the warm-up is ignored
    traj["alive"][50:, 1] = False
    traj["velocity"][50:, 1] = -3.0  # after the fall: ignored
    traj["alive"][:, 2] = False  # fell at once: no valid step
    err = m.tracking_error(traj, warmup_steps=20)
    np.testing.assert_allclose(err[:2], [0.1, 0.1], atol=1e-12)
    assert math.isnan(err[2])


def test_sweep_tracking_error():
    cmd = np.linspace(0.3, 1.5, 200)
    vel = cmd + np.where(np.arange(200) % 2 == 0, 0.2, -0.2)
    assert vs.sweep_tracking_error(cmd, vel) == pytest.approx(0.2)
    alive = np.arange(200) < 100
    vel2 = vel.copy()
    vel2[100:] = 0
    assert vs.sweep_tracking_error(cmd, vel2, alive) == pytest.approx(0.2)


# ---------------------------------------------------------------------------------- power, COT


def test_power_and_cost_of_transport():
    traj = make_traj([0.5, 1.0], steps=100, envs_per_command=2)
    tau, qdot = 10.0, 4.0  # Σ|τ·q̇| over 8 joints, constant
    traj["power"] = np.full(traj["alive"].shape, 8 * abs(tau * qdot))  # 320 W
    np.testing.assert_allclose(m.mean_power(traj), 320.0)
    cot = m.cost_of_transport(m.mean_power(traj), m.mean_speed(traj), traj["mass"], traj["gravity"])
    np.testing.assert_allclose(cot, 320.0 / (20.0 * 9.81 * np.array([0.5, 0.5, 1.0, 1.0])))
    assert math.isnan(m.cost_of_transport(100.0, 0.0, 20.0))
    summary = m.summarize_by_command(traj)
    assert [s["command"] for s in summary] == [0.5, 1.0]
    assert summary[0]["power"] == pytest.approx(320.0)
    assert summary[0]["cot"] == pytest.approx(320.0 / (20.0 * 9.81 * 0.5))
    assert summary[1]["cot"] == pytest.approx(320.0 / (20.0 * 9.81 * 1.0))
    pairs = m.speed_power_pairs(traj)
    assert len(pairs) == 4 and pairs[0] == pytest.approx(
        {"command": 0.5, "speed": 0.5, "power": 320.0, "cot": 320.0 / (20 * 9.81 * 0.5)}
    )


def test_fall_rate():
    alive = np.ones((50, 8), bool)
    alive[10:, 0] = False
    alive[49:, 5] = False
    assert m.fall_rate(alive) == pytest.approx(2 / 8)
    traj = make_traj([0.3, 0.6], steps=50, envs_per_command=4, alive=alive)
    s = m.summarize_by_command(traj, warmup_steps=5)
    assert s[0]["fall_rate"] == pytest.approx(1 / 4)  # env 0 in the 0.3 group
    assert s[1]["fall_rate"] == pytest.approx(1 / 4)  # env 5 in the 0.6 group
    assert len(m.speed_power_pairs(traj)) == 6  # fallen envs left out
    assert len(m.speed_power_pairs(traj, include_fallen=True)) == 8


# ---------------------------------------------------------------------------------- footfalls


def test_expected_footfall_phases():
    np.testing.assert_allclose(ff.expected_footfall_phases(TROT), [0, 0.5, 0.5, 0])
    np.testing.assert_allclose(ff.expected_footfall_phases(PACE), [0, 0.5, 0, 0.5])
    np.testing.assert_allclose(ff.expected_footfall_phases(BOUND), [0, 0, 0.5, 0.5])
    np.testing.assert_allclose(ff.expected_footfall_phases(WALK), [0, 0.5, 0.25, 0.75])


def test_touchdowns():
    c = np.array([[1, 0], [0, 0], [1, 1], [1, 0], [0, 1]], bool)
    tds = ff.touchdowns(c)
    assert tds[0].tolist() == [2] and tds[1].tolist() == [2, 4]


# a 0.5 s cycle (50 steps) as in the issue; walk's quarter-cycle offsets need a multiple of 4 steps
@pytest.mark.parametrize(
    ("name", "phase", "period"), [("trot", TROT, 0.5), ("pace", PACE, 0.5), ("bound", BOUND, 0.5), ("walk", WALK, 0.4)]
)
@pytest.mark.parametrize("shift", [0.0, 0.137])
def test_synthetic_gait_matches_its_phase_vector(name, phase, period, shift):
    contact = cpg_contact(phase, steps=1000, period=period, duty=0.6, shift=shift)
    foot = ff.footfall_phases(contact, DT)
    expected = ff.expected_footfall_phases(phase)
    assert ff.fidelity_error(foot.phase, expected).max() < 1e-3, (name, foot.phase, expected)
    np.testing.assert_allclose(ff.duty_factor(contact), 0.6, atol=1e-3)
    assert foot.stride_period == pytest.approx(period)
    assert foot.cycles >= 18
    assert np.all(foot.spread < 1e-3)


def test_trot_measured_phases_are_exactly_0_half_half_0():
    foot = ff.footfall_phases(cpg_contact(TROT), DT)
    np.testing.assert_allclose(foot.phase, [0, 0.5, 0.5, 0], atol=1e-3)


def test_wrong_gait_gives_large_fidelity_error():
    pace = cpg_contact(PACE)
    foot = ff.footfall_phases(pace, DT)
    err = ff.fidelity_error(foot.phase, ff.expected_footfall_phases(TROT))
    assert err.max() == pytest.approx(0.5, abs=1e-3)  # RR and RL half a cycle off
    assert err.max() > m.FIDELITY_TARGET


def test_circular_distance_wraps():
    assert ff.circular_distance(0.98, 0.02) == pytest.approx(0.04)
    assert ff.circular_distance(0.0, 0.5) == pytest.approx(0.5)
    assert ff.circular_mean([0.99, 0.01]) == pytest.approx(0.0, abs=1e-9)


def test_noisy_touchdowns_spread_and_debounce():
    rng = np.random.default_rng(0)
    contact = cpg_contact(TROT, steps=2000)
    # one-step sensor flickers: dropped by the debounce, not counted as steps
    flick = contact.copy()
    for t in rng.choice(np.arange(5, 1995), 30, replace=False):
        flick[t, rng.integers(4)] ^= True
    clean = ff.footfall_phases(flick, DT, debounce_steps=2)
    assert ff.fidelity_error(clean.phase, [0, 0.5, 0.5, 0]).max() < 0.02
    assert clean.stride_period == pytest.approx(0.5, abs=0.01)
    assert np.array_equal(ff.debounce_contact(contact, 2), contact)


def test_summary_fidelity_multigait_codes():
    steps, n = 600, 4
    contact = np.zeros((steps, n, 4), bool)
    gait = np.zeros((steps, n), int)
    for env, (code, phase) in enumerate([(0, TROT), (0, TROT), (2, BOUND), (2, BOUND)]):
        contact[:, env] = cpg_contact(phase, steps, shift=0.01 * env)
        gait[:, env] = code
    traj = make_traj([0.3, 1.2], steps=steps, envs_per_command=2, contact=contact, gait=gait)
    gaits = {"trot": TROT, "pace": PACE, "bound": BOUND}
    s = m.summarize_by_command(traj, warmup_steps=50, phase_vectors=gaits)
    assert s[0]["gait"] == "trot" and s[1]["gait"] == "bound"
    np.testing.assert_allclose(s[0]["footfall_phase"], [0, 0.5, 0.5, 0], atol=1e-3)
    np.testing.assert_allclose(s[1]["footfall_phase"], [0, 0, 0.5, 0.5], atol=1e-3)
    assert s[0]["fidelity_error_max"] < 1e-3 and s[1]["fidelity_error_max"] < 1e-3
    np.testing.assert_allclose(s[1]["duty_factor"], 0.6, atol=0.01)
    assert s[0]["stride_period"] == pytest.approx(0.5)
    # a list in code order works the same
    s2 = m.summarize_by_command(traj, warmup_steps=50, phase_vectors=list(gaits.values()), gait_names=list(gaits))
    assert s2[1]["gait"] == "bound" and s2[1]["fidelity_error_max"] < 1e-3
    # end-to-end: no phase vector, no fidelity, period NaN → None in JSON
    traj["period"] = np.full((steps, n), np.nan)
    s3 = m.summarize_by_command(traj)
    assert s3[0]["fidelity_error"] is None and math.isnan(s3[0]["period"])
    js = json.loads(json.dumps(m.summary_to_jsonable(s3), allow_nan=False))
    assert js[0]["period"] is None and js[0]["expected_footfall_phase"] is None
    assert len(js[0]["footfall_phase"]) == 4


# ---------------------------------------------------------------------------------- binning


def test_energy_bins_with_empty_bins():
    speeds = [0.05, 0.15, 0.31, 0.29, 1.45, 1.55, 2.0, -0.3]
    powers = [10, 30, 50, 70, 200, 300, 999, 999]
    b = m.energy_by_speed_bins(speeds, powers)
    assert b["center"].tolist() == list(m.ENERGY_BIN_CENTERS)
    assert b["count"].tolist() == [2, 2, 0, 0, 0, 0, 0, 2]
    assert b["power"][0] == pytest.approx(20) and b["power"][1] == pytest.approx(60)
    assert b["power"][7] == pytest.approx(250)
    assert np.isnan(b["power"][2:7]).all() and np.isnan(b["cot"]).all()
    with_mass = m.energy_by_speed_bins(speeds, powers, mass=20.0)
    assert with_mass["cot"][0] == pytest.approx(20 / (20 * 9.81 * 0.1))
    cots = np.arange(8.0)
    with_cots = m.energy_by_speed_bins(speeds, powers, cots=cots)
    assert with_cots["cot"][1] == pytest.approx(2.5)
    assert np.isnan(with_cots["cot"][3])


def test_jsonable_has_no_nan():
    obj = {
        "a": np.array([1.0, np.nan]),
        "b": np.float32(np.inf),
        "c": (np.int64(3), True),
        "d": ff.Footfall(np.zeros(4), np.zeros(4), 2, math.nan),
    }
    js = m.summary_to_jsonable(obj)
    assert json.loads(json.dumps(js, allow_nan=False)) == {
        "a": [1.0, None],
        "b": None,
        "c": [3, True],
        "d": {"phase": [0.0] * 4, "spread": [0.0] * 4, "cycles": 2, "stride_period": None},
    }
    np.testing.assert_array_equal(m.from_jsonable([1, None]), [1.0, np.nan])


def test_sweep_and_contact_traces_are_jsonable():
    traj = make_traj([0.3], steps=120, envs_per_command=2)
    traj["command"] = np.tile(np.linspace(0.3, 1.5, 120)[:, None], (1, 2))
    traj["velocity"] = traj["command"] + 0.1
    sw = vs.sweep_trace(traj, gait_names=["trot"])
    assert sw["tracking_error"] == pytest.approx(0.1)
    ct = m.contact_trace(traj, env=1, start=10, steps=50)
    assert len(ct["contact"]) == 50 and ct["dt"] == DT
    json.dumps(m.summary_to_jsonable({"sweep": sw, "contacts": {"trot": ct}}), allow_nan=False)


@pytest.mark.parametrize("seconds", [12.0, 2.0, 1.0])
def test_sweep_profile_holds_then_rises_for_any_length(seconds):
    # hgait eval and hgait play share this schedule; a sweep of 2 s or less used to divide by zero
    # (2 s) or ramp downwards (under 2 s) in the eval's own copy
    f = vs.sweep_profile(seconds)
    times = np.linspace(0.0, seconds, 101)
    values = [f(t) for t in times]
    assert values[0] == 0.3 and f(seconds + 1.0) == 1.5
    assert all(b >= a for a, b in zip(values, values[1:]))
    if seconds > 2.0:
        assert f(1.0 + (seconds - 2.0) / 2) == pytest.approx(0.9)  # halfway up the ramp


def test_commands_at_period_limit_are_those_within_the_tolerance_of_either_end():
    rows = [
        {"command": 0.3, "period": 0.68},
        {"command": 0.6, "period": 0.1},  # at the floor
        {"command": 0.9, "period": 0.1049},  # 0.0049 s above it
        {"command": 1.2, "period": 0.1051},  # 0.0051 s above it: choosing
        {"command": 1.5, "period": 1.196},  # 0.004 s below the ceiling
        {"command": 1.8, "period": None},  # end-to-end rows hold no period
        {"command": 2.0, "period": float("nan")},
    ]
    assert m.commands_at_period_limit(rows, (0.1, 1.2)) == [0.6, 0.9, 1.5]
    assert m.commands_at_period_limit(rows, (0.1, 1.2), tol=0.0) == [0.6]


def test_the_sweep_error_from_rest_at_gait_changes_and_between_them():
    # hand-computed: the first second (t = 0, 0.5) errs 0.5; one change at t = 3.0 s, within 0.75 s of it (t = 2.5,
    # 3.0, 3.5) the error is 0.3, elsewhere 0.1; a dead step (alive False) and a missing velocity (None) count nowhere
    time = [0.5 * i for i in range(12)]
    gait = [0] * 6 + [1] * 6
    velocity = [0.5, 0.5, 0.9, 0.9, 0.9, 0.7, 0.7, 0.7, 0.9, None, 0.9, 5.0]
    alive = [True] * 11 + [False]
    sweep = {"time": time, "command": [1.0] * 12, "velocity": velocity, "gait": gait, "alive": alive}
    split = vs.sweep_at_changes(sweep)
    assert split["changes"] == 1 and split["from_rest"] == pytest.approx(0.5)
    assert split["at_changes"] == pytest.approx(0.3) and split["between_changes"] == pytest.approx(0.1)
    one_gait = vs.sweep_at_changes({**sweep, "gait": [0] * 12})
    assert one_gait["changes"] == 0 and math.isnan(one_gait["at_changes"])
    assert one_gait["between_changes"] == pytest.approx((5 * 0.1 + 3 * 0.3) / 8)  # every counted step after 1 s
