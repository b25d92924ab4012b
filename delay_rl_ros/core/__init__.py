"""ROS-free core, one sub-package per idea: ``learning`` (tile coding, Q functions, the learning
step, agents), ``envs`` (the W-mazes and the arm's dynamics), ``arm`` (description, simulator
plant), ``plants`` (engines), ``timing`` (effective action, delays, clocks), ``identification``
(the delay from joint states), ``live`` (the live learner and its loop) and ``runs`` (jitted
offline runs)."""
