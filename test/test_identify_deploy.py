"""Learning works in ``delay_source: identify`` (issue 11 §3), over real DDS, with no echo, on
an arm that is not the learner's model (issue 22): the sim's ros2_control profile on the MuJoCo
paper arm with ``core.plants.REAL_ARM``'s physics (payload, damping, friction, rotor, an 8 ms
motor lag) and noisy 12-bit encoders. ``delay-rl identify`` measures the command-path delay (a
drive latency nobody tells the learner, plus what the motor lag adds), ``train arm
--delay-from`` its report trains a policy offline on the nominal model at the identified delays,
and the policy, deployed greedily in a learner that identifies the delay itself, swings the
live arm up into the goal."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64

from delay_rl_ros.core.live.checkpoint import load_checkpoint
from delay_rl_ros.core.live.learner_parameters import load_learner_parameters
from delay_rl_ros.experiments.delays import delays_from
from delay_rl_ros.experiments.train import TrainSpec, train

pytestmark = pytest.mark.dds

DRIVE_LATENCY = 0.035  # s, inside the plant; with transport the control delay is ≈ 0.74 h
REAL_ARM = ["-p", "plant:=mujoco", "-p", "mass_scale:=1.2", "-p", "damping_scale:=1.5",
            "-p", "coulomb_friction:=0.05", "-p", "armature:=0.01", "-p", "motor_lag:=0.008",
            "-p", "position_noise:=0.001", "-p", "velocity_noise:=0.02",
            "-p", "encoder_bits:=12"]
"""``core.plants.REAL_ARM`` and ``REAL_ARM_SENSORS`` as sim_node parameters."""
MOTOR_LAG = 0.008  # [s] identified as delay: the torque reaches the joints about this late
MAX_SPEED = 4.5  # [rad/s] identify's abort: the default 3 is for the paper's arm; the heavier
# arm's excitation reached 3.07 rad/s once (noisy velocities), below the 2π limit of the plant
# the absorbing goal (the paper's reading, docs/RESULTS.md): reaching the region ends the
# episode, so "reached" is a clear live outcome; 20,000 episodes train in ~6 s here
LAYOUT = {"table_size": 2**20, "end_on_goal": True}
EPISODES = 20_000
LIVE_EPISODES = 6
NEVER = -60.0  # the return of an episode that never reaches the goal (60 steps of −1)


def test_a_policy_trained_at_the_identified_delay_reaches_the_goal_live(ros, tmp_path):
    returns, reached, delays, diags = [], [], [], {}
    n = ros.node
    n.create_subscription(Float64, "learner/episode_return", lambda m: returns.append(m.data),
                          100)
    n.create_subscription(Float64, "learner/episode_goal_steps",
                          lambda m: reached.append(m.data), 100)
    n.create_subscription(Float64, "learner/control_delay", lambda m: delays.append(m.data),
                          1000)
    n.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.__setitem__(
        m.status[0].name, {kv.key: kv.value for kv in m.status[0].values}), 50)
    ros.start("delay_rl_ros.nodes.sim_node",
              ["-p", "hardware_profile:=ros2_control", "-p",
               f"actuation_latency:={DRIVE_LATENCY}", "-p", "seed:=4", *REAL_ARM])
    # 1. measure: the excitation command, as on a real arm before learning
    proc = subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "identify",
                           "--duration", "3", "--json", "--max-speed", str(MAX_SPEED)],
                          env=ros.env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = tmp_path / "identify.json"
    report.write_text(proc.stdout)
    identified = json.loads(proc.stdout)["delay_ms_median"] / 1e3
    # a first-order motor lag is not a pure delay: the kink in the positions shows up after the
    # drive latency and at most about the lag later (39.1 ms in two runs on 2026-12-24)
    assert DRIVE_LATENCY - 0.003 < identified < DRIVE_LATENCY + MOTOR_LAG + 0.010
    # 2. train offline at the identified delays (each simulated command draws one of the
    # identified steps' delays: `delay-rl train arm --delay-from identify.json`), with the live
    # learner's exact layout; the identified delays differ a little from run to run, and so
    # does one seed's policy (15 of 20 greedy goal visits once, where 18-20 is usual): keep
    # the better of two seeds, as `train arm --runs 2` does
    params = load_learner_parameters(None, LAYOUT)[0]
    spec = TrainSpec(params, delays_from(report), episodes=EPISODES, seed=2, eval_episodes=20)
    ckpt = tmp_path / "policy.ckpt"
    result = train(spec, runs=2, workers=1, out=ckpt, progress_bar=False).best
    assert (result.eval_returns > NEVER).mean() >= 0.8, result.eval_returns
    trained_updates = load_checkpoint(ckpt)["updates"]
    # 3. deploy: greedy, identifying the delay from the joint states itself
    ros.start("delay_rl_ros.nodes.learner_node",
              ["-p", "delay_source:=identify", "-p", "publish_ros2_control:=true",
               "-p", "train:=false", "-p", f"checkpoint:={ckpt}",
               "-p", f"table_size:={LAYOUT['table_size']}", "-p", "end_on_goal:=true"])
    # the first episode starts wherever the excitation left the arm: count from the second
    ros.wait_for(lambda: len(returns) > LIVE_EPISODES and len(reached) > LIVE_EPISODES, 120,
                 f"{LIVE_EPISODES + 1} live greedy episodes")
    live = returns[1:LIVE_EPISODES + 1]
    hits = sum(r > NEVER for r in live)
    print(f"identified {identified * 1e3:.2f} ms; offline eval {result.eval_returns.tolist()}; "
          f"live {live}")
    assert hits >= LIVE_EPISODES // 2, f"live returns {live} (offline: {result.eval_returns})"
    assert sum(live) / len(live) > NEVER + 20
    # the learner's own identification agrees with the command's
    assert delays and delays[-1] == pytest.approx(identified, abs=0.003)
    learner_diag = diags.get("/learner_node: learner", {})
    assert int(learner_diag.get("updates", -1)) == trained_updates, \
        "train: false must not update (the counter stays the checkpoint's)"
