"""``delay-rl train arm``: train the live learner's Q offline on the simulated arm at a measured
delay, and write a checkpoint that ``learner_node checkpoint:=``, ``bringup --checkpoint`` and
``learn-from-bag --resume`` continue from (docs/TRAINING.md).

Examples::

    delay-rl train arm --delay-from out/bringup/control_delay.csv --out out/arm.ckpt
    delay-rl train arm --method 'SARSA(0.92)+aug' --delay 0.037 --jitter 0.005 --runs 4 \\
        --episodes 20000 --out out/aug.ckpt
    delay-rl train arm --runs 32 --backend ray --address 10.0.0.5:6379 --out out/arm.ckpt
    delay-rl train arm --plant mujoco --model vertical_two_link_arm.xml --randomize \
        --out out/vertical.ckpt

--plant mujoco trains on a MuJoCo model (MJCF or URDF; a shipped model by name): its joints,
torque limits, joint ranges and 'goal'/'home' keyframes make the arm description (goal pose,
goal region, starts), --description YAML changes it. --randomize draws the reality knobs
(mass, damping, friction, armature, motor lag) per episode from the description's ranges.

Several runs go in parallel on a local process pool, or as Ray tasks with --backend ray
(docs/CLUSTER.md): the same seeds give the same weights, the same kept run and the same report
on either. On Ray the progress bar moves per finished run (a Ray task cannot stream its
chunks), and Ctrl-C or SIGTERM keeps the runs finished so far but drops those in flight; on the
local pool every run stops at its next chunk and is evaluated. Exit 130 (SIGINT) or 143
(SIGTERM) when interrupted, with the best checkpoint so far.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from delay_rl_ros.cli.experiment import add_backend_options, backend_spec
from delay_rl_ros.cli.main import UsageError, add_command, words_stream
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY


def register(subparsers) -> None:
    p = add_command(subparsers, "train", "train a policy offline (simulated arm) into a "
                    "checkpoint the live learner loads", __doc__)
    sub = p.add_subparsers(dest="task", metavar="TASK", required=True)
    a = add_command(sub, "arm", "the two-link arm of Sec. IV-B with the learner's Q layout",
                    __doc__)
    _add_learner_options(a)
    _add_training_options(a)
    _add_plant_options(a)
    a.add_argument("--out", type=Path, required=True, metavar="CKPT",
                   help="checkpoint file to write (the best run)")
    a.add_argument("--json", action="store_true", help="print the report as JSON")
    a.add_argument("--no-progress", action="store_true",
                   help="no progress bar (on --backend ray it moves per finished run)")
    add_backend_options(a, resume=False)
    a.set_defaults(func=run)


def _add_learner_options(a) -> None:
    """``train arm``: the learner trained and the delay it trains under."""
    a.add_argument("--method", help="learner algorithm, e.g. 'dSARSA(0.92)', 'SARSA(0.92)+aug'"
                                    " (default: the params file's or the node's)")
    a.add_argument("--params-file", type=Path, metavar="YAML",
                   help="the learner's parameters file, the one learner_node is given "
                        "(/**: ros__parameters: ...), e.g. config/learner_node.yaml: the "
                        "checkpoint records what it fixes; another node's file is refused")
    a.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a learner_node parameter (repeatable), e.g. --param alpha=0.2")
    a.add_argument("--delay", type=float, help="constant control delay, s (default 0.037 "
                   "unless --delay-from)")
    a.add_argument("--jitter", type=float, default=0.0,
                   help="± uniform jitter on --delay, s (default 0)")
    a.add_argument("--delay-from", type=Path, metavar="PATH",
                   help="draw every command's delay from a measured distribution: a bag "
                        "(actuation echoes, else the learner's estimates), bringup's "
                        "control_delay.csv, or a 'delay-rl identify --json' report (.json)")
    a.add_argument("--effective-action", choices=("measured", "median"),
                   help="the learner's effective_action for training (default: the params')")


def _add_training_options(a) -> None:
    """``train arm``: how long, how many seeds, how evaluated, the goal protocol."""
    a.add_argument("--episodes", type=int, default=20000,
                   help="training episodes per run (default 20000 = 1.2M steps)")
    a.add_argument("--runs", type=int, default=1,
                   help="seeds to train; the best by greedy evaluation is kept (default 1)")
    a.add_argument("--workers", type=int, default=None,
                   help="runs trained in parallel (default: min(runs, CPUs)); --backend ray: "
                        "CPUs of the local Ray instance, or at most N tasks at once on a "
                        "cluster (--address; default: all the cluster schedules)")
    a.add_argument("--seed", type=int, default=0, help="seed of the first run (default 0)")
    a.add_argument("--eval-episodes", type=int, default=100,
                   help="greedy evaluation episodes per run (default 100)")
    a.add_argument("--eval-seed", type=int, default=0,
                   help="the evaluation starts are those of sim_node with this seed (default 0)")
    a.add_argument("--goal", choices=("hold", "absorbing"),  # two_link_arm.GOAL_PROTOCOLS
                   help="goal protocol: hold (+100 per step in the goal region, episodes end by "
                        "time) or absorbing (+100 on reaching it ends the episode as terminal); "
                        "the learner's end_on_goal, default from the parameters (hold). Deploy "
                        "with the same end_on_goal")
    a.add_argument("--table-size", type=int,
                   help="tile-coding hash table size (the learner's table_size parameter)")


def _add_plant_options(a) -> None:
    """``train arm``: the plant trained on and the arm it describes."""
    a.add_argument("--plant", choices=("analytic", "mujoco"), default="analytic",
                   help="the plant trained on: analytic (the paper's arm, jitted; default) or "
                        "mujoco (--model)")
    a.add_argument("--model", metavar="FILE", default="",
                   help="--plant mujoco: MJCF or URDF file, or a shipped model's name "
                        "(default two_link_arm.xml, the paper's arm)")
    a.add_argument("--joints", nargs="+", metavar="J", default=[],
                   help="--plant mujoco: the joints to actuate (default: all the model's)")
    a.add_argument("--description", type=Path, metavar="YAML",
                   help="arm description file (arm_description: joints, torque grid, ranges, "
                        "goal pose and region, starts, randomization ranges; "
                        "docs/TRAINING.md); its keys override the model's or the paper's")
    a.add_argument("--randomize", action="store_true",
                   help="domain randomization: each episode draws the reality knobs from the "
                        "description's randomize ranges (seeded)")


def resolve_delays(args):
    """The delay distribution from --delay/--jitter or --delay-from (one-line errors)."""
    from delay_rl_ros.experiments.delays import constant_delay, delays_from

    if args.delay_from is not None:
        if args.delay is not None or args.jitter:
            raise UsageError("give either --delay-from or --delay/--jitter, not both")
        return delays_from(args.delay_from)
    return constant_delay(PAPER_DELAY if args.delay is None else args.delay, args.jitter)


def arm_description(args, params: dict):
    """The arm trained on: None (the paper's arm as the parameters set it up), or the
    MuJoCo model's with --description's keys over it (one-line errors)."""
    from delay_rl_ros.core.arm.arm_description import ArmDescription

    if args.plant == "analytic" and (args.model or args.joints):
        raise UsageError("--model and --joints are for --plant mujoco")
    base = None
    try:
        if args.plant == "mujoco":
            from delay_rl_ros.core.plants import make_engine

            engine = make_engine("mujoco", args.model, tuple(args.joints),
                                 hold=_held_joints(args.description))
            base = ArmDescription.from_engine(engine, torque_steps=params["torque_steps"])
        elif args.description is not None:
            base = ArmDescription.from_learner_parameters(params)
        if args.description is not None:
            base = ArmDescription.from_yaml(args.description, base)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return base


def _held_joints(description):
    """The ``hold`` section of a --description YAML (None: none): the model's engine needs it
    before the description is read over it, to know which of its joints are learned."""
    from delay_rl_ros.core.plants.hold import HoldSpec
    from delay_rl_ros.core.validation import read_yaml

    if description is None:
        return None
    data = read_yaml(Path(description), f"arm description {description}")
    section = data.get("arm_description") if isinstance(data, dict) else None
    hold = section.get("hold") if isinstance(section, dict) else None
    return HoldSpec.from_dict(hold) if hold else None


def _plain_arm(spec) -> bool:
    """Whether the learner parameters alone give the arm's tiles (else the checkpoint does)."""
    from delay_rl_ros.core.live.checkpoint import same_layout
    from delay_rl_ros.core.live.learner_parameters import LearnerParameters

    params = spec.learner_params()
    return same_layout(spec.arm(params), LearnerParameters.from_dict(params).arm())


def learner_params(args) -> dict:
    from delay_rl_ros.core.learning.agents import Method
    from delay_rl_ros.core.live.learner_parameters import (
        command_line_overrides,
        load_learner_parameters,
    )

    if args.method:
        try:
            Method.parse(args.method)
        except ValueError as exc:
            raise UsageError(f"--method: {exc}") from None
    overrides = command_line_overrides(args.method, args.param)
    if args.table_size is not None:
        if args.table_size < 1:
            raise UsageError(f"--table-size must be >= 1, got {args.table_size}")
        overrides["table_size"] = args.table_size
    if args.effective_action:
        overrides["effective_action"] = args.effective_action
    if args.goal:
        overrides["end_on_goal"] = args.goal == "absorbing"
    params, warnings = load_learner_parameters(args.params_file, overrides)
    for w in warnings:
        print(f"warning: {w}", file=words_stream(args.json))
    try:
        Method.parse(params["algorithm"])
    except ValueError as exc:
        raise UsageError(f"--method: {exc}") from None
    from delay_rl_ros.core.live.learner_parameters import build_learner

    build_learner(params | {"table_size": 2**10})  # every other parameter checked, cheaply
    return params


def run(args) -> int:
    """Train, print the report; 0, 1 (a run or the backend failed), 128 + signal (stopped).
    With --json the report is all of stdout; the words go to stderr."""
    import sys
    import time

    from delay_rl_ros.experiments.backends import BackendError
    from delay_rl_ros.experiments.train import TrainRunError, train

    params, delays, description, spec, workers, backend = _checked_spec(args)
    deploy_with = _announce(args, params, delays, description, spec, backend)
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {args.out}: {exc.strerror}") from None
    started = time.time()
    try:
        outcome = train(spec, args.runs, workers, args.out, progress_bar=not args.no_progress,
                        backend=backend)
    except (TrainRunError, BackendError) as exc:
        written = args.out.exists() and args.out.stat().st_mtime >= started - 1
        kept = f"; the best finished run so far is in {args.out}" if written else ""
        print(f"delay-rl train: error: {exc}{kept}", file=sys.stderr)
        return 1
    return _report(args, params, delays, spec, backend, outcome, deploy_with)


def _checked_spec(args):
    """The training spec from the arguments, every usage error raised before anything runs;
    with the worker count and the backend."""
    from delay_rl_ros.experiments.train import TrainSpec

    if args.out.is_dir():
        raise UsageError(f"--out {args.out}: is a folder, give a checkpoint file name")
    if args.delay_from is not None and args.out.exists() and \
            args.out.resolve() == args.delay_from.resolve():
        raise UsageError(f"--out {args.out}: is the --delay-from input")
    params = learner_params(args)
    delays = resolve_delays(args)
    description = arm_description(args, params)
    spec = TrainSpec(params, delays, args.episodes, args.seed, args.eval_episodes,
                     args.eval_seed, plant=args.plant, model=args.model,
                     joints=tuple(args.joints), description=description,
                     randomize=args.randomize)
    if description is not None:
        from delay_rl_ros.core.live.learner_parameters import build_learner
        from delay_rl_ros.experiments.train import check_layout

        try:
            check_layout(build_learner(spec.typed_parameters(
                spec.learner_params() | {"table_size": 2**10})), description)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.runs < 1:
        raise UsageError(f"--runs must be >= 1, got {args.runs}")
    if args.workers is not None and args.workers < 0:  # 0: the default, as before
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    workers = args.workers or min(args.runs, os.cpu_count() or 1)
    backend = backend_spec(args, workers)
    return params, delays, description, spec, workers, backend


def _announce(args, params, delays, description, spec, backend) -> dict | None:
    """Say what is trained (to the words stream); the learner parameters to deploy with, or
    None for the plain analytic arm."""
    where = f" on {backend.describe()}" if backend.name == "ray" else ""
    words = words_stream(args.json)
    print(f"{params['algorithm']}: {delays.describe()}; effective_action "
          f"{params['effective_action']}; {args.runs} run(s) x {args.episodes} episodes{where}",
          file=words)
    deploy_with = None
    if args.plant != "analytic" or args.randomize or description is not None:
        arm = spec.arm(spec.learner_params())
        deploy_with = arm.learner_overrides()
        if not _plain_arm(spec):
            deploy_with["arm_description"] = str(args.out)  # the checkpoint records its arm
        print(f"plant {args.plant} {args.model}{' randomized' if args.randomize else ''}; "
              f"goal pose {[round(g, 4) for g in arm.goal_pose]}; deploy with the learner "
              f"parameters {json.dumps(deploy_with)}", file=words)
    return deploy_with


def _report(args, params, delays, spec, backend, outcome, deploy_with) -> int:
    """The report (JSON or a table), what was kept; the exit code."""
    import signal

    words = words_stream(args.json)
    report = {"method": params["algorithm"], "delay": delays.as_dict(),
              "plant": args.plant, "model": args.model, "randomize": args.randomize,
              "effective_action": params["effective_action"],
              "runs": [r.as_dict() for r in outcome.results],
              "best_run": outcome.best.run if outcome.best else None,
              "checkpoint": str(args.out) if outcome.best else None,
              "interrupted": outcome.interrupted, "deploy_learner_parameters": deploy_with,
              "tasks_per_node": outcome.tasks_per_node}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{'run':>3} {'seed':>10} {'episodes':>8} {'train s':>7} {'steps/s':>8} "
              f"{'last 10%':>8} {'greedy':>7} {'goal %':>6}")
        for r in outcome.results:
            mark = " *" if outcome.best is r else ""
            print(f"{r.run:3d} {r.seed:10d} {r.episodes:8d} {r.train_seconds:7.1f} "
                  f"{r.steps_per_second:8.0f} {r.final_mean:8.1f} {r.eval_mean:7.1f} "
                  f"{100 * r.eval_goal_fraction:6.0f}{mark}")
        arm = spec.arm(spec.learner_params())
        starts = ("sim_node" if arm.start_low == (-math.pi,) * 2
                  and arm.start_high == (math.pi,) * 2 else "the description's")
        if backend.name == "ray":
            print("runs per node: " + ", ".join(f"{node} {n}" for node, n in
                                                 sorted(outcome.tasks_per_node.items())))
        print(f"greedy: mean return over {spec.eval_episodes} evaluation episodes (ε = 0, "
              f"{starts} seed {spec.eval_seed} starts); * = kept")
    stopped = 128 + (outcome.signum or signal.SIGINT)
    if outcome.best is None:
        print("interrupted before any run finished: no checkpoint written", file=words)
        return stopped
    if outcome.interrupted and backend.name == "ray":
        print("interrupted: the runs in flight on Ray were dropped; the best finished run is "
              "kept", file=words)
    elif outcome.interrupted:
        print("interrupted: the runs stopped early (episodes above); the best so far is kept",
              file=words)
    print(f"checkpoint: {args.out} (run {outcome.best.run}; live: delay-rl bringup "
          f"--checkpoint {args.out} --no-train)", file=words)
    return stopped if outcome.interrupted else 0
