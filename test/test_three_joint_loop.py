"""The three-link vertical arm end to end over DDS (issue 28, item 1): ``train arm`` on its
MuJoCo model writes a checkpoint, and ``learner_node`` deployed from it closes the loop with a
``sim_node`` running that model (plant mujoco, the sim names the joints as the model does),
three joints in every state and command, episodes counted."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

pytestmark = pytest.mark.dds
mujoco = pytest.importorskip("mujoco")

MODEL = "three_link_vertical_arm.xml"
JOINTS = ["joint1", "joint2", "joint3"]


def test_a_checkpoint_trained_on_the_three_link_model_deploys_on_its_sim(ros, tmp_path):
    ckpt = tmp_path / "three.ckpt"
    proc = subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "train", "arm",
                           "--plant", "mujoco", "--model", MODEL, "--episodes", "30",
                           "--eval-episodes", "2", "--delay", "0.04", "--json",
                           "--out", str(ckpt)], capture_output=True, text=True, timeout=300,
                          env=ros.env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert ckpt.is_file() and report  # the checkpoint and a report that jq can read
    states: list[JointState] = []
    commands: list[JointState] = []
    returns: list[float] = []
    ros.node.create_subscription(JointState, "joint_states", states.append, 1000)
    ros.node.create_subscription(JointState, "command", commands.append, 1000)
    ros.node.create_subscription(Float64, "learner/episode_return",
                                 lambda m: returns.append(m.data), 100)
    sim = ros.start("delay_rl_ros.nodes.sim_node",
                    ["-p", "plant:=mujoco", "-p", f"model:={MODEL}", "-p", "seed:=3",
                     "-p", "start_distribution:=model"])
    learner = ros.start("delay_rl_ros.nodes.learner_node",
                        ["-p", f"checkpoint:={ckpt}", "-p", f"arm_description:={ckpt}",
                         "-p", "train:=false", "-p", "episode_duration:=0.5",
                         "-p", "reset_service:=/sim_node/reset"])
    ros.wait_for(lambda: len(returns) >= 2, 60, "two episodes of the deployed learner")
    assert sim.alive() and learner.alive(), learner.log()[-2000:]
    assert {tuple(m.name) for m in states} == {tuple(JOINTS)}  # the model's own names
    assert all(len(m.position) == len(m.velocity) == len(m.effort) == 3 for m in states)
    answers = [c for c in commands if c.header.frame_id != "zero_torque"]
    assert answers and all(list(c.name) == JOINTS and len(c.effort) == 3 for c in answers)
    grid = [{lim * f for f in (-1.0, -0.5, 0.0, 0.5, 1.0)} for lim in (4.0, 3.0, 1.5)]
    assert all(c.effort[k] in grid[k] for c in answers for k in range(3))  # its 5³ grid
    assert learner.stop() == 0 and sim.stop() == 0
