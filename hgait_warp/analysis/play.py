"""``hgait play``: a trained controller driving one Laikago in plain MuJoCo (``mujoco_loop.py``),
watched in MuJoCo's viewer with the command velocity on the keyboard, or headless as a sim-to-sim
check against the run's MuJoCo Warp evaluation (``eval.json``).

The controller is the exported one (``controller.pt``: its ``initial_state`` / ``step`` hold the
normalisers, both policies and the CPG) acting on ``robot_obs`` of the C engine's state, one
control step per ``step`` call, deterministically (the policies' means).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from gaitspec import GaitSpec
from hgait_warp.analysis import metrics
from hgait_warp.analysis.velocity_sweep import sweep_profile, sweep_tracking_error
from hgait_warp.sim.mujoco_loop import MujocoLaikago

KEY_STEP = 0.1  # m/s per key press
# GLFW key codes (what mujoco.viewer's key_callback receives)
KEY_UP, KEY_DOWN, KEY_EQUAL, KEY_MINUS, KEY_KP_ADD, KEY_KP_SUBTRACT = 265, 264, 61, 45, 334, 333
FASTER_KEYS = (KEY_UP, KEY_EQUAL, KEY_KP_ADD)
SLOWER_KEYS = (KEY_DOWN, KEY_MINUS, KEY_KP_SUBTRACT)


# --------------------------------------------------------------------------- command profiles
def steps_profile(values: Sequence[float], hold: float) -> Callable[[float], float]:
    """Each value held ``hold`` s in turn, then around again."""
    values = [float(v) for v in values]
    return lambda t: values[int(t // hold) % len(values)]


class CommandControl:
    """The command velocity: a scripted profile until a key is pressed, then the keyboard's value.
    ``key`` is mujoco.viewer's ``key_callback``."""

    def __init__(self, profile: Callable[[float], float], lo: float, hi: float, step: float = KEY_STEP):
        self.profile, self.lo, self.hi, self.step = profile, float(lo), float(hi), float(step)
        self.manual: float | None = None
        self._last = float(np.clip(profile(0.0), lo, hi))

    def at(self, t: float) -> float:
        self._last = self.manual if self.manual is not None else float(np.clip(self.profile(t), self.lo, self.hi))
        return self._last

    def key(self, keycode: int) -> None:
        if keycode in FASTER_KEYS or keycode in SLOWER_KEYS:
            delta = self.step if keycode in FASTER_KEYS else -self.step
            base = self._last if self.manual is None else self.manual
            self.manual = round(float(np.clip(base + delta, self.lo, self.hi)), 6)


def load(path: str | Path) -> tuple[object, GaitSpec, Path]:
    """The controller to play, its spec and its file: a run folder or ``controller.pt`` (TorchScript),
    or a ``.onnx`` file (run by onnxruntime, its spec from its metadata)."""
    from hgait_warp.analysis import evaluate

    path = Path(path)
    if path.suffix == ".onnx":
        if not path.is_file():
            raise evaluate.ControllerNotFound(f"{path}: no such controller")
        from hgait_warp.training.onnx_export import OnnxController

        try:
            controller = OnnxController(path)
            return controller, controller.spec(), path
        except Exception as exc:  # noqa: BLE001 - onnxruntime's own errors for a foreign or broken file
            raise evaluate.ControllerNotFound(f"{path}: not an hgait ONNX controller ({type(exc).__name__})") from None
    path = evaluate.resolve_controller(path)
    controller, spec = evaluate.load(path, "cpu")
    return controller, spec, path


# --------------------------------------------------------------------------- the player
@dataclass
class Pushes:
    """A kick of ``velocity`` m/s to the trunk every ``every`` s (from ``every`` on), sideways (world y),
    alternating left and right: the unit of ``hgait eval --push`` and of the spec's pushes."""

    velocity: float = 0.0
    every: float = 2.0

    def at(self, step: int, dt: float) -> np.ndarray | None:
        if self.velocity <= 0:
            return None
        k = max(1, round(self.every / dt))
        if step == 0 or step % k:
            return None
        sign = 1.0 if (step // k) % 2 else -1.0
        return np.array([0.0, sign * self.velocity, 0.0])


@dataclass
class StepRecord:
    t: float
    command: float
    velocity: float  # forward (world x) trunk velocity, m/s
    velocity_yz: float
    power: float  # sum |tau . qd| averaged over the control step, W
    joint_power: np.ndarray  # the same per joint, W
    joint_positive_power: np.ndarray  # its positive part per joint (tau . qd > 0), W; the rest is absorbed
    joint_damping_power: np.ndarray  # what the PD's damping term dissipates per joint, kd qd^2, W
    period: float  # CPG period, s (NaN end-to-end)
    gait: int  # gait code (-1 end-to-end)
    contact: np.ndarray  # (4,) bool
    fell: bool
    targets: np.ndarray  # (nj,) the joint targets the controller gave for this step, rad
    foot_height: np.ndarray  # (4,) foot centres' height at the step's end, m
    joint_velocity: np.ndarray  # (nj,) at the step's end, rad/s
    substep_contact: np.ndarray | None = None  # (decimation, 4) after each physics step (Player.substep_contacts)


@dataclass
class Player:
    """The controller on one MuJoCo Laikago: ``step(command)`` runs one control step."""

    controller: torch.nn.Module
    spec: GaitSpec
    friction: float | None = None
    mass_scale: float = 1.0
    pushes: Pushes = field(default_factory=Pushes)
    substep_contacts: bool = False  # also record the foot contacts of every physics step (footfalls at 2.5 ms)

    def __post_init__(self):
        self.robot = MujocoLaikago(self.spec, friction=self.friction, mass_scale=self.mass_scale)
        self.hierarchical = self.spec.controller == "hierarchical"
        self.reset(float(self.spec.command.velocity[0]))

    @property
    def model(self):
        return self.robot.model

    @property
    def data(self):
        return self.robot.data

    def reset(self, command: float) -> None:
        self.robot.reset()
        self.n = 0
        with torch.inference_mode():
            self.state = self.controller.initial_state(torch.tensor([command], dtype=torch.float32))

    def step(self, command: float) -> StepRecord:
        dt = self.robot.control_dt
        kick = self.pushes.at(self.n, dt)
        if kick is not None:
            self.robot.kick(kick)
        obs = torch.from_numpy(self.robot.observe()).unsqueeze(0)
        cmd = torch.tensor([command], dtype=torch.float32)
        with torch.inference_mode():
            targets, self.state = self.controller.step(obs, cmd, self.state)
        joint_targets = targets[0].double().numpy()
        height = self.spec.costs.contact_height
        result = self.robot.step(joint_targets, substep_contact_height=height if self.substep_contacts else None)
        self.n += 1
        qvel = self.robot.data.qvel
        return StepRecord(
            t=self.n * dt,
            command=command,
            velocity=float(qvel[0]),
            velocity_yz=float(abs(qvel[1]) + abs(qvel[2])),
            power=result.energy / dt,
            joint_power=result.joint_energy / dt,
            joint_positive_power=result.joint_positive_energy / dt,
            joint_damping_power=result.joint_damping_energy / dt,
            period=float(2 * math.pi / self.state["freq"][0]) if self.hierarchical else math.nan,
            gait=int(self.state["gait"][0]) if self.hierarchical else -1,
            contact=self.robot.foot_contact(height),
            fell=result.fell,
            targets=joint_targets,
            foot_height=self.robot.foot_heights(),
            joint_velocity=self.robot.joint_velocity,
            substep_contact=result.substep_contact,
        )

    def gait_name(self, code: int) -> str:
        names = self.spec.gait_names
        return names[code] if 0 <= code < len(names) else "—"


def status_fields(player: Player, rec: StepRecord, speed: float) -> list[tuple[str, str]]:
    """(label, value) of the status: time, measured (smoothed) speed, command, gait and CPG period."""
    fields = [("t", f"{rec.t:6.1f} s"), ("v", f"{speed:5.2f} m/s"), ("v*", f"{rec.command:4.2f} m/s")]
    if player.hierarchical:
        fields += [("gait", player.gait_name(rec.gait)), ("T", f"{rec.period:.3f} s")]
    return fields


def status_line(fields: list[tuple[str, str]]) -> str:
    """The status on one line (the terminal's)."""
    return " · ".join(f"{label} {value}" for label, value in fields)


def overlay(fields: list[tuple[str, str]]) -> tuple[str, str]:
    """The viewer's two text columns (labels, values), with the keys under them."""
    labels = [label for label, _ in fields] + ["up/down, +/-"]  # MuJoCo's overlay font is ASCII
    values = [value.strip() for _, value in fields] + ["command ± 0.1 m/s"]
    return "\n".join(labels), "\n".join(values)


# --------------------------------------------------------------------------- headless: sim-to-sim
def rollout(player: Player, command: Callable[[float], float] | float, seconds: float) -> dict:
    """``seconds`` of one robot from the standing pose; stops recording at a fall. A trajectory of
    ``metrics`` (arrays (T, 1), contacts (T, 1, 4)) with its ``alive`` False from the fall on."""
    profile = command if callable(command) else (lambda t, c=float(command): c)
    steps = int(round(seconds / player.robot.control_dt))
    player.reset(profile(0.0))
    rec = {k: np.full((steps, 1), np.nan) for k in ("command", "velocity", "velocity_yz", "power", "period")}
    rec["gait"] = np.full((steps, 1), -1, dtype=int)
    rec["contact"] = np.zeros((steps, 1, 4), dtype=bool)
    rec["alive"] = np.zeros((steps, 1), dtype=bool)
    if player.substep_contacts:
        rec["substep_contact"] = np.zeros((steps, 1, player.robot.decimation, 4), dtype=bool)
    for i in range(steps):
        r = player.step(profile(i * player.robot.control_dt))
        for k in ("command", "velocity", "velocity_yz", "power", "period", "gait"):
            rec[k][i, 0] = getattr(r, k)
        rec["contact"][i, 0] = r.contact
        if player.substep_contacts:
            rec["substep_contact"][i, 0] = r.substep_contact
        if r.fell:
            rec["command"][i:, 0] = r.command  # the fallen robot keeps its command (grouping)
            break
        rec["alive"][i, 0] = True
    return {**rec, "dt": player.robot.control_dt, "mass": player.robot.mass, "gravity": metrics.GRAVITY}


def physics_rate(traj: dict) -> dict:
    """A rollout's trajectory at the physics rate: its per-control-step arrays held over their
    ``decimation`` physics steps and its contacts those of each physics step (``substep_contact``),
    so that the footfall measure resolves a phase to one physics step instead of one control step."""
    sub = np.asarray(traj["substep_contact"], bool)  # (T, N, decimation, 4)
    steps, n, decimation, legs = sub.shape
    out = {
        k: np.repeat(v, decimation, axis=0)
        for k, v in traj.items()
        if isinstance(v, np.ndarray) and k not in ("contact", "substep_contact")
    }
    out["contact"] = sub.transpose(0, 2, 1, 3).reshape(steps * decimation, n, legs)
    return {**out, "dt": traj["dt"] / decimation, "mass": traj["mass"], "gravity": traj["gravity"]}


def _stack(trajs: list[dict]) -> dict:
    out = {k: np.concatenate([t[k] for t in trajs], axis=1) for k in trajs[0] if isinstance(trajs[0][k], np.ndarray)}
    return {**out, **{k: trajs[0][k] for k in ("dt", "mass", "gravity")}}


COMPARED = ("tracking_error", "speed", "power", "period", "fall_rate", "gait")


def sim_to_sim(
    player: Player, commands: Sequence[float], seconds: float, warmup: float = 2.0, sweep_seconds: float = 0.0
) -> dict:
    """Per command (and through the 0.3 → 1.5 m/s sweep when ``sweep_seconds``) what the robot did in
    the C engine, with the eval's windowing: the first ``warmup`` s left out of every per-command mean
    (the sweep, as the eval's, counts every step)."""
    spec = player.spec
    result: dict = {"per_command": []}
    if commands:
        traj = _stack([rollout(player, c, seconds) for c in commands])
        warmup_steps = int(round(warmup / player.robot.control_dt))
        result["per_command"] = metrics.summarize_spec_by_command(traj, warmup_steps, spec)
    if sweep_seconds > 0:
        sweep = rollout(player, sweep_profile(sweep_seconds), sweep_seconds)
        result["sweep"] = {
            "tracking_error": sweep_tracking_error(sweep["command"], sweep["velocity"], sweep["alive"]),
            "falls": int(metrics.fell(sweep["alive"]).sum()),
        }
    return metrics.summary_to_jsonable(result)


def compare(mujoco_result: dict, warp_eval: dict | None) -> list[dict]:
    """Rows of command → {mujoco: ..., warp: ..., difference: ...} for the COMPARED measures; ``warp``
    is None where the eval has no such command."""
    warp_rows = {round(r["command"], 6): r for r in (warp_eval or {}).get("per_command", [])}
    rows = []
    for r in mujoco_result["per_command"]:
        w = warp_rows.get(round(r["command"], 6))
        mine = {k: r.get(k) for k in COMPARED}
        theirs = None if w is None else {k: w.get(k) for k in COMPARED}
        diff = None
        if theirs is not None:
            diff = {
                k: mine[k] - theirs[k]
                for k in COMPARED
                if isinstance(mine[k], (int, float)) and isinstance(theirs[k], (int, float))
            }
        rows.append({"command": r["command"], "mujoco": mine, "warp": theirs, "difference": diff})
    return rows


# --------------------------------------------------------------------------- the viewer
class Smoothed:
    """Exponential moving average over about ``seconds`` (the status line's speed)."""

    def __init__(self, seconds: float, dt: float):
        self.alpha = min(1.0, dt / seconds)
        self.value: float | None = None

    def __call__(self, x: float) -> float:
        self.value = x if self.value is None else self.value + self.alpha * (x - self.value)
        return self.value


def run_viewer(
    player: Player,
    control: CommandControl,
    *,
    launch=None,
    realtime: bool = True,
    seconds: float | None = None,
    on_status: Callable[[str], None] | None = None,
) -> int:
    """Play in a passive MuJoCo viewer until its window closes (or ``seconds`` of sim time). The
    keyboard (``control.key``) changes the command; a fall resets the robot. ``launch`` defaults to
    ``mujoco.viewer.launch_passive`` (tests pass a stand-in). Returns the control steps run."""
    real = launch is None
    if real:
        import mujoco.viewer

        launch = mujoco.viewer.launch_passive
    dt = player.robot.control_dt
    speed = Smoothed(0.5, dt)
    player.reset(control.at(0.0))
    t, steps = 0.0, 0
    with launch(player.model, player.data, key_callback=control.key) as viewer:
        while viewer.is_running() and (seconds is None or t < seconds):
            start = time.perf_counter()
            with viewer.lock():
                rec = player.step(control.at(t))
                if rec.fell:
                    player.reset(control.at(t))
            t, steps = t + dt, steps + 1
            fields = status_fields(player, rec, speed(rec.velocity))
            line = status_line(fields)
            if hasattr(viewer, "set_texts"):  # mujoco >= 3.3
                viewer.set_texts((None, None, *overlay(fields)))
            if on_status is not None and steps % max(1, round(0.2 / dt)) == 0:
                on_status(line)
            viewer.sync()
            if realtime:
                time.sleep(max(0.0, dt - (time.perf_counter() - start)))
    if real:
        time.sleep(0.5)  # the viewer's thread tears its GL context down; exiting under it can crash
    return steps
