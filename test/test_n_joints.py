"""Any number of joints through the learner path (issue 28, item 1), offline: the live loop, its
checkpoint, learn-from-bag and train arm + fine-tuning, each with 1 and 3 joints (2 joints are
the paper's arm, tested everywhere else bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest
from test_arm_description import chain_mjcf

from delay_rl_ros.core.live.checkpoint import (
    checkpoint_state,
    load_checkpoint,
    resume_learner,
    save_checkpoint,
)
from delay_rl_ros.core.live.learner_loop import LoopIO
from delay_rl_ros.core.live.learner_parameters import (
    LEARNER_DEFAULTS,
    build_learner,
    build_loop,
    load_learner_parameters,
)

NS = 1_000_000_000
H_NS = 50_000_000


def _params(n: int, **more) -> dict:
    return load_learner_parameters(overrides={
        "joint_names": [f"j{i}" for i in range(n)], "torque_limits": [1.0] * n,
        "torque_steps": 3, "table_size": 2**12, "seed": 5, "reset_service": "",
        "episode_duration": 0.5} | more)[0]


def toy_plant(x: np.ndarray, torque: np.ndarray, dt: float) -> np.ndarray:
    """n decoupled damped unit inertias: q̈ = τ − 0.5 q̇ (exact for constant τ over dt)."""
    n = x.size // 2
    q, v = x[:n], x[n:]
    decay = np.exp(-0.5 * dt)
    v_end = 2.0 * torque + (v - 2.0 * torque) * decay
    q_end = q + 2.0 * torque * dt + (v - 2.0 * torque) * (1.0 - decay) / 0.5
    return np.r_[(q_end + np.pi) % (2 * np.pi) - np.pi, v_end]


def _drive(loop, steps: int, n: int, seed: int = 0) -> list[int]:
    """The loop on the toy plant: each command echoed 0.74 h after its state."""
    rng = np.random.default_rng(seed)
    clock, sent = loop.io.node_clock_ns, []
    x = np.r_[rng.uniform(-3, 3, n), np.zeros(n)]
    torque = np.zeros(n)
    names = [f"j{i}" for i in range(n)]
    for k in range(steps):
        t = NS + k * H_NS
        clock.t = t
        loop.state(t, names, x[:n].tolist(), x[n:].tolist())
        if loop.io.sent:
            stamp, action = loop.io.sent.pop()
            sent.append(action)
            clock.t = stamp + round(0.74 * H_NS)
            x = toy_plant(x, torque, 0.74 * H_NS / NS)
            torque = loop.learner.grid[action]
            loop.echo(stamp, clock.t)
            x = toy_plant(x, torque, 0.26 * H_NS / NS)
        else:
            x = toy_plant(x, torque, H_NS / NS)
        if loop.out.reset:
            x = np.r_[rng.uniform(-3, 3, n), np.zeros(n)]
            torque = np.zeros(n)
            loop.reset_result(0)
        loop.out.clear()
    return sent


class _Clock:
    def __init__(self) -> None:
        self.t = NS

    def __call__(self) -> int:
        return self.t


def _loop(params: dict):
    clock, sent = _Clock(), []
    loop = build_loop(params, LoopIO(node_clock_ns=clock, send=lambda s, a, *t: sent.append(
        (s, a)), wall=lambda: clock.t / NS, perf=lambda: clock.t / NS))
    loop.io.sent = sent
    return loop


@pytest.mark.parametrize("n", [1, 3])
def test_the_live_loop_learns_an_n_joint_arm_and_its_checkpoint_resumes(tmp_path, n):
    params = _params(n)
    loop = _loop(params)
    assert loop.learner.grid.shape == (3 ** n, n)
    sent = _drive(loop, 60, n)
    learner = loop.learner
    assert len(sent) >= 50 and learner.update_count > 30 and learner.episode >= 4
    assert np.count_nonzero(learner.agent.q.weights) > 0
    assert not loop.out.drops
    path = tmp_path / "n.ckpt"
    save_checkpoint(path, checkpoint_state(learner))
    state = load_checkpoint(path)
    assert state["trained_for"]["joint_names"] == [f"j{i}" for i in range(n)]
    again = build_learner(params)
    resume_learner(again, path)
    np.testing.assert_array_equal(again.agent.q.weights, learner.agent.q.weights)
    with pytest.raises(ValueError, match="deploys only on the joints it was trained for") as err:
        resume_learner(build_learner(dict(LEARNER_DEFAULTS) | {"table_size": 2**12}), path)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("n", [1, 3])
def test_a_state_of_other_joints_is_dropped_not_fatal(n):
    loop = _loop(_params(n))
    loop.state(NS, ["j0"] * 2, [0.0, 0.0], [0.0, 0.0])  # duplicate names, not the joints
    loop.state(NS + H_NS, [f"j{i}" for i in range(n)], [0.0] * (n + 1), [0.0] * n)
    assert len(loop.out.drops) == 2 and not loop.io.sent
    loop.out.clear()
    loop.state(NS + 2 * H_NS, [f"j{i}" for i in range(n)], [0.1] * n, [0.0] * n)
    assert len(loop.io.sent) == 1 and not loop.out.drops


@pytest.mark.parametrize("n", [1, 3])
def test_learning_from_the_bag_of_an_n_joint_run_equals_the_live_learner(tmp_path, n):
    from delay_rl_ros.analysis.learn_from_bag import learn_from_bag
    from delay_rl_ros.bench.speed.bags import simulate_stack

    params = _params(n, episode_duration=1.0)
    sim = simulate_stack(tmp_path / "run", 6.0, seed=5, params=params, integrate=toy_plant,
                         diagnostics=False)
    learner, report = learn_from_bag(tmp_path / "run", params, tmp_path / "out.ckpt")
    assert sim.learner.agent.updates > 80
    np.testing.assert_array_equal(learner.agent.q.weights, sim.learner.agent.q.weights)
    assert report.updates == sim.learner.agent.updates
    assert learner.episode == sim.learner.episode


@pytest.mark.parametrize("n", [1, 3])
def test_train_arm_checkpoint_of_an_n_joint_model_fine_tunes(tmp_path, n):
    pytest.importorskip("mujoco")
    from delay_rl_ros.core.arm.arm_description import ArmDescription
    from delay_rl_ros.core.live.checkpoint import deployment_parameters
    from delay_rl_ros.core.plants import make_engine
    from delay_rl_ros.experiments.delays import constant_delay
    from delay_rl_ros.experiments.fine_tune import fine_tune
    from delay_rl_ros.experiments.train import TrainSpec, checkpoint_of, train_run

    model = tmp_path / "chain.xml"
    model.write_text(chain_mjcf(n, limited=n == 1))
    desc = ArmDescription.from_engine(make_engine("mujoco", str(model)), torque_steps=3)
    spec = TrainSpec(dict(LEARNER_DEFAULTS) | {"table_size": 2**12, "torque_steps": 3},
                     constant_delay(0.037), episodes=4, eval_episodes=2, plant="mujoco",
                     model=str(model), description=desc)
    result, learner = train_run(spec)
    path = tmp_path / "chain.ckpt"
    save_checkpoint(path, checkpoint_of(learner, spec, result))
    deploy, sim = deployment_parameters(load_checkpoint(path), path)
    assert deploy["joint_names"] == [f"j{i}" for i in range(n)]
    assert bool(deploy.get("arm_description")) == (n == 1)  # limited: the checkpoint's tiles
    r = fine_tune(deploy | {"train": True, "epsilon": 0.05, "reset_service": ""}, path, 6.0,
                  make_engine("mujoco", str(model)), description=desc)
    assert np.array_equal(r.weights_before, learner.agent.q.weights)
    assert r.updates_after - r.updates_before > 50 and len(r.returns) >= 1


@pytest.mark.dds
def test_learner_node_commands_a_three_joint_arm_its_description_names(ros, tmp_path):
    """A learner_node process given a 3-joint arm_description answers the states of those
    joints (named in any order, among others) with 3-joint commands, and drops a state that
    lacks one of them without dying."""
    import time

    from sensor_msgs.msg import JointState

    from delay_rl_ros.nodes.common import sensor_qos

    arm = tmp_path / "arm3.yaml"
    arm.write_text("arm_description:\n  joints: [hip, knee, ankle]\n"
                   "  torque_limits: [3, 2, 1]\n  torque_steps: 3\n"
                   "  continuous: [false, false, true]\n"
                   "  position_ranges: [[-1, 1], [-2, 0], [-pi, pi]]\n")
    commands: list[JointState] = []
    node = ros.node
    node.create_subscription(JointState, "command", commands.append, 100)  # not remapped
    states = node.create_publisher(JointState, "joint_states", sensor_qos(10))
    learner = ros.start("delay_rl_ros.nodes.learner_node", ros_args=[
        "-p", f"arm_description:={arm}", "-p", "reset_service:=''", "-p", "table_size:=4096",
        "-p", "seed:=1"])
    ros.wait_for(lambda: states.get_subscription_count() > 0, 30, "the learner's reader")

    def publish(names, n: int) -> None:
        stamp = node.get_clock().now().to_msg()
        msg = JointState(name=names, position=[0.1] * n, velocity=[0.0] * n)
        msg.header.stamp = stamp
        states.publish(msg)

    names = ["torso", "ankle", "hip", "knee"]  # another joint, and another order
    for _ in range(3):  # a state without the ankle: dropped, counted, not fatal
        publish(["torso", "hip", "knee"], 3)
        ros.spin_for(0.06)
    deadline = time.monotonic() + 30
    while len(commands) < 5 and time.monotonic() < deadline:
        publish(names, 4)
        ros.spin_for(0.06)
    assert learner.alive(), learner.log()[-2000:]
    answers = [c for c in commands if c.header.frame_id != "zero_torque"]
    assert len(answers) >= 5, learner.log()[-2000:]
    assert all(list(c.name) == ["hip", "knee", "ankle"] and len(c.effort) == 3
               for c in answers)
    assert all(abs(c.effort[0]) in (0.0, 3.0) and abs(c.effort[2]) in (0.0, 1.0)
               for c in answers)  # on the 3 × 3 × 3 grid over ±3, ±2, ±1 N·m
    assert learner.stop() == 0


@pytest.mark.dds
@pytest.mark.parametrize("bad, named", [
    (["-p", "arm_description:={reacher}", "-p", "joint_names:=[joint0, elbow]"], "elbow"),
    (["-p", "joint_names:=[a, b, c]"], "torque_limits must be 3 positive numbers"),
    (["-p", "arm_description:={ckpt}"], "does not record the arm"),
])
def test_learner_node_refuses_a_bad_arm_in_one_line(ros, tmp_path, bad, named):
    """A learned joint not in the model, limits for other joints, a checkpoint that does not
    record its arm: the node ends with one line naming it, exit 2."""
    gymnasium = pytest.importorskip("gymnasium")
    from pathlib import Path

    reacher = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "reacher.xml"
    ckpt = tmp_path / "old.ckpt"
    save_checkpoint(ckpt, {k: v for k, v in checkpoint_state(build_learner(
        _params(2, joint_names=["joint1", "joint2"], torque_limits=[1.5, 1.0]))).items()
        if k != "trained_for"})
    args = [a.format(reacher=reacher, ckpt=ckpt) for a in bad]
    proc = ros.start("delay_rl_ros.nodes.learner_node", ros_args=args)
    lines = proc.error_lines(30)
    assert len(lines) == 1 and named in lines[0], lines


def test_train_arm_with_an_arm_description_parameter_trains_that_arm(tmp_path):
    """``--param arm_description=arm.yaml`` on the analytic plant: the runs train the
    description's tiles (limited joints, 0.25 rad), and the checkpoint deploys with it."""
    from delay_rl_ros.experiments.delays import constant_delay
    from delay_rl_ros.experiments.train import TrainSpec, checkpoint_of, train_run

    arm = tmp_path / "arm.yaml"
    arm.write_text("arm_description:\n  joints: [joint1, joint2]\n"
                   "  continuous: [false, false]\n"
                   "  position_ranges: [[-2.5, 2.5], [-2.5, 2.5]]\n")
    params = load_learner_parameters(overrides={"arm_description": str(arm),
                                                "table_size": 2**12})[0]
    spec = TrainSpec(params, constant_delay(0.037), episodes=3, eval_episodes=1)
    assert spec.arm(params).position_ranges == ((-2.5, 2.5), (-2.5, 2.5)) and not spec.jitted
    result, learner = train_run(spec)
    np.testing.assert_allclose(1 / learner.agent.q.coder.inv_widths[:2], [0.25, 0.25])
    path = tmp_path / "a.ckpt"
    save_checkpoint(path, checkpoint_of(learner, spec, result))
    resume_learner(build_learner(params), path)  # the same parameters deploy it
    with pytest.raises(ValueError, match="tiles"):
        resume_learner(build_learner(dict(LEARNER_DEFAULTS) | {"table_size": 2**12}), path)
    three = tmp_path / "arm3.yaml"
    three.write_text("arm_description:\n  joints: [a, b, c]\n  torque_limits: [1, 1, 1]\n")
    with pytest.raises(ValueError, match="the analytic plant is the paper's two-joint arm"):
        TrainSpec(dict(LEARNER_DEFAULTS) | {"arm_description": str(three)},
                  constant_delay(0.037), episodes=1)
