"""``delay-rl analyze BAG --out DIR``: summary table + DIR/summary.json + four figures, no ROS.

Topics, counts, rates, gaps and recording losses; joint-state latency and late states; the
learner's response time and late commands; the control delay from the actuation echoes (late
and missing echoes); the learner's delay estimate against the echoed truth; episode returns;
the last diagnostics. Figures: control_delay.png (over time + histogram), tau_estimate.png,
episode_returns.png, joint_trajectories.png. The definitions of "gap", "late" and "lost" are in
``delay_rl_ros.analysis.analyze`` and in summary.json.
"""

from __future__ import annotations

import json
from pathlib import Path

from delay_rl_ros.cli.main import add_command
from delay_rl_ros.core.timing.delay_estimation import DEFAULT_DELAY_WINDOW, DEFAULT_ECHO_TIMEOUT


def register(subparsers) -> None:
    p = add_command(subparsers, "analyze", "summarize a recorded run (table, JSON, PNGs)",
                    __doc__)
    p.add_argument("bag", metavar="BAG", help="bag folder or .mcap/.db3 file")
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="folder for summary.json and the figures")
    p.add_argument("--control-period", type=float, metavar="H",
                   help="h in s (default: the median joint_states stamp interval)")
    p.add_argument("--echo-timeout", type=float, default=DEFAULT_ECHO_TIMEOUT, metavar="S",
                   help="an echo later than this counts as late (the learner's echo_timeout; "
                        "default %(default)s)")
    p.add_argument("--late-after", type=float, metavar="S",
                   help="a joint state received later than this after its stamp is late "
                        "(default h/2)")
    p.add_argument("--delay-window", type=int, default=DEFAULT_DELAY_WINDOW, metavar="N",
                   help="the learner's delay_window (for the estimate's truth; default "
                        "%(default)s)")
    p.add_argument("--joint-states-topic", default="/joint_states", metavar="TOPIC",
                   help="the recorded sensor_msgs/JointState topic (default %(default)s)")
    p.add_argument("--command-topic", default=None, metavar="TOPIC",
                   help="default: /command_undelayed if recorded, else /command")
    p.add_argument("--echo-topic", default="/actuation_echo", metavar="TOPIC",
                   help="the recorded sensor_msgs/TimeReference actuation echoes (default "
                        "%(default)s)")
    p.add_argument("--no-figures", action="store_true", help="summary only")
    p.add_argument("--json", action="store_true", help="print summary.json instead of the table")
    p.set_defaults(func=run)


def run(args) -> int:
    from delay_rl_ros.analysis import RunTopics
    from delay_rl_ros.analysis.analyze import analyze_bag, format_summary

    topics = RunTopics(joint_states=args.joint_states_topic, command=args.command_topic,
                       echo=args.echo_topic)
    summary = analyze_bag(args.bag, args.out, topics=topics, control_period=args.control_period,
                          echo_timeout=args.echo_timeout, late_after=args.late_after,
                          delay_window=args.delay_window, figures=not args.no_figures)
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    else:
        print(format_summary(summary))
        print(f"summary: {args.out / 'summary.json'}")
    return 0
