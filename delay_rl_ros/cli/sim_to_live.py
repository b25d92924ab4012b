"""``delay-rl sim-to-live``: measure the live loop's delay, train policies offline at it,
deploy each live greedily from the same start states, print the table and write one figure
(the main job, ``scripts/run.sh``; docs/TRAINING.md)."""

from __future__ import annotations

import math
from pathlib import Path

from delay_rl_ros.cli.main import UsageError, add_command
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY


def register(subparsers) -> None:
    p = add_command(subparsers, "sim-to-live", "measure the delay live, train offline at "
                    "it, deploy live (the main job)", __doc__)
    p.add_argument("--methods", nargs="+", default=["dSARSA(0.92)", "SARSA(0.92)"],
                   metavar="METHOD", help="methods to train and deploy "
                   "(default: dSARSA(0.92) SARSA(0.92))")
    p.add_argument("--seeds", type=int, default=1, help="policies per method (default 1)")
    p.add_argument("--first-seed", type=int, default=0,
                   help="training seed of the first policy: policies are seeds FIRST_SEED .. "
                        "FIRST_SEED+SEEDS-1, so a later session adds policies to an earlier "
                        "one's instead of repeating them (default 0)")
    p.add_argument("--runs", type=int, default=2,
                   help="each policy is the best of this many training runs, by a greedy "
                        "evaluation on other start states than the live ones (default 2)")
    p.add_argument("--train-at", nargs="+", default=["measured"],
                   choices=("measured", "median", "nominal"),
                   help="train at the measured distribution, its median only, or the nominal "
                        "injected delay (default: measured)")
    p.add_argument("--delay", type=float, default=PAPER_DELAY,
                   help=f"injected delay, s ({PAPER_DELAY})")
    p.add_argument("--jitter", type=float, default=0.0, help="± uniform jitter, s (0)")
    p.add_argument("--real-time-factor", type=float, default=1.0,
                   help="simulator speed for measuring and deploying (default 1: at 5 the "
                        "DDS transport counts 5x in sim time, docs/RESULTS.md)")
    p.add_argument("--measure-seconds", type=float, default=12.0,
                   help="wall seconds of the measuring run (default 12)")
    p.add_argument("--delay-from", type=Path, metavar="PATH",
                   help="skip measuring: the distribution of this bag or control_delay.csv")
    p.add_argument("--episodes", type=int, default=20000,
                   help="training episodes per policy (default 20000)")
    p.add_argument("--live-episodes", type=int, default=20,
                   help="live greedy episodes per policy (default 20)")
    p.add_argument("--eval-seed", type=int, default=0,
                   help="sim seed of the deployments = start states of live and offline "
                        "evaluation (default 0)")
    p.add_argument("--effective-action", choices=("measured", "median"),
                   help="the learner's effective_action, offline and live (default: the "
                        "learner's)")
    p.add_argument("--real-arm", nargs="*", default=["dSARSA(0.92)"], metavar="METHOD",
                   help="deploy these methods' policies a second time on the real arm: the "
                        "MuJoCo paper arm with a payload, friction, an 8 ms motor and noisy "
                        "12-bit encoders (core.plants.REAL_ARM), to show the model-to-arm gap "
                        "(default: dSARSA(0.92); none: --real-arm with no method)")
    p.add_argument("--goal", choices=("hold", "absorbing"), default="hold",
                   help="goal protocol, offline and live (the learner's end_on_goal): hold = "
                        "+100 per step in the goal region, absorbing = reaching it ends the "
                        "episode (default hold)")
    p.add_argument("--workers", type=int, default=2, help="training processes (default 2)")
    p.add_argument("--out", type=Path, default=Path("out/sim_to_live"), help="output folder")
    p.add_argument("--report-again", action="store_true",
                   help="run nothing live: rebuild the report of the session in --out "
                        "(offline evaluations re-run from its checkpoints)")
    p.set_defaults(func=run)


def run(args) -> int:
    from delay_rl_ros.core.learning.agents import Method
    from delay_rl_ros.experiments.sim_to_live import Plan, report_again, run_session

    if args.report_again:
        if not (args.out / "summary.json").is_file():
            raise UsageError(f"--out {args.out}: no summary.json of a session in it")
        report_again(args.out)
        return 0

    for m in args.methods:
        Method.parse(m)
    for m in args.real_arm:
        if m not in args.methods:
            raise UsageError(f"--real-arm {m!r} is not one of --methods "
                             f"({', '.join(args.methods)})")
    for name in ("seeds", "runs", "episodes", "live_episodes", "workers"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 1, got "
                             f"{getattr(args, name)}")
    if args.first_seed < 0:
        raise UsageError(f"--first-seed must be >= 0, got {args.first_seed}")
    for name in ("delay", "jitter"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v >= 0):
            raise UsageError(f"--{name} must be a finite number >= 0, got {v}")
    if not args.real_time_factor > 0:
        raise UsageError(f"--real-time-factor must be > 0, got {args.real_time_factor}")
    if not args.measure_seconds > 0:
        raise UsageError(f"--measure-seconds must be > 0, got {args.measure_seconds}")
    plan = Plan(args.out, tuple(args.methods), args.seeds, tuple(args.train_at), args.delay,
                args.jitter, args.real_time_factor, args.measure_seconds, args.episodes,
                args.live_episodes, args.eval_seed, args.workers, args.effective_action,
                args.delay_from, runs=args.runs, first_seed=args.first_seed,
                real_arm=tuple(args.real_arm),
                params={"end_on_goal": True} if args.goal == "absorbing" else {})
    run_session(plan)
    print(f"figure: {args.out / 'sim_to_live.png'}; data: {args.out / 'summary.json'}, "
          f"{args.out / 'deployments.csv'}")
    return 0
