"""Identification: the control delay read from the joint states alone, per command and jointly
over many torque steps, and one `delay-rl identify` run."""
