"""``delay-rl train arm`` (issue 10 §1): the learner's exact Q trained offline, the measured
delay distribution reproduced in the simulated commands, bad inputs as one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from cli_in_process import run_cli
from scipy.stats import ks_2samp

from delay_rl_ros.analysis import encode_float64, encode_joint_state
from delay_rl_ros.bag import BagWriter
from delay_rl_ros.core.live.checkpoint import load_checkpoint, resume_learner
from delay_rl_ros.core.live.learner_parameters import build_learner, load_learner_parameters
from delay_rl_ros.core.runs.arm import run_arm
from delay_rl_ros.experiments.delays import DelayDistribution, delays_from
from delay_rl_ros.experiments.train import (
    TrainSpec,
    checkpoint_of,
    evaluate,
    goal_steps,
    sim_start_states,
    train,
    train_run,
)

SMALL = {"table_size": 2**14}
KS_LEVEL = 0.01  # reject "same distribution" below this p-value
SAMPLE_BAG = "bags/sample/run"


def _params(**overrides):
    return load_learner_parameters("config/learner_node.yaml", SMALL | overrides)[0]


def _cli(*args: str) -> subprocess.CompletedProcess:
    """``delay-rl train arm *args`` in this process (cli_in_process)."""
    return run_cli("train", "arm", *args)


def _cli_process(*args: str) -> subprocess.CompletedProcess:
    """``delay-rl train arm *args`` through the real entry point, in a new process."""
    return subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "train", "arm", *args],
                          capture_output=True, text=True, timeout=300)


def _simulated_delays(dist: DelayDistribution, n_episodes: int = 20) -> np.ndarray:
    """The per-command delays the jitted arm run drew (``delay_trace``)."""
    learner = build_learner(_params())
    trace = np.full(n_episodes * 60, np.nan)
    run_arm("dSARSA(0.92)", delay_steps=dist.nominal / 0.05, n_episodes=n_episodes,
            q=learner.agent.q, delay_samples=dist.samples, delay_trace=trace, seed=3)
    assert np.isfinite(trace).all()
    return trace


def test_the_resumed_live_learner_has_the_trained_values_and_greedy_actions(tmp_path):
    params = _params()
    spec = TrainSpec(params, delays_from(SAMPLE_BAG), episodes=300, seed=1, eval_episodes=5)
    result, trained = train_run(spec)
    ckpt = tmp_path / "a.ckpt"
    from delay_rl_ros.core.live.checkpoint import save_checkpoint

    save_checkpoint(ckpt, checkpoint_of(trained, spec, result))
    live = build_learner(params)  # as learner_node builds it, then checkpoint:=
    resume_learner(live, ckpt)
    assert live.episode == 300 and np.any(trained.agent.q.weights != 0)
    states = np.vstack([sim_start_states(0, 50),
                        np.random.default_rng(0).uniform(-3, 3, (200, 4))])
    distinct = 0
    for x in states:
        v_off, v_live = trained.agent.q.grid_values(x), live.agent.q.grid_values(x)
        np.testing.assert_array_equal(v_off, v_live)
        if np.sum(v_off == v_off.max()) == 1:
            distinct += 1
            assert live.agent.greedy_action(x) == int(np.argmax(v_off))
    assert distinct > 100  # the comparison ran on trained, untied values


def test_training_is_deterministic_for_a_seed_and_differs_between_seeds():
    params = _params()
    d = delays_from(SAMPLE_BAG)
    a, _ = train_run(TrainSpec(params, d, 260, seed=5, eval_episodes=3))
    b, _ = train_run(TrainSpec(params, d, 260, seed=5, eval_episodes=3))
    c, _ = train_run(TrainSpec(params, d, 260, seed=6, eval_episodes=3))
    np.testing.assert_array_equal(a.returns, b.returns)
    assert not np.array_equal(a.returns, c.returns)


def test_several_runs_keep_the_best_by_greedy_evaluation(tmp_path):
    spec = TrainSpec(_params(), delays_from(SAMPLE_BAG), 250, seed=2, eval_episodes=20)
    outcome = train(spec, runs=2, workers=2, out=tmp_path / "best.ckpt", progress_bar=False)
    assert [r.run for r in outcome.results] == [0, 1] and not outcome.interrupted
    best = max(outcome.results, key=lambda r: r.eval_mean)
    assert outcome.best.run == best.run
    state = load_checkpoint(tmp_path / "best.ckpt")
    assert state["trained_offline"]["run"]["run"] == best.run


def test_the_kept_run_does_not_depend_on_the_finishing_order(tmp_path):
    """Runs finish in any order on a pool or on Ray: the best greedy return is kept, a tie goes
    to the lower run, and the checkpoint file holds that run whatever the order."""
    import json

    from delay_rl_ros.experiments.train import RunResult, _Kept, _Progress

    evals = {0: -60.0, 1: -20.0, 2: -20.0, 3: -45.0}
    for order in ([0, 1, 2, 3], [3, 2, 1, 0], [2, 0, 3, 1]):
        kept = _Kept(tmp_path / "k.ckpt", _Progress(4, enabled=False))
        for run in order:
            kept(RunResult(run, run, 1, 0.0, np.zeros(1), np.full(3, evals[run]), 60),
                 {"run": run})
        assert kept.best.run == 1, order
        with np.load(tmp_path / "k.ckpt", allow_pickle=False) as npz:
            assert json.loads(npz["__meta__"].tobytes())["run"] == 1, order


def test_goal_steps_follow_from_the_eq14_return():
    np.testing.assert_array_equal(goal_steps(np.array([-60.0, 41.0, 100 * 60.0]), 60),
                                  [0, 1, 60])


def test_delay_from_a_bag_is_reproduced_in_the_simulated_commands():
    dist = delays_from(SAMPLE_BAG)
    assert dist.samples.size > 500 and "actuation echoes" in dist.source
    sim = _simulated_delays(dist)
    assert ks_2samp(sim, dist.samples).pvalue > KS_LEVEL
    # and the test can fail: the median alone or a shifted copy are rejected
    assert ks_2samp(sim, np.full(sim.size, dist.nominal)).pvalue < KS_LEVEL
    assert ks_2samp(sim, dist.samples + 0.005).pvalue < KS_LEVEL


def test_delay_from_a_bringup_csv_is_reproduced_in_the_simulated_commands(tmp_path):
    rng = np.random.default_rng(4)
    echo = 0.045 + rng.gamma(2.0, 0.004, 1500)  # skewed, with a tail
    path = tmp_path / "control_delay.csv"
    with open(path, "w") as f:
        f.write("source,wall_time_s,delay_s\n")
        f.writelines(f"learner_estimate,{i * 0.1:.3f},0.2\n" for i in range(50))
        f.writelines(f"sim_echo,{i * 0.01:.3f},{d}\n" for i, d in enumerate(echo))
    dist = delays_from(path)
    assert dist.samples.size == echo.size  # the echoes, not the estimates
    assert ks_2samp(_simulated_delays(dist), echo).pvalue > KS_LEVEL


def test_a_bag_without_echoes_uses_the_learners_estimates(tmp_path):
    with BagWriter(tmp_path / "est") as w:
        js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        est = w.add_topic("/learner/control_delay", "std_msgs/msg/Float64")
        for i in range(30):
            t = 10**9 + i * 50_000_000
            w.write(js, encode_joint_state(t, ("joint1", "joint2"), (0, 0), (0, 0)), t)
            w.write(est, encode_float64(0.040 + 0.001 * (i % 3)), t + 1000)
    dist = delays_from(tmp_path / "est")
    assert "learner estimates" in dist.source and dist.samples.size == 30
    assert dist.percentiles()[0] == pytest.approx(0.041)


def test_delay_from_an_identify_report_uses_its_identified_steps(tmp_path):
    # the shape 'delay-rl identify --json' prints: [stamp, effect or null] per torque step
    rng = np.random.default_rng(5)
    stamps = 100.0 + 0.05 * np.arange(400)
    delays = 0.035 + rng.gamma(2.0, 0.001, stamps.size)
    pairs = [[s, s + d] for s, d in zip(stamps, delays, strict=True)] + [[200.0, None]]
    path = tmp_path / "identify.json"
    path.write_text(json.dumps({"delay_ms_median": 1e3 * float(np.median(delays)),
                                "commands": pairs}))
    dist = delays_from(path)
    assert "identified torque steps" in dist.source and dist.samples.size == 400
    assert ks_2samp(_simulated_delays(dist), delays).pvalue > KS_LEVEL


def _bag_with_states_only(folder):
    with BagWriter(folder) as w:
        js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        w.write(js, encode_joint_state(10**9, ("joint1", "joint2"), (0, 0), (0, 0)), 10**9)
    return folder


@pytest.mark.parametrize("case", ["missing", "empty_csv", "corrupt_csv", "negative",
                                  "nan", "no_echo_bag", "corrupt_bag", "method",
                                  "other_node", "jitter", "delay_and_from", "episodes",
                                  "not_identify_json", "identify_nothing"])
def test_bad_input_is_one_line_naming_it_with_exit_2(tmp_path, case):
    out = tmp_path / "x.ckpt"
    csv_header = "source,wall_time_s,delay_s\n"
    if case == "missing":
        args, named = ["--delay-from", str(tmp_path / "nope.csv")], "nope.csv"
    elif case == "empty_csv":
        (tmp_path / "e.csv").write_text("")
        args, named = ["--delay-from", str(tmp_path / "e.csv")], "e.csv"
    elif case == "corrupt_csv":
        (tmp_path / "c.csv").write_text(csv_header + "sim_echo,1.0,abc\n")
        args, named = ["--delay-from", str(tmp_path / "c.csv")], "c.csv"
    elif case in ("negative", "nan"):
        v = "-0.01" if case == "negative" else "nan"
        (tmp_path / "n.csv").write_text(csv_header + f"sim_echo,1.0,0.04\nsim_echo,1.1,{v}\n")
        args, named = ["--delay-from", str(tmp_path / "n.csv")], "negative or not finite"
    elif case == "no_echo_bag":
        bag = _bag_with_states_only(tmp_path / "bag")
        args, named = ["--delay-from", str(bag)], "neither actuation echoes"
    elif case == "corrupt_bag":
        (tmp_path / "b.mcap").write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 50)
        args, named = ["--delay-from", str(tmp_path / "b.mcap")], "b.mcap"
    elif case == "not_identify_json":
        (tmp_path / "r.json").write_text('{"summary": [1, 2]}')
        args, named = ["--delay-from", str(tmp_path / "r.json")], "not a 'delay-rl identify"
    elif case == "identify_nothing":  # every step unidentified
        (tmp_path / "i.json").write_text('{"commands": [[1.0, null], [1.05, null]]}')
        args, named = ["--delay-from", str(tmp_path / "i.json")], "no delays in it"
    elif case == "method":
        args, named = ["--method", "dSARSA(2)"], "--method"
    elif case == "other_node":
        args, named = ["--params-file", "config/sim_node.yaml"], "sim_node.yaml"
    elif case == "jitter":
        args, named = ["--jitter", "inf"], "--jitter"
    elif case == "delay_and_from":
        args, named = ["--delay", "0.04", "--delay-from", SAMPLE_BAG], "--delay-from"
    else:
        args, named = ["--episodes", "0"], "--episodes"
    if case != "episodes":
        args += ["--episodes", "10"]
    run = _cli_process if case == "missing" else _cli  # one case through the entry point
    r = run(*args, "--table-size", str(2**14), "--out", str(out), "--no-progress")
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_the_cli_prints_the_distribution_and_writes_a_checkpoint_the_node_loads(tmp_path):
    out = tmp_path / "c.ckpt"
    r = _cli("--delay-from", SAMPLE_BAG, "--episodes", "250", "--runs", "2", "--workers", "1",
             "--table-size", str(2**14), "--params-file", "config/learner_node.yaml",
             "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "median 43.15 ms" in r.stdout and "n=634" in r.stdout and "*" in r.stdout
    live = build_learner(_params())
    resume_learner(live, out)  # what learner_node does with checkpoint:=
    assert live.episode == 250


def test_train_and_deploy_with_one_params_file_match_and_another_file_is_refused(tmp_path):
    """REAL_ARM §3: `train arm --params-file config/real_arm.yaml` writes a checkpoint that a
    learner made from the same file loads; one made from the node's defaults (other joint
    names, torque grid, goal, table) refuses it in one line naming the differences."""
    out = tmp_path / "arm.ckpt"
    r = _cli("--params-file", "config/real_arm.yaml", "--delay", "0.04", "--episodes", "20",
             "--eval-episodes", "2", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    arm, _ = load_learner_parameters("config/real_arm.yaml")
    deployed = build_learner(arm | {"train": False})
    resume_learner(deployed, out)
    assert deployed.episode == 20
    state = load_checkpoint(out)
    assert state["trained_for"]["joint_names"] == ["shoulder_joint", "elbow_joint"]
    assert state["trained_for"]["torque_grid"][0] == [-0.6, -0.4]
    defaults, _ = load_learner_parameters("config/learner_node.yaml")
    with pytest.raises(ValueError) as err:
        resume_learner(build_learner(defaults | {"table_size": arm["table_size"]}), out)
    message = str(err.value)
    assert "\n" not in message and "joint_names" in message and "torque_limits" in message
    assert "end_on_goal" in message


def _stop_train_after_two_chunks(tmp_path, sig, *args: str):
    """``train arm`` for 10⁶ episodes, ``sig`` to the parent once its bar shows 500 episodes
    (at least two chunks): the process, its stdout and its stderr log."""
    import time

    out, log = tmp_path / "i.ckpt", tmp_path / "err.log"
    with open(log, "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "delay_rl_ros.cli.main", "train", "arm", "--episodes",
             "1000000", *args, "--table-size", str(2**14), "--out", str(out)],
            stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            end = time.monotonic() + 120
            while "500/" not in log.read_text() and time.monotonic() < end:
                time.sleep(0.2)  # tqdm's bar (on the pool: fed by the workers' chunks)
            proc.send_signal(sig)
            stdout, _ = proc.communicate(timeout=60)
        finally:
            proc.kill()
    return proc, stdout, log, out


def test_ctrl_c_keeps_the_best_checkpoint_so_far(tmp_path):
    import signal

    proc, stdout, log, out = _stop_train_after_two_chunks(tmp_path, signal.SIGINT)
    assert proc.returncode == 130, stdout + log.read_text()[-2000:]
    assert "interrupted" in stdout
    state = load_checkpoint(out)
    assert 500 <= state["episode"] < 1_000_000 and state["trained_offline"]["run"]["interrupted"]


def test_an_absorbing_goal_trains_episodes_that_end_on_reaching_it():
    """``--goal absorbing`` (end_on_goal): the simulated episodes use the same core protocol;
    an episode returns 100 − k when it reaches the goal at step k, else −T."""
    spec = TrainSpec(_params(end_on_goal=True), delays_from(SAMPLE_BAG), 250, seed=2,
                     eval_episodes=10)
    result, learner = train_run(spec)
    assert learner.config.end_on_goal and result.absorbing
    returns = np.concatenate([result.returns, result.eval_returns])
    steps = result.episode_steps
    reached = returns > -steps
    assert np.all(returns[~reached] == -steps)
    assert np.all((returns[reached] <= 100) & (returns[reached] >= 100 - (steps - 1)))
    assert result.eval_goal_fraction == pytest.approx(np.mean(result.eval_returns > -steps))
    # from rest at the goal: absorbing ends after the first step with +100; hold cannot
    # return exactly 100 (100·n − (60 − n) for n >= 1 steps inside)
    at_goal = np.zeros((1, 4))
    assert evaluate(learner, spec.delays, at_goal)[0] == 100.0
    hold_learner = train_run(TrainSpec(_params(), spec.delays, 10, seed=2, eval_episodes=1))[1]
    assert evaluate(hold_learner, spec.delays, at_goal)[0] != 100.0


def test_the_cli_goal_option_sets_end_on_goal(tmp_path):
    out = tmp_path / "a.ckpt"
    r = _cli("--delay", "0.037", "--episodes", "20", "--goal", "absorbing", "--table-size",
             str(2**14), "--eval-episodes", "2", "--out", str(out), "--no-progress", "--json")
    assert r.returncode == 0, r.stderr
    assert _cli("--delay", "0.037", "--goal", "sometimes", "--out",
                str(tmp_path / "b.ckpt")).returncode == 2


def test_sigterm_on_the_local_pool_stops_every_run_and_keeps_the_best(tmp_path):
    """Two runs on the pool: SIGTERM to the parent only (as ``kill PID`` sends it) stops both
    at their next chunk through the workers' stop event, evaluates them, exits 143."""
    import signal

    proc, stdout, log, out = _stop_train_after_two_chunks(
        tmp_path, signal.SIGTERM, "--runs", "2", "--workers", "2", "--eval-episodes", "10")
    assert proc.returncode == 143, stdout + log.read_text()[-2000:]
    assert "interrupted: the runs stopped early" in stdout
    rows = [line.split() for line in stdout.splitlines() if line[:3].strip() in ("0", "1")]
    assert [int(r[0]) for r in rows] == [0, 1], stdout  # both runs evaluated and reported
    state = load_checkpoint(out)
    assert 250 <= state["episode"] < 1_000_000 and state["trained_offline"]["run"]["interrupted"]


def test_a_local_worker_that_dies_is_an_error_not_a_hang():
    """The pool replaces a dead worker but never delivers its run: the backend says so."""
    import os
    import time

    from delay_rl_ros.experiments.backends import BackendError, BackendSpec, open_backend

    t0 = time.monotonic()
    with pytest.raises(BackendError, match="died \\(exit 3\\)"):
        with open_backend(BackendSpec("local", 2)) as pool:
            list(pool.map_unordered(os._exit, [3]))
    assert time.monotonic() - t0 < 30


NO_RAY = """import sys
from delay_rl_ros.cli.main import main
code = main(sys.argv[1:])
ray = sorted(m for m in sys.modules if m.split(".")[0] == "ray")
print(f"ray modules imported: {ray}", file=sys.stderr)
sys.exit(code if not ray else 99)
"""


@pytest.mark.parametrize("command", ["train", "experiment"])
def test_the_local_backend_never_imports_ray(tmp_path, command):
    if command == "train":
        args = ["train", "arm", "--delay", "0.037", "--episodes", "20", "--runs", "2",
                "--workers", "2", "--eval-episodes", "2", "--table-size", str(2**14),
                "--out", str(tmp_path / "a.ckpt"), "--no-progress"]
    else:
        args = ["experiment", "arm", "--figure", "7", "--quick", "--workers", "2",
                "--out", str(tmp_path)]
    r = subprocess.run([sys.executable, "-c", NO_RAY, *args], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout[-1000:] + r.stderr[-2000:]
    assert "ray modules imported: []" in r.stderr
