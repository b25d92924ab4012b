"""nodes/common.drain: one executor round hands a callback everything already queued."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Int32

from delay_rl_ros.nodes.common import DelayRlNode, drain
from delay_rl_ros.ros_env import isolated_ros_env

pytestmark = pytest.mark.dds


@pytest.fixture
def local():
    """(node, executor) in their own context on an isolated domain; shut down afterwards."""
    context = Context()
    rclpy.init(context=context, domain_id=int(isolated_ros_env()["ROS_DOMAIN_ID"]))
    node = Node("drain_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_drain_takes_the_queued_messages_in_order_in_one_round(local):
    node, executor = local
    rounds: list[list[int]] = []

    def on_message(msg: Int32) -> None:
        rounds.append([msg.data])
        drain((sub, lambda m: rounds[-1].append(m.data)), limit=3)

    sub = node.create_subscription(Int32, "numbers", on_message, 100)
    pub = node.create_publisher(Int32, "numbers", 100)
    deadline = time.monotonic() + 10
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    for i in range(6):
        pub.publish(Int32(data=i))
    time.sleep(0.2)  # all six are in the reader's queue before the executor looks
    executor.spin_once(timeout_sec=1.0)
    executor.spin_once(timeout_sec=1.0)
    assert rounds == [[0, 1, 2, 3], [4, 5]]  # at most `limit` more per round, in order
    assert drain((sub, lambda m: None)) == 0  # nothing left


def test_drain_keeps_the_reception_order_across_subscriptions(local):
    node, executor = local
    seen: list[str] = []

    def handler(name):
        return lambda m: seen.append(f"{name}{m.data}")

    def on_first(msg: Int32) -> None:  # whichever the executor takes first, then the rest
        seen.append(f"first:{msg.data}")
        drain((sub_a, handler("a")), (sub_b, handler("b")))

    sub_a = node.create_subscription(Int32, "a", on_first, 100)
    sub_b = node.create_subscription(Int32, "b", on_first, 100)
    pub_a = node.create_publisher(Int32, "a", 100)
    pub_b = node.create_publisher(Int32, "b", 100)
    deadline = time.monotonic() + 10
    while (pub_a.get_subscription_count() == 0 or pub_b.get_subscription_count() == 0) \
            and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    for i in range(1, 4):  # a1 b1 a2 b2 a3 b3, 2 ms apart
        pub_a.publish(Int32(data=i))
        time.sleep(0.002)
        pub_b.publish(Int32(data=i))
        time.sleep(0.002)
    time.sleep(0.2)
    executor.spin_once(timeout_sec=1.0)
    assert seen == ["first:1", "b1", "a2", "b2", "a3", "b3"]


class _ExecutorThatFails:
    """Stands in for rclpy's executor: spin() raises as rclpy does when a signal shuts the
    context down while a message is being taken (seen in a sim_node log at SIGINT)."""

    shut_down_first = True

    def add_node(self, node) -> None:
        pass

    def spin(self) -> None:
        if self.shut_down_first:
            rclpy.shutdown()
        raise RuntimeError("Unable to convert call argument '0' to Python object")


@pytest.mark.parametrize("after_shutdown", [True, False])
def test_run_node_ends_quietly_on_the_shutdown_race_only(monkeypatch, after_shutdown):
    from delay_rl_ros.nodes.common import process as common

    monkeypatch.setattr(_ExecutorThatFails, "shut_down_first", after_shutdown)
    monkeypatch.setattr(common, "SingleThreadedExecutor", _ExecutorThatFails)
    closed = []

    def make_node() -> Node:
        node = DelayRlNode("run_node_race")
        node.close = lambda: closed.append(True)
        return node

    argv = ["node", "--ros-args", "-r", "__ns:=/run_node_race"]
    if after_shutdown:
        assert common.run_node(make_node, argv) == 0
    else:
        with pytest.raises(RuntimeError, match="Unable to convert"):
            common.run_node(make_node, argv)
    assert closed == [True]  # the node's clean-up ran either way
    assert not rclpy.ok()


def test_the_domains_of_one_process_do_not_repeat_until_all_are_used():
    """Drawn independently, two of a CI run's ~300 DDS tests would share a domain about once
    per run (CI saw a lingering sim's states mixed into a later test's); handed out in a round
    over 1..232, none repeats within 232 environments."""
    from delay_rl_ros.ros_env import domain_round, fresh_domain_id, isolated_ros_env

    domains = domain_round()
    first = [int(isolated_ros_env()["ROS_DOMAIN_ID"]) for _ in range(3)]
    rest = [fresh_domain_id() for _ in range(len(domains) - 3)]
    assert sorted(first + rest) == domains
    assert isolated_ros_env()["ROS_DOMAIN_ID"] == str(first[0])  # the round starts again
    assert isolated_ros_env(7)["ROS_DOMAIN_ID"] == "7"


def test_side_by_side_test_workers_draw_disjoint_domains(monkeypatch):
    """Under ``pytest -n 2`` each worker hands out only its slice of the domains, so two DDS
    tests running at the same time never meet on one domain; a malformed slice is one line."""
    from delay_rl_ros import ros_env

    drawn = []
    for k in range(2):
        monkeypatch.setenv(ros_env.DOMAIN_SLICE_VAR, f"{k}/2")
        drawn.append({ros_env.fresh_domain_id() for _ in range(ros_env.DOMAIN_IDS)})
    assert drawn[0].isdisjoint(drawn[1])
    assert sorted(drawn[0] | drawn[1]) == list(range(1, ros_env.DOMAIN_IDS + 1))
    monkeypatch.setenv(ros_env.DOMAIN_SLICE_VAR, "2/2")
    with pytest.raises(ValueError, match="expected k/n"):
        ros_env.fresh_domain_id()


def test_every_node_publishes_diagnostics_through_the_base_class():
    """Issue 27, item 4: the base owns the /diagnostics publisher and its steady timer; a node
    only says what its status is (``diagnostic_status``). A second setup fails here."""
    import ast
    from pathlib import Path

    import delay_rl_ros.nodes as nodes

    own_setups = []
    for path in sorted(Path(nodes.__file__).parent.glob("*_node.py")):
        tree = ast.parse(path.read_text())
        calls = {n.func.attr if isinstance(n.func, ast.Attribute) else getattr(n.func, "id", "")
                 for n in ast.walk(tree) if isinstance(n, ast.Call)}
        defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        if "Diagnostics" in calls or "publish_diagnostics" in defined:
            own_setups.append(path.name)
        if "start_diagnostics" in calls:
            assert "diagnostic_status" in defined, f"{path.name} starts diagnostics with no status"
    assert own_setups == []


def test_the_base_sends_zero_torque_first_on_close_and_waits_for_it(local):
    """Issue 27, item 4: a node that commands torque says so once (``commands_torque``); the
    base's ``close`` publishes zero torque before anything else and waits for the reader's
    acknowledgement, so the last command a reliable reader gets is zero. A node that commands
    nothing sends nothing. No node waits for zero torque's acknowledgement itself."""
    import ast
    from pathlib import Path

    import delay_rl_ros.nodes as nodes
    from delay_rl_ros.nodes.common import ZERO_TORQUE_ACK_S  # noqa: F401 - the one bound

    reader, executor = local
    got: list[list[float]] = []
    reader.create_subscription(Int32, "torque", lambda m: got.append(m.data), 10)

    class Commander(DelayRlNode):
        def __init__(self, **kw):
            super().__init__("commander_probe", **kw)
            pub = self.create_publisher(Int32, "torque", 10)
            self.commands_torque(lambda: pub.publish(Int32(data=0)), [pub, None])
            self.pub = pub

    node = Commander(context=reader.context)
    silent = DelayRlNode("silent_probe", context=reader.context)
    try:
        deadline = time.monotonic() + 10
        while node.pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        node.pub.publish(Int32(data=7))
        silent.close()  # commands nothing: publishes nothing
        node.close()
        deadline = time.monotonic() + 5
        while len(got) < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert got == [7, 0]
    finally:
        node.destroy_node()
        silent.destroy_node()
    for path in sorted(Path(nodes.__file__).parent.glob("*_node.py")):
        text = path.read_text()
        assert "ZERO_TORQUE_ACK_S =" not in text, path.name
        tree = ast.parse(text)
        closes = [f for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)
                  and f.name == "close" and "zero" in ast.unparse(f).lower()]
        for f in closes:
            assert "super().close()" in ast.unparse(f), f"{path.name}: close skips the base"
