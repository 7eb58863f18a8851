"""Sample efficiency of hgait's learner against rsl_rl's: the same spec, envs, budget and seeds, trained
with hgait's Runner and with rsl_rl's OnPolicyRunner through ``hgait_warp.training.rsl_rl_env.GaitVecEnv`` (set to
the spec's PPO settings by ``rsl_rl_train_cfg``, the same cost curriculum). Reports the training reward
and tracking error (5-iteration means at 25 / 50 / 75 / 100 % of the budget), median [min–max] over seeds.

    python tools/compare_rsl_rl.py specs/baseline.yaml --num-envs 128 --iterations 120 --seeds 1,2,3 \\
        --learner rsl_rl --learner hgait --learner 'scalar-std=hgait policy.low.std_type=scalar' \\
        --out compare.jsonl

A hierarchical spec needs ``--period T``: both learners then train its low level alone with every world's CPG
period held at T s (rsl_rl through the adapter's fixed period, hgait's Runner with ``fixed_period``).

``--learner``: ``rsl_rl``, ``hgait``, or ``NAME=hgait FIELD=VALUE ...`` (hgait with ``--set``-style spec
overrides, to try one learner change at a time). Runs go one after another (seed-major, so an early
stop leaves every learner with the same seeds); each appends one JSON line to ``--out`` as it ends, and
runs already there are skipped, so an interrupted comparison resumes. ``--report`` prints the table of
an existing file without training. ``--details`` also records, per iteration, what tells the two learners
apart beyond the reward (the row's ``details``): the learning rate after the update, the mean action std,
the mean KL over the update's minibatches (the adaptive schedule's input), the value and surrogate losses,
and the mean of each cost term.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

from cli.side_by_side import SweepFileError, parse_seeds
from gaitspec.io import load_spec
from gaitspec.overrides import OverrideError, apply_overrides
from hgait_warp.analysis.bench import versions
from hgait_warp.analysis.seeds import Spread
from hgait_warp.provenance import device_name, git_commit
from hgait_warp.sim.warp_log import configure

QUARTERS = (0.25, 0.5, 0.75, 1.0)
WINDOW = 5  # iterations averaged at each quarter


def parse_learner(text: str) -> tuple[str, str, list[str]]:
    """(name, kind, overrides) of a --learner argument."""
    name, sep, rest = text.partition("=")
    if not sep:
        rest, name = text, text
    kind, *overrides = rest.split()
    if kind not in ("hgait", "rsl_rl") or (kind == "rsl_rl" and overrides):
        raise ValueError(f"--learner {text}: expected rsl_rl, hgait or NAME=hgait FIELD=VALUE ...")
    return name.strip(), kind, overrides


DETAILS = ("lr", "std", "kl", "value", "surrogate", "terms")  # what --details records per iteration


def train_hgait(
    spec, num_envs: int, iterations: int, device: str = "cpu", period: float | None = None
) -> dict[str, list]:
    """Per-iteration series: reward, tracking and the DETAILS."""
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.runner import Runner

    torch.manual_seed(spec.seed)  # as hgait train does
    # graphs on a GPU, as hgait train
    runner = Runner(
        spec, GaitEnv(spec, num_envs, device, preload=Runner.WARP_MODULES), cuda_graph=True, fixed_period=period
    )
    out: dict[str, list] = {key: [] for key in ("reward", "tracking", *DETAILS)}
    for _ in range(iterations):
        stats = runner.step()
        out["reward"].append(stats.reward)
        out["tracking"].append(stats.tracking_error)
        for key in DETAILS[:-1]:
            out[key].append(stats.low[key])
        out["terms"].append(stats.terms)
    return out


def train_rsl_rl(
    spec, num_envs: int, iterations: int, device: str = "cpu", period: float | None = None
) -> dict[str, list]:
    """Per-iteration series: reward, tracking and the DETAILS."""
    from rsl_rl.runners import OnPolicyRunner

    from hgait_warp.gait.costs import TERM_NAMES
    from hgait_warp.training.rsl_rl_env import GaitVecEnv, attach_curriculum, rsl_rl_train_cfg

    class Logged(GaitVecEnv):
        """Sums the per-step mean reward, tracking error and cost terms on the device, as hgait's runner
        logs them."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.sums = torch.zeros(2 + len(TERM_NAMES), device=device)

        def step(self, actions):
            out = super().step(actions)
            track = out[3]["log"]["/hgait/tracking_error"]
            self.sums += torch.cat([torch.stack([out[1].mean(), track]), self.env.torch.terms.mean(0)])
            return out

    torch.manual_seed(spec.seed)
    env = Logged(spec, num_envs, device, period=period)
    runner = OnPolicyRunner(env, rsl_rl_train_cfg(spec), log_dir=None, device=device)
    attach_curriculum(runner, env)
    out: dict[str, list] = {key: [] for key in ("reward", "tracking", *DETAILS)}
    # rsl_rl returns no KL: read the mean of each minibatch's, as its adaptive schedule takes it
    actor, kls = runner.alg.actor, []
    kl_divergence = actor.get_kl_divergence

    def logged_kl(*args, **kwargs):
        kl = kl_divergence(*args, **kwargs)
        kls.append(kl.mean())
        return kl

    actor.get_kl_divergence = logged_kl

    def record(_runner, _it, losses, stats):
        reward, tracking, *terms = (env.sums / spec.train.rollout_steps).tolist()
        out["reward"].append(reward)
        out["tracking"].append(tracking)
        out["lr"].append(stats["Optimizer/learning_rate"])
        out["std"].append(stats["Model/mean_policy_std"])
        out["kl"].append(float(torch.stack(kls).mean()) if kls else float("nan"))
        out["value"].append(losses["value"])
        out["surrogate"].append(losses["surrogate"])
        out["terms"].append(dict(zip(TERM_NAMES, terms)))
        env.sums.zero_()
        kls.clear()

    runner.iteration_callbacks.append(record)
    runner.learn(iterations)
    return out


def quarter_means(values: list[float]) -> list[float]:
    """The mean of the WINDOW iterations ending at each quarter of the budget."""
    n = len(values)
    ends = [max(round(q * n), 1) for q in QUARTERS]
    return [statistics.fmean(values[max(e - WINDOW, 0) : e]) for e in ends]


def summarise(runs: list[dict]) -> dict[str, dict[str, list[tuple[float, float, float]]]]:
    """learner -> metric -> per quarter (median, min, max) over its seeds."""
    out: dict[str, dict] = {}
    for name in dict.fromkeys(r["learner"] for r in runs):
        mine = [r for r in runs if r["learner"] == name]
        out[name] = {"seeds": [r["seed"] for r in mine]}
        for metric in ("reward", "tracking"):
            per_run = [quarter_means(r[metric]) for r in mine]
            spreads = [Spread.of(col) for col in zip(*per_run)]
            out[name][metric] = [(s.median, s.min, s.max) for s in spreads]
    return out


def table(runs: list[dict]) -> str:
    head = "| learner | seeds | " + " | ".join(f"reward {int(q * 100)} %" for q in QUARTERS) + " | "
    head += " | ".join(f"tracking {int(q * 100)} %" for q in QUARTERS) + " |"
    lines = [head, "|" + "---|" * (2 + 2 * len(QUARTERS))]
    for name, s in summarise(runs).items():
        cells = [f"{m:.3f} [{lo:.3f}, {hi:.3f}]" for m, lo, hi in s["reward"] + s["tracking"]]
        lines.append(f"| {name} | {','.join(map(str, s['seeds']))} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def read_runs(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def main() -> int:
    configure()  # Warp's greeting and module loads off stdout, which carries the JSON
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("spec")
    parser.add_argument("--num-envs", type=int, default=128)
    parser.add_argument("--iterations", type=int, default=120)
    parser.add_argument("--seeds", default="1,2,3", help="e.g. 1,2,3 or 1-5 (as hgait sweep --seeds)")
    parser.add_argument("--learner", action="append", help="rsl_rl, hgait or NAME=hgait FIELD=VALUE ...")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a spec override for every learner (as hgait train --set)",
    )
    parser.add_argument("--period", type=float, default=None, help="a hierarchical spec's fixed CPG period, s")
    parser.add_argument("--out", type=Path, default=Path("compare_rsl_rl.jsonl"))
    parser.add_argument("--device", default="cpu", help="cpu or cuda (hgait with its CUDA graphs there)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--report", action="store_true", help="print the table of --out; train nothing")
    parser.add_argument(
        "--details", action="store_true", help="also record lr, std, KL, losses and cost terms per iteration"
    )
    args = parser.parse_args()
    if args.report:
        print(table(read_runs(args.out)))
        return 0
    try:
        learners = [parse_learner(text) for text in (args.learner or ["rsl_rl", "hgait"])]
        seeds = parse_seeds(args.seeds)
        base = apply_overrides(load_spec(args.spec), args.set)
        specs = {name: apply_overrides(base, overrides) for name, _, overrides in learners}
        hierarchical = base.controller == "hierarchical"
        if hierarchical != (args.period is not None):
            raise ValueError(
                "--period: a hierarchical spec needs one (both learners train its low level under it)"
                if hierarchical
                else "--period: an end_to_end spec has no CPG period"
            )
    except (ValueError, OSError, OverrideError, SweepFileError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    commit = git_commit()  # the code this process runs, read once: a commit made meanwhile is not it
    packages = versions(("torch", "rsl-rl-lib", "mujoco-warp"))  # rows of other versions are other curves
    done = {(r["learner"], r["seed"], r.get("period")) for r in read_runs(args.out)}
    for seed in seeds:
        for name, kind, overrides in learners:
            if (name, seed, args.period) in done:
                continue
            spec = specs[name].model_copy(update={"seed": seed})
            start = time.perf_counter()
            train = train_rsl_rl if kind == "rsl_rl" else train_hgait
            series = train(spec, args.num_envs, args.iterations, args.device, args.period)
            run = {
                "learner": name,
                "kind": kind,
                "overrides": args.set + overrides,
                "seed": seed,
                "spec": args.spec,
                "spec_hash": spec.hash(),
                "period": args.period,
                "num_envs": args.num_envs,
                "iterations": args.iterations,
                "device": device_name(args.device),
                "commit": commit,
                "versions": packages,
                "seconds": round(time.perf_counter() - start, 1),
                "reward": series["reward"],
                "tracking": series["tracking"],
            }
            if args.details:
                run["details"] = {key: series[key] for key in DETAILS}
            with args.out.open("a") as f:
                f.write(json.dumps(run) + "\n")
            q = quarter_means(run["reward"])
            print(
                f"{name} seed {seed}: reward per quarter {' / '.join(f'{v:.3f}' for v in q)} ({run['seconds']:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
    print(table(read_runs(args.out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
