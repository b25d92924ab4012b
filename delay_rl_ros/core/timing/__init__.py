"""Timing and delay: the effective action, delay estimation from timestamps, the delay node's
release schedule and the simulator's clock."""
