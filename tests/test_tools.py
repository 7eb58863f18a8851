"""The diagnostics under tools/ keep working: tools/train_high_level.py trains a high level over a
frozen low level and reports the period it picks per command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from gaitspec.io import load_spec

ROOT = Path(__file__).resolve().parents[1]


def test_train_high_level_over_a_frozen_low_level(tmp_path):
    from hgait_warp.env import GaitEnv
    from hgait_warp.export import export_controller
    from hgait_warp.runner import Runner

    spec = load_spec(ROOT / "specs" / "pace.yaml")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 2, "rollout_steps": 10})})
    controller = export_controller(Runner(spec, GaitEnv(spec, 2, "cpu")), tmp_path / "controller.pt")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "train_high_level.py"), str(controller), "--iterations", "1",
         "--envs", "2", "--set", "policy.high.noise_hold=4", "--set", "ppo_high.epochs=1"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    line = json.loads(proc.stdout.strip().splitlines()[-1])
    assert line["iteration"] == 1
    assert set(line["period_at"]) == {"0.3", "0.6", "0.9", "1.2", "1.5"}
    lo, hi = spec.cpg.period
    assert all(0 < p < 2 * hi for p in line["period_at"].values())
