"""``delay-rl learn-from-bag BAG --out CKPT``: learn offline from a recorded run, no ROS.

Rebuilds the live learner's steps from the bag (``joint_states``, the learner's commands matched
by stamp, the actuation echoes) and feeds them to the same LiveLearner/TDAgent the
``learner_node`` runs, call for call (``delay_rl_ros.analysis.learn_from_bag``). The learner
parameters are the node's: defaults, then ``--params-file`` (a learner_node YAML), then
``--algorithm`` and ``--param NAME=VALUE``. The checkpoint is what the node writes; start a node
from it with ``learner_node --ros-args -p checkpoint:=CKPT``. With the parameters of the
recorded run and a complete bag, the weights equal those the live learner saved.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from delay_rl_ros.cli.main import add_command


def register(subparsers) -> None:
    p = add_command(subparsers, "learn-from-bag", "learn offline from a recorded run", __doc__)
    p.add_argument("bag", metavar="BAG", help="bag folder or .mcap/.db3 file")
    p.add_argument("--out", required=True, type=Path, metavar="CKPT",
                   help="checkpoint file to write")
    p.add_argument("--algorithm", help="learner algorithm, e.g. 'dSARSA(0.92)' (default: the "
                                       "params file's or the node's)")
    p.add_argument("--params-file", type=Path, metavar="YAML",
                   help="the learner's parameters file, the one learner_node is given "
                        "(/**: ros__parameters: ...)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a learner_node parameter (repeatable), e.g. --param alpha=0.2")
    p.add_argument("--resume", type=Path, metavar="CKPT",
                   help="start from this checkpoint instead of zero weights")
    p.add_argument("--trust-pickle", action="store_true",
                   help="also read an old pickle checkpoint (--resume): a pickle can run any "
                        "code when loaded, so only one you wrote yourself (docs/RELIABILITY.md)")
    p.add_argument("--joint-states-topic", default="/joint_states", metavar="TOPIC",
                   help="the recorded sensor_msgs/JointState topic (default %(default)s)")
    p.add_argument("--command-topic", default=None, metavar="TOPIC",
                   help="the learner's commands (default: /command_undelayed if recorded, "
                        "else /command)")
    p.add_argument("--echo-topic", default="/actuation_echo", metavar="TOPIC",
                   help="the recorded sensor_msgs/TimeReference actuation echoes (default "
                        "%(default)s)")
    p.add_argument("--event-order", choices=("stamp", "log"), default="stamp",
                   help="merge echoes and states on plant stamps (default) or on the "
                        "recorder's receive times")
    p.add_argument("--no-align-episodes", action="store_true",
                   help="end episodes by the learner's own count only, not where the "
                        "recorded learner/episode_return says the live learner ended them")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from delay_rl_ros.analysis import RunTopics
    from delay_rl_ros.analysis.learn_from_bag import learn_from_bag
    from delay_rl_ros.core.live.learner_parameters import (
        command_line_overrides,
        load_learner_parameters,
    )

    overrides = command_line_overrides(args.algorithm, args.param)
    params, warnings = load_learner_parameters(args.params_file, overrides)
    if args.out.is_dir():
        raise ValueError(f"--out {args.out}: is a folder, give a checkpoint file name")
    if args.resume is not None and not args.resume.is_file():
        raise ValueError(f"--resume {args.resume}: no such checkpoint file")
    topics = RunTopics(joint_states=args.joint_states_topic, command=args.command_topic,
                       echo=args.echo_topic)
    try:
        _learner, report = learn_from_bag(args.bag, params, args.out, resume=args.resume,
                                          topics=topics, order=args.event_order,
                                          align_episodes=not args.no_align_episodes,
                                          trust_pickle=args.trust_pickle or None)
    except OSError as exc:
        raise ValueError(f"--out {args.out}: {exc.strerror or exc}") from None
    report.warnings[:0] = warnings
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        print("\n".join(report.lines()))
        print(f"checkpoint: {args.out} (start a learner from it: learner_node --ros-args "
              f"-p checkpoint:={args.out})")
    for w in report.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0
