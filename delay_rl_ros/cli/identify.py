"""``delay-rl identify``: check the control delay of an arm before learning on it.

Sends a short, safe excitation to a ros2_control arm — small torque steps ``±amplitude`` per
joint in zero-impulse pairs, one per control period, on ``effort_controller/commands`` — reads
``joint_states`` (any rate), identifies the control delay exactly as ``learner_node`` does with
``delay_source: identify`` (``delay_identification``: one delay fitted jointly to all the
steps from the positions, and from the velocities and efforts where ``joint_states`` carries
them, ``joint_delay``) and reports it with its uncertainty: from the stamp of the state a
command answers to the instant it acts at the joints. It refuses, saying why, rather than guess
(too few informative steps, too uncertain, steps that disagree). Ends with zero torque (also on
Ctrl-C and on an abort). Aborts with zero torque when a joint gets faster than ``--max-speed``.
Exit 0: identified (a confident joint estimate, or >= 80 % of the steps each by a kink of its own
beyond doubt, as noise-free states give); 1: refused or aborted; 2: bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from delay_rl_ros.cli.main import add_command
from delay_rl_ros.core.envs.two_link_arm import ArmParameters
from delay_rl_ros.core.identification.delay_identification import (
    IdentifierConfig,
    warm_up,
)
from delay_rl_ros.core.live.learner_parameters import (
    ARM_FIELDS,
    ARM_FIELDS_DEFAULT,
    model_parameters,
)

MIN_IDENTIFIED = 10


def register(subparsers) -> None:
    p = add_command(subparsers, "identify", "excite a ros2_control arm with small torque "
                                           "steps and report its control delay", __doc__)
    p.add_argument("--duration", type=float, default=5.0,
                   help="seconds of excitation (default 5)")
    p.add_argument("--control-period", type=float, default=0.05,
                   help="seconds between torque steps, as the learner's control_period "
                        "(default 0.05)")
    p.add_argument("--amplitude", type=float, nargs=2, default=(0.3, 0.2), metavar=("J1", "J2"),
                   help="torque step per joint, Nm (default 0.3 0.2); must be within "
                        "--torque-limits")
    p.add_argument("--torque-limits", type=float, nargs=2, default=(1.5, 1.0),
                   metavar=("J1", "J2"), help="the arm's torque limits, Nm (default 1.5 1.0)")
    p.add_argument("--joint-names", nargs=2, default=("joint1", "joint2"), metavar=("J1", "J2"),
                   help="joint names in joint_states, in the controller's joints order")
    p.add_argument("--max-delay", type=float, default=IdentifierConfig.max_delay,
                   help=f"longest delay searched for, s (default {IdentifierConfig.max_delay})")
    p.add_argument("--max-speed", type=float, default=3.0,
                   help="abort (zero torque) above this joint speed, rad/s (default 3)")
    p.add_argument("--arm", type=float, nargs=len(ARM_FIELDS), default=ARM_FIELDS_DEFAULT,
                   metavar="X", help=f"the arm model [{' '.join(ARM_FIELDS)}] (SI; default: "
                                     "the simulated arm)")
    p.add_argument("--model", metavar="FILE", default="",
                   help="the arm's MJCF or URDF (or a shipped model's name): its mass matrix and "
                        "joint damping replace --arm (learner_node's identify_model)")
    p.add_argument("--timeout", type=float, default=20.0,
                   help="seconds to wait for the first joint state (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the step signs (default 0)")
    p.add_argument("--ignore-velocity", action="store_true",
                   help="do not fit joint_states.velocity (a filtered velocity lags)")
    p.add_argument("--ignore-effort", action="store_true",
                   help="do not fit joint_states.effort (when it echoes the command rather than "
                        "measuring the drive's current or torque)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--ros-args", nargs=argparse.REMAINDER, default=[], dest="ros_args",
                   help="ROS arguments (remapping, e.g. -r joint_states:=/arm/joint_states)")
    p.set_defaults(func=run)


def _check(args) -> IdentifierConfig:
    for name in ("duration", "control_period", "max_delay", "max_speed", "timeout"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {v}")
    limits = np.asarray(args.torque_limits, dtype=float)
    amp = np.asarray(args.amplitude, dtype=float)
    if not (np.all(limits > 0) and np.all(np.isfinite(amp)) and np.all(np.abs(amp) <= limits)
            and np.any(amp != 0)):
        raise ValueError(f"--amplitude {amp.tolist()} must be within --torque-limits "
                         f"{limits.tolist()} and not all zero")
    if args.joint_names[0] == args.joint_names[1]:
        raise ValueError("--joint-names must be two different names")
    try:
        arm = (model_parameters(args.model) if args.model else
               ArmParameters(**dict(zip(ARM_FIELDS, args.arm, strict=True))))
    except ValueError as exc:
        raise ValueError(f"--{'model' if args.model else 'arm'}: {exc}") from None
    return IdentifierConfig(max_delay=args.max_delay, torque_limits=tuple(limits), arm=arm,
                            velocity_limit=math.inf, use_velocity=not args.ignore_velocity,
                            use_effort=not args.ignore_effort)


def run(args) -> int:
    config = _check(args)
    from delay_rl_ros.core.identification.identify_run import IdentifyPlan
    from delay_rl_ros.nodes.common import run_node
    from delay_rl_ros.nodes.identify_node import IdentifyNode

    warm_up()  # the jitted scan, before the first step goes out (not in the middle of the run)
    plan = IdentifyPlan(joint_names=tuple(args.joint_names), duration=args.duration,
                        control_period=args.control_period, amplitude=tuple(args.amplitude),
                        max_speed=args.max_speed, seed=args.seed)
    nodes: list[IdentifyNode] = []

    def make_node() -> IdentifyNode:
        nodes.append(IdentifyNode(plan, config, args.timeout))
        return nodes[-1]

    code = run_node(make_node, ["delay-rl-identify", "--ros-args", *args.ros_args])
    if not nodes or nodes[0].report is None or nodes[0].fatal_error:
        return code or 2
    node = nodes[0]
    if node.stop_signal is not None:
        print(f"delay-rl identify: stopped by signal {node.stop_signal}; torque zeroed",
              file=sys.stderr)
        return 128 + node.stop_signal
    report = node.report
    joint = node.run.ident.joint
    sent = report["commands_sent"]
    own = report["reasons"].get("identified", 0)  # each by a kink of its own, beyond doubt
    per_command = not joint.confident and own >= max(MIN_IDENTIFIED, 0.8 * sent)
    if args.json:
        print(json.dumps(report, indent=2))
    elif joint.confident:
        print(f"identified control delay: {joint.delay * 1e3:.1f} ms ± {joint.stderr * 1e3:.2f} "
              f"(standard error; 95 % interval {joint.ci95[0] * 1e3:.1f}-"
              f"{joint.ci95[1] * 1e3:.1f} ms), fitted jointly to {joint.steps_used} of "
              f"{joint.steps_offered} torque steps from {', '.join(joint.channels)}; from the "
              f"stamp of a joint state to the effect of the command answering it")
    elif per_command:
        print(f"identified control delay: {report['delay_ms_median']:.1f} ms (median of "
              f"{report['identified']} of {report['resolved']} commands, each by its "
              f"own kink; p5-p95 {report['delay_ms_p5']:.1f}-{report['delay_ms_p95']:.1f} ms), "
              f"from the stamp of a joint state to the effect of the command answering it; "
              f"no single delay: {joint.refusal}")
    if report["aborted"]:
        print(f"delay-rl identify: aborted: {report['aborted']}; torque zeroed",
              file=sys.stderr)
        return 1
    if not (joint.confident or per_command):
        print(f"delay-rl identify: no delay identified: {joint.refusal} ({report['identified']} "
              f"of {report['commands_sent']} steps placed; try a larger --amplitude, a longer "
              f"--duration or a higher joint_states rate)", file=sys.stderr)
        return 1
    return 0
