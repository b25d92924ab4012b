"""The arm: its description (joints, grid, codings, goal), the simulator's event-driven plant
and the simulator's parameters. The dynamics are ``envs.two_link_arm``, the engines ``plants``."""
