"""``hgait report`` from a small synthetic set of eval results (CPU, matplotlib Agg)."""

from __future__ import annotations

import copy
import json
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from cli.report import report
from hgait_warp.analysis import metrics as m
from hgait_warp.analysis import velocity_sweep as vs
from hgait_warp.analysis.eval_result import Paper, check_paper, dumps_eval
from hgait_warp.analysis.report import ReportError, controller_labels, load_paper, make_report, validate_eval

PI = math.pi
PHASES = {"trot": [PI, 0, 0, PI], "pace": [PI, 0, PI, 0], "bound": [PI, PI, 0, 0]}
DT = 0.01
PAPER_JSON = Path(__file__).resolve().parents[1] / "results" / "paper.json"


def cpg_contact(phase, steps, period=0.5, duty=0.6):
    t = np.arange(steps) * DT
    x = t[:, None] / period + (np.asarray(phase)[None, :] + PI / 2) / (2 * PI)
    return (x - np.floor(x + 1e-9)) < duty - 1e-9


def synthetic_eval(controller, gaits, transition="jump", kind="hierarchical", error=0.05, seed=0):
    """An eval result built with the metrics from a made-up fixed-command trajectory, as
    ``hgait eval`` would (3 envs per paper command)."""
    rng = np.random.default_rng(seed)
    steps, per = 300, 3
    cmds = np.repeat(m.PAPER_COMMANDS, per)
    n = cmds.size
    names = list(gaits)
    code = np.array([0 if len(names) == 1 else (0 if c <= 0.5 else 1 if c <= 1.0 else 2) for c in cmds])
    contact = np.stack([cpg_contact(gaits[names[k]] if gaits else PHASES["trot"], steps) for k in code], axis=1)
    alive = np.ones((steps, n), bool)
    alive[200:, -1] = False  # one env at 1.5 m/s falls
    traj = {
        "command": np.tile(cmds, (steps, 1)),
        "velocity": cmds + error * (1 + cmds) * rng.standard_normal((steps, n)),
        "power": np.tile(80 + 150 * cmds, (steps, 1)) + rng.normal(0, 5, (steps, n)),
        "period": np.full((steps, n), np.nan) if kind == "end_to_end" else np.tile(0.6 - 0.25 * cmds, (steps, 1)),
        "gait": np.tile(code, (steps, 1)),
        "contact": contact,
        "alive": alive,
        "dt": DT,
        "mass": 21.0,
        "gravity": 9.81,
    }
    ramp = np.linspace(0.3, 1.5, 400)
    sweep_traj = {
        "command": ramp[:, None],
        "velocity": (ramp + 0.08 * np.sin(np.arange(400) / 7))[:, None],
        "period": np.full((400, 1), np.nan) if kind == "end_to_end" else (0.6 - 0.25 * ramp)[:, None],
        "gait": np.array([0 if len(names) == 1 else (0 if c <= 0.5 else 1 if c <= 1.0 else 2) for c in ramp])[:, None],
        "alive": np.ones((400, 1), bool),
        "dt": DT,
    }
    ev = {
        "controller": controller,
        "spec": controller if transition == "jump" else f"{controller}-smooth",
        "controller_kind": kind,
        "transition": transition,
        "gaits": gaits,
        "per_command": m.summarize_by_command(traj, warmup_steps=50, phase_vectors=gaits or None),
        "speed_power": m.speed_power_pairs(traj, warmup_steps=50),
        "sweep": vs.sweep_trace(sweep_traj, gait_names=names or None),
        "contacts": {
            f"{c} m/s": m.contact_trace(traj, env=i * per, start=50, steps=150)
            for i, c in enumerate(m.PAPER_COMMANDS[:2])
        },
        "provenance": {"spec_hash": "abc123", "device": "test"},
    }
    return json.loads(json.dumps(m.summary_to_jsonable(ev), allow_nan=False))


@pytest.fixture(scope="module")
def evals():
    return [
        synthetic_eval("trot", {"trot": PHASES["trot"]}, seed=1),
        synthetic_eval("pace", {"pace": PHASES["pace"]}, seed=2),
        synthetic_eval("bound", {"bound": PHASES["bound"]}, seed=3),
        synthetic_eval("multigait", PHASES, seed=4),
        synthetic_eval("multigait", PHASES, transition="smooth", seed=5, error=0.03),
        synthetic_eval("baseline", {}, kind="end_to_end", seed=6, error=0.02),
    ]


@pytest.fixture(scope="module")
def paper():
    return load_paper(PAPER_JSON)


def test_paper_json_holds_the_reference_numbers(paper):
    assert paper["commands"] == [0.3, 0.6, 0.9, 1.2, 1.5]
    assert paper["tracking_error"]["trot"] == [0.061, 0.051, 0.131, 0.069, 0.445]
    assert paper["tracking_error"]["baseline"][-1] == 0.022
    assert set(paper["tracking_error"]) == {"trot", "pace", "bound", "multigait", "baseline"}


def test_paper_json_holds_the_reference_energy(paper):
    # hand-copied from the reference's table "Their logged energy, as mean mechanical power ..."
    energy = Paper.model_validate(paper).energy
    assert energy is not None and energy.bin_width == 0.2 and energy.mass == 25.4
    assert energy.bin_centers == [0.3, 0.5, 0.7, 0.9, 1.1, 1.3, 1.5]  # the bins 0.2-0.4 ... 1.4-1.6
    assert set(energy.power) == set(paper["tracking_error"]) and set(energy.cot) == {"multigait", "baseline"}
    assert (energy.power["multigait"][3], energy.cot["multigait"][3]) == (126, 0.60)  # 0.8-1.0 m/s
    assert (energy.power["baseline"][5], energy.cot["baseline"][5]) == (363, 1.19)  # 1.2-1.4 m/s
    assert energy.power["bound"][1] == 112 and energy.power["trot"][6] is None  # "–": no trot at 1.4-1.6
    assert (energy.power["multigait"][6], energy.samples["multigait"]) == (601, [None] * 6 + [26])


def test_paper_cot_implies_a_mean_speed_inside_its_bin(paper):
    # COT = P/(m·g·v̄) with the bin's mean speed v̄: each given COT (rounded to 0.01) puts v̄ in its bin
    energy = paper["energy"]
    mg, half = energy["mass"] * m.GRAVITY, energy["bin_width"] / 2
    for name, cots in energy["cot"].items():
        for c, power, cot in zip(energy["bin_centers"], energy["power"][name], cots):
            fastest, slowest = power / (mg * (cot - 0.005)), power / (mg * (cot + 0.005))
            assert fastest >= c - half and slowest <= c + half, (name, c)


@pytest.mark.parametrize(
    "edit, where",
    [
        (lambda e: e["power"]["trot"].pop(), "energy.power.trot: must have one value per bin (7), got 6"),
        (lambda e: e["power"]["pace"].__setitem__(1, "63 W"), "energy.power.pace[1]: Input should be a valid number"),
        (lambda e: e["power"]["bound"].__setitem__(0, -82), "energy.power.bound[0]: Input should be greater than"),
        (lambda e: e["cot"].__setitem__("walk", [1.0] * 7), "energy.cot.walk: has no power row"),
        (lambda e: e["cot"].__setitem__("trot", [1.0] * 7), "energy.cot.trot[6]: given for a bin without power"),
        (lambda e: e["bin_centers"].__setitem__(2, 0.6), "energy.bin_centers[2]: bins of width 0.2 must increase"),
        (lambda e: e.pop("power"), "energy.power: Field required"),
    ],
)
def test_malformed_paper_energy_names_the_field(paper, edit, where):
    bad = copy.deepcopy(paper)
    edit(bad["energy"])
    with pytest.raises(ReportError) as info:
        check_paper(bad, "paper.json")
    assert str(info.value).startswith(f"paper.json: {where}")


def test_energy_summary_sets_our_bins_beside_the_papers(evals, paper, tmp_path):
    picked = [evals[0], evals[3], evals[5]]  # trot, multigait (jump), baseline
    written = make_report(picked, tmp_path, paper)
    assert tmp_path / "energy.png" in written
    md = (tmp_path / "summary.md").read_text()
    section = md[md.index("## Energy by measured speed") :]

    def row(label, bin_):
        table = section[section.index(f"### {label}\n") :]
        return next(line for line in table.splitlines() if line.startswith(f"| {bin_} |"))

    def ours(ev, lo):  # the envs whose mean speed lies in [lo, lo + 0.2), by hand
        pts = [p for p in ev["speed_power"] if lo - 1e-9 <= p["speed"] < lo + 0.2 - 1e-9]
        return len(pts), np.mean([p["power"] for p in pts]), np.mean([p["cot"] for p in pts])

    n, w, cot = ours(evals[3], 0.2)
    assert (
        n == 3 and row("multigait", "0.2–0.4") == f"| 0.2–0.4 | 3 | {w:.0f} | 111 | {w / 111:.2f} | {cot:.2f} | 1.49 |"
    )
    n, w, cot = ours(evals[3], 1.4)
    assert row("multigait", "1.4–1.6") == f"| 1.4–1.6 | {n} | {w:.0f} | 601 (n=26) | {w / 601:.2f} | {cot:.2f} | 1.68 |"
    n, w, cot = ours(evals[5], 1.2)
    assert row("baseline", "1.2–1.4") == f"| 1.2–1.4 | {n} | {w:.0f} | 363 | {w / 363:.2f} | {cot:.2f} | 1.19 |"
    n, w, cot = ours(evals[0], 1.4)  # the paper has no trot there, nor any trot COT
    assert row("trot", "1.4–1.6") == f"| 1.4–1.6 | {n} | {w:.0f} | — | — | {cot:.2f} | — |"
    assert "| speed bin (m/s) | envs | ours (W) | paper trot (W) | ours / paper | COT ours | COT paper |" in section
    assert "0.0–0.2" not in section  # a bin empty on both sides is left out

    make_report(picked[:1], tmp_path / "bare", None)  # without the paper: our columns only
    bare = (tmp_path / "bare" / "summary.md").read_text()
    assert "| speed bin (m/s) | envs | ours (W) | COT ours |" in bare and "paper trot" not in bare


def test_report_writes_every_figure_and_the_summary(evals, paper, tmp_path):
    written = make_report(evals, tmp_path / "out", paper)
    names = {p.name for p in written}
    expected = {"tracking_error.png", "energy.png", "cpg_period.png", "sweep.png", "summary.md"}
    expected |= {
        f"contacts_{n}.png" for n in ("trot", "pace", "bound", "multigait_jump", "multigait_smooth", "baseline")
    }
    assert names == expected
    for p in written:
        assert p.is_file() and p.stat().st_size > 1000, p
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    md = (tmp_path / "out" / "summary.md").read_text()
    for number in ("0.061", "0.445", "0.811", "0.121", "0.211", "0.022"):  # the paper's
        assert number in md
    for heading in ("## trot", "## pace", "## bound", "## multigait (jump)", "## multigait (smooth)", "## baseline"):
        assert heading in md
    assert "smooth vs jump" in md
    assert "| controller | jump (m/s) | smooth (m/s) | smooth − jump (m/s) |" in md
    pair = next(line for line in md.splitlines() if line.startswith("| multigait | ") and line.count("|") == 5)
    jump, smooth = (
        next(e for e in evals if e.get("transition") == t and e["controller"] == "multigait")
        for t in ("jump", "smooth")
    )
    assert f"{jump['sweep']['tracking_error']:.3f}" in pair and f"{smooth['sweep']['tracking_error']:.3f}" in pair
    assert "✓" in md and "✗" not in md  # synthetic gaits match their specs
    assert "abc123" in md


def test_summary_reports_our_numbers(evals, paper, tmp_path):
    make_report(evals[:1], tmp_path, paper)
    md = (tmp_path / "summary.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| 1.5 |") and "±" in line)
    ours = evals[0]["per_command"][-1]
    assert f"{ours['tracking_error']:.3f} ± {ours['tracking_error_std']:.3f}" in row
    assert "0.445" in row  # the paper's trot at 1.5 m/s beside it
    assert f"{ours['fall_rate']:.2f}" in row and ours["fall_rate"] == pytest.approx(1 / 3)


def test_summary_marks_a_cpg_period_at_an_end_of_its_range(evals, paper, tmp_path):
    # the synthetic trot's period is 0.6 - 0.25 v: 0.225 s at 1.5 m/s, the floor of a 0.225-1.2 s range
    parked = {**evals[0], "evaluation": {"cpg_period_range": [0.225, 1.2], "fixed_period": None}}
    make_report([parked], tmp_path, paper)
    rows = {
        line.split("|")[1].strip(): line for line in (tmp_path / "summary.md").read_text().splitlines() if "±" in line
    }
    assert "0.225 (at clamp)" in rows["1.5"] and "(at clamp)" not in rows["1.2"]
    held = {**parked, "evaluation": {**parked["evaluation"], "fixed_period": 0.225}}  # asked for, not parked
    make_report([held], tmp_path / "held", paper)
    assert "(at clamp)" not in (tmp_path / "held" / "summary.md").read_text()


def test_report_without_optional_parts_or_paper(evals, tmp_path):
    bare = {
        "controller": "trot",
        "per_command": [{"command": 0.3, "tracking_error": 0.1}, {"command": 0.6, "tracking_error": None}],
    }
    written = make_report([bare], tmp_path, None)
    assert {p.name for p in written} == {"tracking_error.png", "summary.md"}


def _close(a, b, rel):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], rel) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_close(x, y, rel) for x, y in zip(a, b))
    if isinstance(a, float) and not isinstance(b, bool):
        return b == pytest.approx(a, rel=rel, abs=0.0)
    return a == b and type(a) is type(b)


def _as_float32_values(x):
    if isinstance(x, dict):
        return {k: _as_float32_values(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_as_float32_values(v) for v in x]
    return float(np.float32(x)) if isinstance(x, float) else x


def test_eval_json_text_keeps_every_value_to_float32_precision_in_fewer_bytes():
    # a shipped eval.json (traces, contacts, per-env points) with its floats as an evaluation holds them (float32
    # values as Python floats: 0.30000001192092896), and a hand-made one with the edge cases
    shipped = json.loads((Path(__file__).resolve().parents[1] / "results" / "bound" / "eval.json").read_text())
    shipped = _as_float32_values(shipped)
    edge = {"a": [-0.06, 1e-05, -2.5e-07, 3, None, True, False], "b": [[0, 1], [1, 0]], "c": ["trot", 0.5], "d": []}
    edge["e"] = [{"v": 0.3, "w": "x"}, {}]
    assert dumps_eval(edge) == (
        '{\n "a": [-0.06, 1e-05, -2.5e-07, 3, null, true, false],\n "b": [\n  [0, 1],\n  [1, 0]\n ],\n'
        ' "c": ["trot", 0.5],\n "d": [],\n "e": [\n  {"v": 0.3, "w": "x"},\n  {}\n ]\n}\n'
    )
    assert json.loads(dumps_eval({"x": 0.1234567890123, "n": 12345678901})) == {"x": 0.1234568, "n": 12345678901}
    text = dumps_eval(shipped)
    assert _close(shipped, json.loads(text), rel=5e-7)  # half a unit in the 7th digit; float32's eps is 1.2e-7
    assert len(text) < 0.55 * len(json.dumps(shipped, indent=1))  # about half: the digits were most of it


def test_labels_are_unique():
    evs = [
        {"controller": "a", "transition": "jump"},
        {"controller": "a", "transition": "smooth"},
        {"controller": "b"},
        {"controller": "b"},
    ]
    assert controller_labels(evs) == ["a (jump)", "a (smooth)", "b #1", "b #2"]


def test_invalid_eval_is_a_report_error():
    with pytest.raises(ReportError, match="per_command"):
        validate_eval({"controller": "trot"})
    with pytest.raises(ReportError, match="tracking_error"):
        validate_eval({"controller": "trot", "per_command": [{"command": 0.3}]})
    with pytest.raises(ReportError, match="T×4"):
        validate_eval(
            {
                "controller": "t",
                "per_command": [{"command": 0.3, "tracking_error": 0}],
                "contacts": {"x": {"dt": 0.01, "contact": [[1, 0]]}},
            }
        )


# ---------------------------------------------------------------------------------- CLI

app = typer.Typer()
app.command()(report)
runner = CliRunner()


def test_cli_missing_file_exits_2(tmp_path):
    result = runner.invoke(app, [str(tmp_path / "nope.json"), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2
    assert "no such file" in result.output and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_cli_invalid_inputs_exit_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert runner.invoke(app, [str(bad)]).exit_code == 2
    bad.write_text(json.dumps({"controller": "x"}))
    assert runner.invoke(app, [str(bad)]).exit_code == 2
    (tmp_path / "empty").mkdir()
    assert runner.invoke(app, [str(tmp_path / "empty")]).exit_code == 2
    assert runner.invoke(app, []).exit_code == 2
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"controller": "trot", "per_command": [{"command": 0.3, "tracking_error": 0.1}]}))
    assert runner.invoke(app, [str(good), "--paper", str(tmp_path / "missing.json")]).exit_code == 2


def test_cli_a_binary_file_given_as_an_eval_is_named_as_such(tmp_path):
    pt = tmp_path / "controller.pt"
    pt.write_bytes(b"PK\x03\x04\xe1\x00\xff")  # a controller.pt passed where an eval.json belongs
    result = runner.invoke(app, [str(pt), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "not an eval result" in result.output and "codec" not in result.output


def test_cli_names_the_bad_field_of_a_paper_file(paper, tmp_path):
    bad = copy.deepcopy(paper)
    bad["energy"]["power"]["trot"].pop()
    (tmp_path / "paper.json").write_text(json.dumps(bad))
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"controller": "trot", "per_command": [{"command": 0.3, "tracking_error": 0.1}]}))
    result = runner.invoke(app, [str(good), "--paper", str(tmp_path / "paper.json"), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "paper.json: energy.power.trot: must have one value per bin (7), got 6" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


def test_cli_writes_the_report_from_folders(evals, tmp_path):
    for ev in evals[:3]:
        run = tmp_path / "runs" / ev["controller"]
        run.mkdir(parents=True)
        (run / "eval.json").write_text(json.dumps(ev))
    out = tmp_path / "report"
    args = [
        str(tmp_path / "runs" / "trot"),
        str(tmp_path / "runs" / "pace"),
        str(tmp_path / "runs" / "bound"),
        "--out",
        str(out),
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    printed = result.output.strip().splitlines()
    assert str(out / "summary.md") in printed and str(out / "tracking_error.png") in printed
    assert "0.811" in (out / "summary.md").read_text()  # default paper.json found


def test_a_folder_of_linked_seed_folders_gives_every_seed(tmp_path):
    # results/seeds/GAIT/seed-N link to the folders the seeds were trained in
    from hgait_warp.analysis.report import load_eval_file

    for seed in (1, 2):
        run = tmp_path / "sweeps" / f"trot-s{seed}"
        run.mkdir(parents=True)
        ev = synthetic_eval("trot", {"trot": PHASES["trot"]}, seed=seed)
        ev["seed"] = seed
        (run / "eval.json").write_text(json.dumps(ev))
        (tmp_path / "seeds").mkdir(exist_ok=True)
        (tmp_path / "seeds" / f"seed-{seed}").symlink_to(run, target_is_directory=True)
    assert [ev["seed"] for ev in load_eval_file(tmp_path / "seeds")] == [1, 2]


def test_two_folders_of_seeds_of_one_spec_stay_two_groups(paper, tmp_path):
    # two recipes of one spec (the same controller name), seeds 1-2 each: two spreads, each named by its folder
    from hgait_warp.analysis.report import load_eval_file

    for recipe, error in (("recipe-a", 0.01), ("recipe-b", 0.09)):
        for seed in (1, 2):
            run = tmp_path / recipe / f"seed-{seed}"
            run.mkdir(parents=True)
            ev = synthetic_eval("multigait", PHASES, seed=seed, error=error)
            ev["seed"] = seed
            (run / "eval.json").write_text(json.dumps(ev))
    evals = [ev for recipe in ("recipe-a", "recipe-b") for ev in load_eval_file(tmp_path / recipe)]
    make_report(evals, tmp_path / "report", paper)
    text = (tmp_path / "report" / "summary.md").read_text()
    for recipe in ("recipe-a", "recipe-b"):
        assert f"## multigait over 2 seeds (1, 2) in `{tmp_path / recipe}`" in text
    assert "over 4 seeds" not in text


def test_a_controller_over_seeds_is_summarised_as_median_and_range(paper, tmp_path):
    # three seeds of one multigait, whose 0.3 m/s errors are set by hand: 0.02, 0.06, 0.04 (the paper: 0.054)
    evals = []
    # and their 0.3 m/s footfall errors 0.01, 0.30, 0.05 (the bar: <= 0.05), periods 0.8, 0.9, 1.0 s
    for seed, e03, fid in ((1, 0.02, 0.01), (2, 0.06, 0.30), (3, 0.04, 0.05)):
        ev = synthetic_eval("multigait", PHASES, seed=seed)
        ev["seed"] = seed
        for row in ev["per_command"]:
            if row["command"] == 0.3:
                row["tracking_error"], row["power"] = e03, 100.0 * seed
                row["fidelity_error_max"], row["period"] = fid, 0.7 + 0.1 * seed
            else:
                row["tracking_error"] = 0.001  # better than the paper everywhere else
        evals.append(ev)
    evals.append(synthetic_eval("trot", {"trot": PHASES["trot"]}, seed=9))  # alone: no spread
    make_report(evals, tmp_path, paper)
    text = (tmp_path / "summary.md").read_text()
    assert "## multigait over 3 seeds (1, 2, 3)" in text and "trot over" not in text
    row = next(line for line in text.splitlines() if line.startswith("| 0.3 | 0.040 [0.020–0.060]"))
    cells = row.rstrip(" |").split(" | ")
    assert cells[2:8] == ["0.054", "2/3", "200.0 [100.0–300.0]", "0.90 [0.80–1.00]", "0.05 [0.01–0.30]", "2/3"]
    assert "Seeds better than the paper at every command: 2/3 (seeds 1, 3)." in text


@pytest.fixture
def figures(evals, paper, tmp_path, monkeypatch):
    """Every figure make_report draws, by file name (the Figure objects, before they are saved)."""
    from hgait_warp.analysis import report_figures as rp

    drawn = {}
    save = rp._save

    def keep(fig, path):
        drawn[Path(path).name] = fig
        return save(fig, path)

    monkeypatch.setattr(rp, "_save", keep)
    make_report(evals, tmp_path, paper)
    return drawn


def test_tracking_legend_names_each_controller_once_beside_the_axes(figures, evals):
    fig = figures["tracking_error.png"]
    ax = fig.axes[0]
    legend = ax.get_legend()
    texts = [t.get_text() for t in legend.get_texts()]
    labels = controller_labels(evals)
    assert texts == [*labels, "ours (± std over envs)", "paper"]  # not one entry per line drawn
    fig.canvas.draw()
    box, axes_box = legend.get_window_extent(), ax.get_window_extent()
    assert box.x0 >= axes_box.x1  # outside the plot area: it hides no data


def test_cpg_period_stride_rings_are_drawn_over_the_period_line(figures):
    ax = figures["cpg_period.png"].axes[0]
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata())]
    period = [ln for ln in lines if ln.get_linestyle() == "-"]
    rings = [ln for ln in lines if ln.get_linestyle() == "None"]
    assert period and len(rings) == len(period)
    for ring, line in zip(rings, period):
        assert ring.get_markerfacecolor() == "none" and ring.get_markersize() > line.get_markersize()
        assert ring.get_zorder() > line.get_zorder()


def test_energy_title_is_a_title_and_the_note_a_footnote(figures):
    fig = figures["energy.png"]
    assert fig._suptitle.get_text().startswith("Energy by measured speed")
    notes = [t for t in fig.texts if t is not fig._suptitle]
    assert len(notes) == 1 and "Empty bins" in notes[0].get_text() and notes[0].get_position()[1] < 0.1


def test_energy_figure_draws_the_papers_bins_beside_ours(figures, evals, paper):
    ax_p, ax_c = figures["energy.png"].axes[:2]
    colors = dict(zip(controller_labels(evals), ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]))
    energy = paper["energy"]
    for ax, table in ((ax_p, "power"), (ax_c, "cot")):
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        drawn = sorted(label.removeprefix("paper ") for label in lines if label.startswith("paper "))
        assert drawn == sorted(energy[table])  # power for all five; COT only where the paper gives it
        for name in drawn:
            line, mine = lines[f"paper {name}"], lines[name if name != "multigait" else "multigait (jump)"]
            assert line.get_linestyle() == "--" and line.get_markerfacecolor() == "none"
            assert line.get_color() == mine.get_color() == colors[mine.get_label()]  # the controller's colour
            assert list(line.get_xdata()) == energy["bin_centers"]
            np.testing.assert_array_equal(line.get_ydata(), [np.nan if v is None else v for v in energy[table][name]])
    assert any(t.get_text() == "n=26" for t in ax_p.texts)  # the paper's thin 1.4-1.6 m/s multigait bin


def test_the_packaged_paper_numbers_are_results_paper_json():
    # the package ships its own copy (a non-editable install has no results/); the two must not drift
    assert load_paper() == load_paper(PAPER_JSON)
    assert resources.files("hgait_warp.analysis").joinpath("paper.json").read_bytes() == PAPER_JSON.read_bytes()
