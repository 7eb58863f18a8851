"""GPU-only checks (skipped without CUDA): the captured CUDA graphs (the env step's, the runner's
rollout, the learners' updates) compute what the plain launches and ops compute, and neither a training
rollout nor an update's steps sync with the host."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
SPECS = Path(__file__).resolve().parents[1] / "specs"


@cuda
def test_graph_replay_equals_plain_launches():
    from gaitspec.io import load_spec
    from hgait_warp.sim.env import GaitEnv

    spec = load_spec(SPECS / "multigait.yaml")
    graphed = GaitEnv(spec, 256, device="cuda:0", seed=3)
    plain = GaitEnv(spec, 256, device="cuda:0", seed=3)
    plain.use_graph = False
    gen = torch.Generator(device="cuda:0").manual_seed(0)
    # A short horizon: float atomics in the GPU's contact solver make two runs differ by ~1e-7 in qpos;
    # on an H100 the two agreed to 4e-5 (obs) for 9 steps and parted at the 10th (chaos, not a bug).
    for step in range(8):
        action = torch.randn(256, graphed.num_actions, device="cuda:0", generator=gen) * 0.3
        period = torch.full((256, 1), 0.4, device="cuda:0")
        if step % graphed.cpg_decimation == 0:
            graphed.step_high(period)
            plain.step_high(period)
        graphed.step(action)
        plain.step(action)
    torch.cuda.synchronize()
    assert graphed._graphs, "no CUDA graph was captured"
    for name in ("obs", "reward", "terms", "done", "command"):
        a, b = getattr(graphed.torch, name), getattr(plain.torch, name)
        assert torch.allclose(a.float(), b.float(), atol=1e-3, rtol=1e-3), name


@cuda
def test_a_graph_freed_by_the_collector_does_not_break_a_capture():
    """Learners and runners hold their CUDA graphs in reference cycles, so the cyclic collector frees them
    at some later allocation; inside another capture that broke it ("operation failed due to a previous
    error during capture", seen when a test's env captured its step after a learner test)."""
    import gc

    import warp as wp

    from hgait_warp.cuda_graph import Graphed
    from hgait_warp.sim.device import capture_launches

    class Learner:  # a graph in a reference cycle, as PPO and Runner hold theirs
        def __init__(self):
            self.x = torch.zeros(1, device="cuda:0")
            self.graphed = Graphed("a step", self.step)

        def step(self):
            self.x.add_(1.0)

    learner = Learner()
    for _ in range(3):  # op by op, capture, replay
        learner.graphed()
    del learner
    y = wp.zeros(4, dtype=float, device="cuda:0")
    threshold = gc.get_threshold()
    gc.set_threshold(1, 1, 1)  # without the guard, the collector would run within the capture
    try:
        graph = capture_launches("cuda:0", lambda: y.fill_(2.0))
    finally:
        gc.set_threshold(*threshold)
    wp.capture_launch(graph)
    assert y.numpy().tolist() == [2.0] * 4


@pytest.fixture
def deterministic_physics(monkeypatch):
    """Worlds without contacts and joint limits: no constraint rows, whose order (float atomics) varies
    from run to run on the GPU and parts two runs within ~10 steps (see the test above), which would say
    nothing about the graph."""
    import mujoco

    from hgait_warp.sim import robot

    build = robot.laikago_model

    def without_constraints(spec, **solver_options):
        mjm = build(spec, **solver_options)
        mjm.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_LIMIT
        return mjm

    monkeypatch.setattr(robot, "laikago_model", without_constraints)


@cuda
@pytest.mark.parametrize(
    "spec_name, random_period, draw",
    [
        ("multigait", 0.0, "uniform"),
        ("multigait", 0.5, "uniform"),
        ("multigait", 0.5, "command"),
        ("multigait-robust", 0.0, "uniform"),
    ],
    ids=["policy-periods", "random-periods", "command-periods", "randomized"],
)
def test_rollout_graph_equals_the_rollout_op_by_op(deterministic_physics, spec_name, random_period, draw):
    """Two runners of one seed, one replaying the rollout graph: the same storages, logged sums and
    generator states (the graph draws the noise the eager ops draw), and each replay draws anew; also
    with half the worlds on drawn CPG periods (train.random_period, a new draw every CPG window; uniform or
    following the command), and under domain randomisation (resets, pushes, latency, observation noise)."""
    from gaitspec.io import load_spec
    from gaitspec.learning import RandomPeriod
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.runner import Runner

    spec = load_spec(SPECS / f"{spec_name}.yaml")
    drawing = RandomPeriod(fraction=random_period, hold=spec.timing.cpg_dt, draw=draw)
    train = spec.train.model_copy(update={"num_envs": 256, "rollout_steps": 10, "random_period": drawing})
    spec = spec.model_copy(update={"train": train})
    torch.manual_seed(spec.seed)  # the initial policies, as hgait train seeds them
    graphed = Runner(spec, GaitEnv(spec, 256, device="cuda:0"), cuda_graph=True)
    torch.manual_seed(spec.seed)
    eager = Runner(spec, GaitEnv(spec, 256, device="cuda:0"), cuda_graph=False)
    assert int(graphed.env.world.d.nefc.numpy().max()) == 0
    fields = ("obs", "actions", "log_probs", "values", "rewards", "dones", "valid", "advantages", "returns")
    previous = None
    for rollout in range(3):  # eager warm-up, capture + replay, replay
        sums = []
        for runner in (graphed, eager):
            runner.env.reset()
            sums.append(runner.rollout())
        torch.cuda.synchronize()
        assert (graphed._rollout_graph.graph is not None) == (rollout > 0)
        for a, b in zip(graphed.learners(), eager.learners()):
            assert torch.equal(a.generator.get_state(), b.generator.get_state()), rollout
            for name in fields:
                x, y = getattr(a.storage, name).float(), getattr(b.storage, name).float()
                assert torch.allclose(x, y, atol=1e-5, rtol=1e-5), (rollout, name, float((x - y).abs().max()))
        for key in sums[0]:
            assert torch.allclose(sums[0][key], sums[1][key], atol=1e-4, rtol=1e-5), (rollout, key)
        actions = graphed.low.storage.actions.clone()
        if previous is not None:
            assert not torch.allclose(actions, previous), "a replay reused the previous rollout's noise"
        previous = actions
        for runner in (graphed, eager):
            for learner in runner.learners():
                learner.storage.clear()


@cuda
@pytest.mark.parametrize("moving_floor", [False, True], ids=["spec", "moving-std-floor"])
def test_training_with_graphs_equals_training_op_by_op(deterministic_physics, moving_floor):
    """Whole iterations (rollout and both updates) with and without the graphs: the same parameters,
    learning rates, generator states and logged numbers; with the CPG policy's std floor moving at every
    iteration (policy.high.initial_min_std), which the replays must read from its device tensor."""
    from gaitspec.io import load_spec
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.runner import Runner

    spec = load_spec(SPECS / "multigait.yaml")
    train = {"num_envs": 256, "rollout_steps": 10} | ({"iterations": 4} if moving_floor else {})
    spec = spec.model_copy(update={"train": spec.train.model_copy(update=train)})
    if moving_floor:  # 0.2 -> 0.05 over a budget of 4 iterations
        high = spec.policy.high.model_copy(update={"initial_min_std": 0.2, "min_std": 0.05})
        spec = spec.model_copy(update={"policy": spec.policy.model_copy(update={"high": high})})
    runners = []
    for cuda_graph in (True, False):
        torch.manual_seed(spec.seed)
        runners.append(Runner(spec, GaitEnv(spec, 256, device="cuda:0"), cuda_graph=cuda_graph))
    graphed, eager = runners
    for iteration in range(4):  # op by op, capture + replay, replay, replay
        stats = [runner.step() for runner in runners]
        assert (graphed.low._optimise_graph.graph is not None) == (iteration > 0)
        for a, b in zip(graphed.learners(), eager.learners()):
            assert torch.equal(a.generator.get_state(), b.generator.get_state()), iteration
            for x, y in zip(a._update_state(), b._update_state()):
                assert torch.allclose(x, y, atol=1e-5, rtol=1e-5), (iteration, float((x - y).abs().max()))
        for level in ("low", "high"):
            for key, value in getattr(stats[1], level).items():
                assert getattr(stats[0], level)[key] == pytest.approx(value, rel=1e-4, abs=1e-6), (
                    iteration,
                    level,
                    key,
                )
        assert stats[0].reward == pytest.approx(stats[1].reward, rel=1e-5)
        if moving_floor:
            floor = 0.2 - 0.15 * iteration / 4
            assert graphed.high.actor_critic.std_floor.item() == pytest.approx(floor)
            assert stats[0].high["std"] >= floor - 1e-6


@cuda
def test_overlapped_updates_equal_the_updates_one_after_the_other(deterministic_physics):
    """The CPG policy's update on a side stream beside the low level's (the default with the graphs) changes no
    number: the same parameters, Adam states, generator states and logged numbers, bit for bit, and the side
    stream's work is done before the next rollout reads the CPG policy."""
    from gaitspec.io import load_spec
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.runner import Runner

    spec = load_spec(SPECS / "multigait.yaml")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 256, "rollout_steps": 10})})
    runners = []
    for overlap in (True, False):
        torch.manual_seed(spec.seed)
        runners.append(Runner(spec, GaitEnv(spec, 256, device="cuda:0"), overlap_updates=overlap))
    overlapped, serial = runners
    assert overlapped._side_stream is not None and serial._side_stream is None
    for iteration in range(4):  # op by op, capture + replay, replay, replay
        stats = [runner.step() for runner in runners]
        for a, b in zip(overlapped.learners(), serial.learners()):
            assert torch.equal(a.generator.get_state(), b.generator.get_state()), iteration
            for x, y in zip(a._update_state(), b._update_state()):
                assert torch.equal(x, y), (iteration, float((x - y).abs().max()))
        assert stats[0].high == stats[1].high and stats[0].low == stats[1].low, iteration
        assert stats[0].reward == stats[1].reward, iteration


@cuda
def test_tf32_reaches_the_captured_kernels_and_the_graphs_still_equal_the_ops(deterministic_physics):
    """train.matmul_precision: high (issue 21's TF32 lever): the graphed run and the op-by-op run under TF32 agree as
    under float32, and they differ from the float32 run: the setting reached the kernels the graphs captured."""
    from gaitspec.io import load_spec
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.runner import Runner

    spec = load_spec(SPECS / "multigait.yaml")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 256, "rollout_steps": 10})})
    params = {}
    for level, cuda_graph in (("high", True), ("high", False), ("highest", True)):
        run_spec = spec.model_copy(update={"train": spec.train.model_copy(update={"matmul_precision": level})})
        torch.manual_seed(spec.seed)
        runner = Runner(run_spec, GaitEnv(run_spec, 256, device="cuda:0"), cuda_graph=cuda_graph)
        for _ in range(3):  # op by op, capture + replay, replay
            runner.step()
        assert torch.get_float32_matmul_precision() == "highest"
        params[level, cuda_graph] = [p.detach().clone() for p in runner.low.actor_critic.parameters()]
    for x, y in zip(params["high", True], params["high", False]):
        assert torch.allclose(x, y, atol=1e-5, rtol=1e-5), float((x - y).abs().max())
    assert any(not torch.equal(x, y) for x, y in zip(params["high", True], params["highest", True]))


# The learner options of rsl_rl's kind (tests/test_learner_options.py), all on.
RSL_LIKE = {
    "net": {"std_type": "scalar", "init": "torch"},
    "ppo": {"normalizer_update": "update", "grad_clip": "per_network", "shuffle": "once", "advantage_norm": "rollout"},
}


def _bandit_learner(cuda_graph: bool, options: dict | None = None):
    from gaitspec.learning import PolicyNet, Ppo
    from hgait_warp.ppo import PPO

    torch.manual_seed(0)
    options = options or {"net": {}, "ppo": {}}
    net = PolicyNet(hidden=[32, 32], init_std=1.0, min_std=0.05, **options["net"])
    cfg = Ppo(schedule="adaptive", desired_kl=0.002, **options["ppo"])  # small: the learning rate moves every update
    return PPO.from_spec(net, None, cfg, 512, 16, 6, 3, "cuda:0", seed=0, cuda_graph=cuda_graph)


def _bandit_rollout(ppo, gen: torch.Generator, poison: bool = False) -> None:
    """obs ~ U(-1, 1)^6, reward = -|a - obs[:3]|^2, every step ends its episode."""
    n, dev = ppo.storage.num_envs, "cuda:0"
    ones, zeros = torch.ones(n, device=dev), torch.zeros(n, device=dev)
    for _ in range(ppo.storage.num_steps):
        obs = torch.rand(n, 6, generator=gen, device=dev) * 2 - 1
        actions = ppo.act(obs)
        ppo.process_env_step(-((actions - obs[:, :3]) ** 2).sum(-1), ones, zeros, ones)
    ppo.compute_returns(obs)
    if poison:  # a NaN past the storage's checks: the one minibatch per epoch holding it is skipped
        ppo.storage.returns[0, 0] = float("nan")


@cuda
@pytest.mark.parametrize("options", [None, RSL_LIKE], ids=["default", "rsl-like"])
def test_update_graph_equals_the_update_op_by_op(options):
    """One learner replays its update as a CUDA graph: the same parameters, Adam state, learning rate
    (adaptive, on the device) and statistics as op by op, the NaN guard's skips included."""
    learners = [_bandit_learner(True, options), _bandit_learner(False, options)]
    gens = [torch.Generator(device="cuda:0").manual_seed(1) for _ in learners]
    for update in range(4):  # op by op, capture + replay, replay (with a poisoned sample), replay
        stats = []
        for ppo, gen in zip(learners, gens):
            _bandit_rollout(ppo, gen, poison=update == 2)
            stats.append(ppo.update())
        graphed, eager = learners
        assert (graphed._optimise_graph.graph is not None) == (update > 0)
        for x, y in zip(graphed._update_state(), eager._update_state()):
            assert torch.allclose(x, y, atol=1e-6, rtol=1e-5), (update, float((x - y).abs().max()))
        assert torch.equal(graphed.generator.get_state(), eager.generator.get_state())
        assert stats[0]["lr"] == pytest.approx(stats[1]["lr"], rel=1e-6)
        assert stats[0]["skipped_steps"] == stats[1]["skipped_steps"] == (graphed.cfg.epochs if update == 2 else 0)
        for key in ("loss", "surrogate", "value", "kl", "grad_norm"):
            assert torch.allclose(stats[0][key], stats[1][key], rtol=1e-5, atol=1e-7), (update, key)
    assert stats[0]["lr"] != graphed.cfg.learning_rate  # the schedule did move it


@cuda
@pytest.mark.parametrize("options", [None, RSL_LIKE], ids=["default", "rsl-like"])
@pytest.mark.parametrize("cuda_graph", [False, True], ids=["op-by-op", "graph"])
def test_update_steps_never_sync_with_the_host(cuda_graph, options):
    ppo = _bandit_learner(cuda_graph, options)
    gen = torch.Generator(device="cuda:0").manual_seed(1)
    for _ in range(2):  # warm up; capture at the second update
        _bandit_rollout(ppo, gen)
        ppo.update()
    _bandit_rollout(ppo, gen)
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        ppo._optimise_graph() if cuda_graph else ppo._optimise()
    finally:
        torch.cuda.set_sync_debug_mode("default")


@cuda
@pytest.mark.parametrize("cuda_graph", [False, True], ids=["op-by-op", "rollout-graph"])
def test_rollout_never_syncs_with_the_host(cuda_graph):
    from gaitspec.io import load_spec
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.runner import Runner

    spec = load_spec(SPECS / "multigait.yaml")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 512, "rollout_steps": 20})})
    runner = Runner(spec, GaitEnv(spec, 512, device="cuda:0"), cuda_graph=cuda_graph)
    for _ in range(2):  # compile, warm the allocator, capture the rollout graph (at the second rollout)
        runner.step()
    assert (runner._rollout_graph.graph is not None) == cuda_graph
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        runner.rollout()
    finally:
        torch.cuda.set_sync_debug_mode("default")


@cuda
def test_resume_of_a_cuda_run(tmp_path):
    """A checkpoint written on the GPU loads back on the GPU (a generator state must stay on the CPU)."""
    from gaitspec.io import load_spec
    from hgait_warp.sim.env import GaitEnv
    from hgait_warp.training.runner import Runner

    spec = load_spec(SPECS / "multigait.yaml")
    spec = spec.model_copy(update={"train": spec.train.model_copy(update={"num_envs": 256, "rollout_steps": 10})})
    first = Runner(spec, GaitEnv(spec, 256, device="cuda:0"))
    first.step()
    first.save(tmp_path / "latest.pt")
    second = Runner(spec, GaitEnv(spec, 256, device="cuda:0"))
    second.load(tmp_path / "latest.pt")
    assert second.iteration == first.iteration
    for a, b in zip(first.low.actor_critic.parameters(), second.low.actor_critic.parameters()):
        assert torch.equal(a, b)
