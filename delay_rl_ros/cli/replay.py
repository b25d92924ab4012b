"""``delay-rl replay BAG``: publish a bag with its original timing (the replay node, in-process).

Runs ``replay_node``'s logic in this process on the current ROS domain (ROS_DOMAIN_ID etc. as in
the environment): every option becomes the node parameter of the same name; anything after
``--ros-args`` is passed on (e.g. ``--ros-args -r /joint_states:=/replayed/joint_states``).
Command topics (the learner's ``command``/``command_undelayed``, ros2_control's
``<controller>/commands``, ``joint_trajectory``, ``cmd_vel``) are left out unless
``--include-commands``: replaying a real arm's bag next to a live controller would drive it.
``--dry-run`` only prints what would be replayed (topics, types, counts, QoS, duration) without
touching DDS. The bag is checked first — opened and, unless ``--no-verify``, every selected
message read once (about 1 s per 100,000 messages), so that a corrupt chunk anywhere is found
before anything is published: a missing, empty, non-MCAP or corrupt bag is one line and exit
code 2; a truncated one replays as far as valid, with a warning. Before exiting it waits for
every subscriber's acknowledgement of every message when a learner's input is replayed
(``--wait-for-acked``: auto, always, never), so that nothing is lost at the end.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

import yaml

from delay_rl_ros.cli.main import add_command


def register(subparsers) -> None:
    p = add_command(subparsers, "replay",
                    "publish a bag with its original timing (like `ros2 bag play`)", __doc__)
    p.add_argument("bag", metavar="BAG", help="bag folder or .mcap/.db3 file")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                   help="seconds into the bag to start from")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="bag seconds to replay (0: to the end)")
    p.add_argument("--loop", action="store_true", help="replay again and again")
    p.add_argument("--topics", nargs="+", default=[], metavar="TOPIC",
                   help="recorded topics to replay (default: all)")
    p.add_argument("--topic-regex", default="", metavar="RE", help="also replay matching topics")
    p.add_argument("--exclude-regex", default="", metavar="RE", help="never replay these")
    p.add_argument("--include-commands", action="store_true",
                   help="also replay command topics (command, command_undelayed, */commands, "
                        "joint_trajectory, cmd_vel): they drive whatever controller listens")
    p.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO",
                   help="publish a recorded topic under another name")
    p.add_argument("--clock", nargs="?", type=float, const=0.01, default=None, metavar="PERIOD",
                   help="publish /clock with the bag time every PERIOD wall s (default 0.01)")
    p.add_argument("--qos-depth", type=int, default=100, help="publisher depth (default 100)")
    p.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                   help="start once every replayed topic has N subscribers")
    p.add_argument("--wait-timeout", type=float, default=10.0, metavar="S",
                   help="longest wait for --wait-for-subscribers (default 10)")
    p.add_argument("--start-delay", type=float, default=0.0, metavar="S",
                   help="pause before the first message")
    p.add_argument("--wait-for-acked", choices=("auto", "always", "never"), default="auto",
                   help="before exiting, wait for every subscriber to acknowledge every message "
                        "(rosbag2's --wait-for-all-acked); auto (default): when a replayed topic "
                        "is a learner's input (joint_states, actuation_echo)")
    p.add_argument("--ack-timeout", type=float, default=5.0, metavar="S",
                   help="longest wait for the acknowledgements (default 5)")
    p.add_argument("--dry-run", action="store_true",
                   help="print what would be replayed and exit (no DDS)")
    p.add_argument("--no-verify", action="store_true",
                   help="do not read the bag once before replaying (a corrupt chunk then "
                        "stops the replay when it is reached)")
    p.add_argument("--ros-args", nargs=argparse.REMAINDER, default=[], dest="ros_args",
                   help="ROS arguments for the node (remapping, log level, ...)")
    p.set_defaults(func=run)


def parameters(args) -> dict:
    """The replay node's parameters from the command line."""
    return {
        "bag": os.path.abspath(args.bag), "rate": float(args.rate),
        "start_offset": float(args.start_offset), "duration": float(args.duration),
        "loop": bool(args.loop), "topics": list(args.topics) or [""],
        "topic_regex": args.topic_regex, "exclude_regex": args.exclude_regex,
        "remap": list(args.remap) or [""], "include_commands": bool(args.include_commands),
        "publish_clock": args.clock is not None,
        "clock_period": float(args.clock if args.clock is not None else 0.01),
        "qos_depth": int(args.qos_depth), "wait_for_subscribers": int(args.wait_for_subscribers),
        "wait_timeout": float(args.wait_timeout), "start_delay": float(args.start_delay),
        "wait_for_acked": args.wait_for_acked, "ack_timeout": float(args.ack_timeout),
    }


def check(args) -> list[str]:
    """Open the bag and plan the replay without ROS; the plan as printable lines."""
    from delay_rl_ros.analysis.replay_schedule import (
        ReplayOptions,
        ReplaySchedule,
        left_out_commands,
        parse_remaps,
        plan_topics,
    )
    from delay_rl_ros.bag import open_bag

    try:
        options = ReplayOptions(rate=args.rate, start_offset=args.start_offset,
                                duration=args.duration, loop=args.loop,
                                topics=tuple(args.topics), topic_regex=args.topic_regex,
                                exclude_regex=args.exclude_regex,
                                remap=parse_remaps(args.remap),
                                include_commands=args.include_commands)
    except ValueError as exc:
        text = str(exc)
        for name in ("rate", "start_offset", "duration", "topic_regex", "exclude_regex",
                     "remap"):
            text = text.replace(f"parameter '{name}'", f"--{name.replace('_', '-')}")
        raise ValueError(text) from None
    with open_bag(args.bag) as reader:
        if reader.message_count == 0:
            raise ValueError(f"{reader.path}: the bag holds no messages"
                             + (" (it is cut off before the first one)" if reader.truncated
                                else ""))
        plan = plan_topics(reader.topics, options)
        commands = left_out_commands(reader.topics, options)
        if not plan:
            hint = (f"; {', '.join(commands)} left out as commands: --include-commands"
                    if commands else "")
            raise ValueError(f"{reader.path}: no recorded topic is selected (recorded: "
                             f"{', '.join(reader.topics) or 'none'}{hint})")
        schedule = ReplaySchedule(reader, options, [t.name for t in plan])
        counts = {t.name: t.count for t in plan}
        if not args.no_verify:  # read every selected message once: finds corrupt chunks
            counts = dict.fromkeys(counts, 0)
            for m in reader.messages(list(counts), schedule.begin_ns, schedule.end_ns + 1):
                counts[m.topic] += 1
        lines = [f"{reader.path}: {sum(counts.values())} messages on {len(plan)} topics, "
                 f"{schedule.span_s:.3f} s at rate {options.rate}"
                 + (" (loop)" if options.loop else "")]
        for t in plan:
            rel = sorted({str(q.get("reliability", "?")) for q in t.qos_profiles}) or ["-"]
            out = f" -> {t.out}" if t.out != t.name else ""
            lines.append(f"  {t.name}{out} [{t.type}] {counts[t.name]} messages, recorded QoS "
                         f"{'/'.join(rel)}")
        if commands:
            lines.append(f"  not replayed (commands; --include-commands to replay them): "
                         f"{', '.join(commands)}")
        for w in reader.warnings:
            print(f"warning: {w}", file=sys.stderr)
    return lines


def run(args) -> int:
    for name in ("rate", "ack_timeout"):
        if not getattr(args, name) > 0:
            raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    lines = check(args)
    if args.dry_run:
        print("\n".join(lines))
        return 0
    from delay_rl_ros.nodes import replay_node

    with tempfile.NamedTemporaryFile("w", suffix=".yaml", prefix="replay_", delete=False) as f:
        yaml.safe_dump({"replay_node": {"ros__parameters": parameters(args)}}, f)
        params_file = f.name
    try:
        return replay_node.main(["delay-rl-replay", "--ros-args", "--params-file", params_file,
                                 *args.ros_args])
    finally:
        os.unlink(params_file)
