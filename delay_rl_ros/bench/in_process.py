"""``InProcessNodes``: nodes of this package built in the benchmark's own process.

What a benchmark does when it measures a node's callback itself (``bench live``'s learner
observation→command time) or calls it with bad input and bad parameters (``bench
reliability``'s node rows): one rclpy ``Context`` on an isolated domain, the node classes made
in it with ``--ros-args -p`` overrides, nobody spinning them. A benchmark that starts nodes as
processes and watches them uses ``bringup.probe.ProbeNode`` instead.
"""

from __future__ import annotations


class InProcessNodes:
    """Nodes of this package built in one rclpy context on an isolated domain."""

    def __init__(self) -> None:
        import rclpy  # the nodes measured or fault-injected are built here, in this process
        from rclpy.context import Context

        from delay_rl_ros.ros_env import isolated_ros_env

        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(isolated_ros_env()["ROS_DOMAIN_ID"]))
        self.nodes: list = []

    def make(self, cls, *params: str, **kwargs):
        """``cls(context=..., cli_args=["--ros-args", "-p", P, ...])`` for each ``NAME:=VALUE``
        of ``params``; closed and destroyed by :meth:`close`."""
        args = ["--ros-args", *(a for p in params for a in ("-p", p))]
        node = cls(context=self.context, cli_args=args, **kwargs)
        self.nodes.append(node)
        return node

    @staticmethod
    def set_parameter(node, name: str, value) -> bool:
        """``node.set_parameters`` with one parameter (the path of ``ros2 param set``): whether
        the node accepted it."""
        from rclpy.parameter import Parameter

        return node.set_parameters([Parameter(name, value=value)])[0].successful

    def close(self) -> None:
        """Each node's ``close`` (its last words), then destroy them and shut the context."""
        import rclpy

        for node in self.nodes:
            if hasattr(node, "close"):
                node.close()
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)
