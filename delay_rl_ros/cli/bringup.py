"""``delay-rl bringup``: the closed loop (sim → learner → delay → sim) as separate processes.

Starts the installed executables with the parameters in config/, on an isolated DDS domain by
default, waits for discovery, prints a live one-line status, stops every process cleanly on
Ctrl-C or at the end, and writes the episode returns and the measured delay (CSV + PNG).
With ``--checkpoint CKPT --no-train`` it deploys a trained policy greedily (ε = 0, no updates)
and reports per episode the return and the steps in the goal region. A ``train arm`` checkpoint
brings the learner parameters it was trained with (arm, goal pose, tile coding) and, trained on
a MuJoCo model, the sim's plant, model and start distribution.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from delay_rl_ros.bringup import (
    run_loop,
    write_results,
)
from delay_rl_ros.cli.main import UsageError
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY
from delay_rl_ros.graph import closed_loop_graph, share_dir
from delay_rl_ros.view.channels import DEFAULT_HOST, DEFAULT_PORT, FOXGLOVE_LAYOUT


def register(subparsers) -> None:
    p = subparsers.add_parser("bringup", help="run the live closed loop over DDS",
                              description=__doc__)
    p.add_argument("--delay", type=float, default=PAPER_DELAY,
                   help=f"command-path delay, s (default {PAPER_DELAY})")
    p.add_argument("--jitter", type=float, default=0.0, help="± uniform jitter, s")
    p.add_argument("--equalize", default="off", metavar="D|pNN",
                   help="hold each command to its state's stamp + D (a play-back buffer in "
                        "the delay node): a fixed D in seconds (0.05; the learner is told "
                        "τ = D/h), or pNN (p90, p99) for D = that quantile of the measured "
                        "delay, adapted slowly (the learner takes τ from the echoed median); "
                        "off (default)")
    p.add_argument("--duration", type=float, default=60.0, help="wall-clock seconds to run")
    p.add_argument("--episodes", type=int,
                   help="stop after this many episodes (or --duration, whichever is first)")
    p.add_argument("--real-time-factor", type=float, default=1.0,
                   help="> 1 runs the simulator faster than real time (sim time, /clock)")
    p.add_argument("--algorithm", default="dSARSA(0.92)", help="learner algorithm")
    p.add_argument("--record", metavar="BAG", help="record every topic to this bag folder, "
                   "complete from the first state (learn-from-bag can reproduce the run)")
    p.add_argument("--checkpoint", metavar="CKPT", type=Path,
                   help="the learner resumes from this file if it exists and saves to it "
                        "(with --no-train: loads it, never writes it)")
    p.add_argument("--no-train", action="store_true",
                   help="greedy policy (ε = 0), no updates: evaluate a trained checkpoint")
    p.add_argument("--epsilon", type=float, help="the learner's ε while training")
    p.add_argument("--effective-action", choices=("measured", "median"),
                   help="the learner's effective_action (default: config/learner_node.yaml)")
    p.add_argument("--seed", type=int, default=-1, help="seed of every node (-1: random); "
                   "the sim's start states follow it")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: a random one)")
    p.add_argument("--out", type=Path, default=Path("out/bringup"), help="output folder")
    p.add_argument("--foxglove", nargs="?", type=int, const=DEFAULT_PORT, metavar="PORT",
                   help="also serve the live loop to Foxglove/Lichtblick on ws://HOST:PORT "
                        f"(default port {DEFAULT_PORT}; README: opening the layout)")
    p.add_argument("--foxglove-host", default=DEFAULT_HOST, metavar="ADDR",
                   help=f"address the Foxglove view listens on (default {DEFAULT_HOST}, this "
                        "machine only; 0.0.0.0 shows the loop to the whole network)")
    p.add_argument("--discovery-timeout", type=float, default=30.0,
                   help="seconds to wait for the loop to close")
    p.set_defaults(func=run)


def checkpoint_deployment(args) -> tuple[dict, dict]:
    """A ``train arm`` checkpoint's learner and sim parameters (``deployment_parameters``: the
    arm, goal pose, tile coding it was trained with; its MuJoCo plant and start distribution);
    nothing for a new or unreadable file (the learner node reports that one)."""
    from delay_rl_ros.core.live.checkpoint import deployment_parameters, load_checkpoint

    if not args.checkpoint or not args.checkpoint.is_file():
        return {}, {}
    try:
        return deployment_parameters(load_checkpoint(args.checkpoint), args.checkpoint)
    except ValueError:
        return {}, {}


def learner_overrides(args) -> dict:
    """The learner parameters bringup's options set (checkpoint, train, ε, effective action)."""
    learner: dict = {}
    if args.checkpoint:
        if args.no_train and not args.checkpoint.is_file():
            raise UsageError(f"--checkpoint {args.checkpoint}: no such file (--no-train "
                             "evaluates an existing checkpoint)")
        learner |= checkpoint_deployment(args)[0]
        learner["checkpoint"] = str(args.checkpoint.resolve())
    if args.no_train:
        learner["train"] = False
    if args.epsilon is not None:
        if not (math.isfinite(args.epsilon) and 0 <= args.epsilon <= 1):
            raise UsageError(f"--epsilon must be in [0, 1], got {args.epsilon}")
        learner["epsilon"] = float(args.epsilon)
    if getattr(args, "effective_action", None):
        learner["effective_action"] = args.effective_action
    return learner


def foxglove_parameters(args) -> dict | None:
    """The foxglove_node's parameters from ``--foxglove [PORT]`` / ``--foxglove-host``."""
    if args.foxglove is None:
        if args.foxglove_host != DEFAULT_HOST:
            raise UsageError("--foxglove-host needs --foxglove")
        return None
    if not 0 <= args.foxglove <= 65535:
        raise UsageError(f"--foxglove PORT must be in [0, 65535], got {args.foxglove}")
    if not args.foxglove_host:
        raise UsageError("--foxglove-host must not be empty")
    return {"port": args.foxglove, "host": args.foxglove_host}


def run(args) -> int:
    if args.duration <= 0:
        raise UsageError(f"--duration must be > 0, got {args.duration}")
    if args.episodes is not None and args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    graph = closed_loop_graph(args.delay, args.jitter, args.real_time_factor, args.algorithm,
                              args.record, args.seed, learner_parameters=learner_overrides(args),
                              sim_parameters=checkpoint_deployment(args)[1],
                              monitors=1,  # the Monitor reads states and echoes
                              foxglove=foxglove_parameters(args), equalize=args.equalize)
    from delay_rl_ros.core.learning.agents import Method

    Method.parse(args.algorithm)  # one-line error for a bad name before anything starts
    try:
        (args.out / "logs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {args.out}: {exc.strerror}") from exc
    if args.foxglove is not None:
        layout = share_dir("layouts") / FOXGLOVE_LAYOUT
        print(f"Foxglove view: ws://{args.foxglove_host}:{args.foxglove} (layout: {layout})")
    loop = run_loop(graph, args.out, duration=args.duration, episodes=args.episodes,
                    domain_id=args.domain_id, discovery_timeout=args.discovery_timeout,
                    record=bool(args.record))
    print(write_results(args.out, loop.monitor))
    if loop.died:
        print(f"error: {', '.join(loop.died)} died during the run (logs: {args.out / 'logs'})",
              file=sys.stderr)
        return 1
    return 0 if loop.stopped_by is None else 128 + loop.stopped_by
