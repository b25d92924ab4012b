"""The live learner, ROS-free: the learner and its per-observation loop, its parameters, inputs
checks, control sampling, delay sources, journal and checkpoints (what the nodes adapt)."""
