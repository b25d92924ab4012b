"""`delay-rl bench`: ``speed/`` (figures with targets) and ``robustness/`` (soaks, faults,
fuzzing) suites, each a module with ``run(quick) -> dict`` (JSON-able); shared here: ``stack``
(the stack as processes with a probe), ``in_process`` (node classes built in the benchmark's
process), ``stats`` (summaries, load), ``mujoco_arm`` (a plant that is not our own model).

Nodes run as processes are started with ``bringup.node_processes`` / ``processes.spawn`` and
watched with ``bringup.probe.ProbeNode``; ``test/test_bench_rclpy_imports.py`` names the few
modules that import rclpy themselves, and why."""
