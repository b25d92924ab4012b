"""sim_node's parameters, ROS-free: one table for the node, its YAML file and the tests.

``sim_parameter_table`` maps each ROS parameter to (default, description); ``sim_config``
turns the declared values into the ``SimConfig`` the plant is built from. The numbers are
``SimConfig``'s and ``ArmParameters``' (core/arm/plant.py, core/envs/two_link_arm.py).
"""

from __future__ import annotations

from typing import Any

from delay_rl_ros.core.arm.plant import ROS2_CONTROL_PUBLISH_PERIOD, SimConfig
from delay_rl_ros.core.envs.two_link_arm import ArmParameters
from delay_rl_ros.core.validation import FLOAT_LIST, STRING_LIST

ARM_FIELDS = ("l1", "m1", "m2", "I1", "I2", "c1", "c2", "b1", "b2")

_DEFAULTS = SimConfig()
_ARM_DEFAULTS = ArmParameters()

_DESCRIPTIONS: dict[str, str] = {
    "hardware_profile": "sim: stamped JointState commands and an actuation echo; ros2_control: "
                        "like a real arm behind ros2_control (joint_states every publish_period, "
                        "default 2 ms; commands only as Float64MultiArray on "
                        "effort_controller/commands; no echo: the true effect instants go to "
                        "sim/actuation_truth, for tests and benchmarks only).",
    "joint_names": "Names of the joints in joint_states and accepted in command (the "
                   "paper's arm: shoulder, elbow); left at this default with plant mujoco, a "
                   "model of another number of joints gives its own names.",
    "publish_period": "Sim seconds between joint_states (the control step h); >= 1 ms works.",
    "command_timeout": "Sim seconds without a valid command after which the torque is zeroed "
                       "(watchdog).",
    "real_time_factor": "Sim seconds per wall second; != 1 publishes /clock (others then run "
                        "with use_sim_time).",
    "clock_period": "Sim seconds between /clock messages (besides one before every state) "
                    "when real_time_factor != 1.",
    "start_state": "[phi1, phi2, dphi1, dphi2] at start and ~/reset; empty: random angles in "
                   "[-pi, pi), at rest.",
    "start_distribution": "Random starts (start_state empty): uniform (angles in [-pi, pi), at "
                          "rest) or model (plant mujoco: the model's home keyframe +- 0.1 rad, "
                          "at rest, the start distribution train arm --plant mujoco uses).",
    "seed": "Seed of the random start states; -1 seeds from the OS.",
    "max_substep": "Longest RK4 sub-step in sim seconds (0.01 = 5 per 0.05 s step).",
    "diagnostics_period": "Wall seconds between /diagnostics messages.",
    "spin_margin": "Wall seconds the tick thread busy-waits before each deadline for a "
                   "regular period (0 = sleep only; capped at half the wall period; costs CPU).",
    "drop_warn_period": "Seconds between warnings about dropped commands (throttle).",
    "thread_priority": "SCHED_FIFO priority (1-99) of the tick thread, for a regular period on "
                       "a loaded machine; 0 = normal scheduling. Falls back with a warning.",
    "cpu_affinity": "CPUs the tick thread may run on, as taskset lists them ('1', '0,2-3'); "
                    "empty = no change. Falls back with a warning.",
    "lock_memory": "mlockall the process (current and future pages) once the tick thread "
                   "starts, so it never waits for a page-in. Falls back with a warning.",
    "late_tick_window": "Sim seconds: a tick the thread reaches late (no CPU in time) is still "
                        "published, stamped at its instant, if at most this old; older ones "
                        "are skipped and counted (0 = always jump to the latest tick).",
    "actuation_latency": "Sim seconds from a command's arrival to its effect inside the drive "
                         "(a serial bus, a motor driver); the learner is not told.",
    "actuation_jitter": "Uniform ± jitter (sim s) on actuation_latency, clipped at 0; the drive "
                        "keeps the commands' order.",
    "position_noise": "Standard deviation (rad) of Gaussian noise on the published joint "
                      "positions (the plant itself is noise-free).",
    "plant": "Plant engine: analytic (the paper's arm, arm.*) or mujoco (model, joints).",
    "model": "plant mujoco: MJCF or URDF file, or a shipped model's name (two_link_arm.xml, "
             "vertical_two_link_arm.xml); empty = two_link_arm.xml.",
    "joints": "plant mujoco: the model's joints to actuate, in joint_names order; empty = all.",
    "mass_scale": "Reality knob: every link's mass and inertia times this (a payload); 1 = off.",
    "damping_scale": "Reality knob: every joint's viscous damping times this; 1 = off.",
    "coulomb_friction": "Reality knob: Coulomb friction (N m) at every joint; 0 = off.",
    "armature": "Reality knob: rotor inertia (kg m^2) reflected at every joint; 0 = off.",
    "motor_lag": "Reality knob: time constant (s) of a first-order lag from commanded to "
                 "applied torque; 0 = off.",
    "velocity_noise": "Standard deviation (rad/s) of Gaussian noise on the published joint "
                      "velocities.",
    "encoder_bits": "Encoder resolution: positions quantized to 2 pi / 2^bits (12 = 1.5 mrad); "
                    "0 = not quantized.",
    "velocity_output": "joint_states.velocity: measured, none (empty array) or nan_filled (NaN "
                       "per joint, as joint_state_broadcaster without a velocity interface).",
    "unwrapped_positions": "Publish accumulated angles of continuous joints (as "
                           "joint_state_broadcaster does) instead of angles in [-pi, pi).",
    "wait_for_subscribers": "Start the run (sim time, first state) only once joint_states and "
                            "actuation_echo each have this many subscribers, so a recorder and "
                            "the learner both get the first state; 0 = at once.",
}


def sim_parameter_table(hardware_profile: str = _DEFAULTS.hardware_profile
                        ) -> dict[str, tuple[Any, str]]:
    """The sim's parameters: name → (default, description); all read-only at run time (the
    plant, clock and schedule are built from them once). ``publish_period``'s default depends
    on the profile: 2 ms (a 500 Hz controller manager) for ``ros2_control``."""
    table: dict[str, tuple[Any, str]] = {}
    for name, text in _DESCRIPTIONS.items():
        default = getattr(_DEFAULTS, name)
        if name == "publish_period" and hardware_profile == "ros2_control":
            default = ROS2_CONTROL_PUBLISH_PERIOD
        if name == "joint_names":
            default = list(default)
        elif name == "start_state":
            default = FLOAT_LIST  # unset = empty = random
        elif name == "joints":
            default = STRING_LIST  # unset = empty = all of the model's
        table[name] = (default, text)
    for field in ARM_FIELDS:
        table[f"arm.{field}"] = (getattr(_ARM_DEFAULTS, field),
                                 f"Arm parameter {field} (SI units; docs/DESIGN.md §4).")
    return table




def sim_config(values: dict[str, Any]) -> SimConfig:
    """The ``SimConfig`` of declared parameter values (``sim_parameter_table``'s names)."""
    values = dict(values)
    arm = {field: values.pop(f"arm.{field}") for field in ARM_FIELDS}
    values["joint_names"] = tuple(values["joint_names"])
    values["start_state"] = tuple(values["start_state"] or ())
    values["joints"] = tuple(values["joints"] or ())
    values["arm"] = SimConfig.arm_from(arm)
    return SimConfig(**values)
