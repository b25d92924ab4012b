"""`delay-rl bench`: ``speed/`` (figures with targets) and ``robustness/`` (soaks, faults,
fuzzing) suites, each a module with ``run(quick) -> dict`` (JSON-able); shared here: ``stack``
(the stack as processes with a probe), ``stats`` (summaries, load), ``mujoco_arm`` (a plant
that is not our own model)."""
