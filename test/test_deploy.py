"""An offline-trained checkpoint drives the live arm greedily over real DDS (issue 10 §2, §4)."""

from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import JointState, TimeReference
from std_msgs.msg import Float64

from delay_rl_ros.core.live.checkpoint import resume_learner, save_checkpoint
from delay_rl_ros.core.live.learner_parameters import build_learner, load_learner_parameters
from delay_rl_ros.experiments.delays import constant_delay
from delay_rl_ros.experiments.train import TrainSpec, checkpoint_of, train_run
from delay_rl_ros.graph import closed_loop_graph
from delay_rl_ros.nodes.common import sensor_qos

pytestmark = pytest.mark.dds

SMALL = {"table_size": 2**14}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    params = load_learner_parameters(None, SMALL)[0]
    spec = TrainSpec(params, constant_delay(0.045), episodes=400, seed=3, eval_episodes=3)
    result, learner = train_run(spec)
    path = tmp_path_factory.mktemp("deploy") / "policy.ckpt"
    save_checkpoint(path, checkpoint_of(learner, spec, result))
    return path, params


def test_the_loop_runs_greedily_from_the_loaded_weights(ros, checkpoint):
    path, params = checkpoint
    before = path.read_bytes()
    states: dict[int, np.ndarray] = {}
    commands: dict[int, np.ndarray] = {}
    returns: list[float] = []
    goal: list[float] = []

    def ns(stamp) -> int:
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    n = ros.node
    n.create_subscription(JointState, "joint_states", lambda m: states.__setitem__(
        ns(m.header.stamp), np.array([*m.position, *m.velocity])), sensor_qos(1000))
    # the learner's own commands, not its zero torque at an episode's end (frame_id zero_torque,
    # stamped with the last state it answered): under load the first 60 commands heard can
    # reach past the first episode's end
    n.create_subscription(JointState, "command_undelayed", lambda m: commands.__setitem__(
        ns(m.header.stamp), np.array(m.effort)) if m.header.frame_id != "zero_torque" else None,
        1000)
    # the sim begins once its readers are there: the learner and this probe (monitors=1)
    n.create_subscription(TimeReference, "actuation_echo", lambda m: None, 1000)
    n.create_subscription(Float64, "learner/episode_return", lambda m: returns.append(m.data),
                          100)
    n.create_subscription(Float64, "learner/episode_goal_steps", lambda m: goal.append(m.data),
                          100)
    learner = {"checkpoint": str(path), "train": False, "epsilon": 0.5} | SMALL
    for spec in closed_loop_graph(0.037, 0.0, 5.0, seed=7, learner_parameters=learner,
                                  monitors=1):
        ros.start(f"delay_rl_ros.nodes.{spec.executable}", ros_args=spec.ros_args())
    ros.wait_for(lambda: len(returns) >= 2 and len(goal) >= 2, 90, "two greedy episodes")

    reference = build_learner(params)
    resume_learner(reference, path)  # the checkpoint's greedy policy, offline
    grid = reference.grid
    # the first commands the probe heard (its subscription may match the learner's publisher
    # after the sim began: the sim waits for the readers of its own topics only)
    first = sorted(commands)[:60]
    untied = 0
    for stamp in first:
        values = reference.agent.q.grid_values(states[stamp])
        action = int(np.argmin(np.abs(grid - commands[stamp]).sum(axis=1)))
        # greedy w.r.t. the loaded weights (ε = 0.5 is ignored without training)
        assert values[action] == values.max(), (stamp, action, values)
        untied += int(np.sum(values == values.max()) == 1)
    assert untied >= 30, "the first states must mostly have one greedy action"
    # per episode: the return and the steps in the goal region agree (eq. 14); either topic
    # may have missed the first episode before the probe matched it, so compare as sets
    assert {101 * g - 60 for g in goal[1:]} <= set(returns)
    for p in ros.processes:
        p.stop()
    assert path.read_bytes() == before, "a greedy learner must not write its checkpoint"
