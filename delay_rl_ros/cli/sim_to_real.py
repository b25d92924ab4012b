"""``delay-rl sim-to-real``: train on the model, deploy on an arm that differs from it (the
MuJoCo paper arm with a payload, friction, a motor lag and noisy 12-bit encoders), fine-tune
there, and compare with a policy trained on that arm itself (issue 22; docs/RESULTS.md,
"From the model to a different arm").

Examples::

    delay-rl sim-to-real --out out/sim_to_real                       # 10 policies per arm
    delay-rl sim-to-real --policies 2 --episodes 200 --fine-tune-minutes 1 --out out/s2r_small
    delay-rl sim-to-real --report-again --out out/sim_to_real        # table and plot again

Trained checkpoints are kept in OUT/checkpoints with a JSON beside each: a call with the same
--out trains only what is missing. Writes OUT/study.csv.gz (every judged and fine-tuning
episode), OUT/summary.json and OUT/sim_to_real.png, and prints the table.
"""

from __future__ import annotations

import math
from pathlib import Path

from delay_rl_ros.cli.main import UsageError, add_command


def register(subparsers) -> None:
    from delay_rl_ros.experiments.sim_to_real import GOALS, StudyPlan

    d = StudyPlan(Path("."))
    p = add_command(subparsers, "sim-to-real", "train on the model, deploy and fine-tune on "
                    "a different arm (MuJoCo), compare", __doc__)
    p.add_argument("--policies", type=int, default=d.policies,
                   help=f"policies (training seeds 0 .. N-1) per arm and protocol "
                        f"(default {d.policies})")
    p.add_argument("--goals", nargs="+", default=list(GOALS), choices=GOALS,
                   help="goal protocols (default: both)")
    p.add_argument("--method", default=d.method, help=f"learner algorithm (default {d.method})")
    p.add_argument("--episodes", type=int, default=d.episodes,
                   help=f"offline training episodes per policy (default {d.episodes})")
    p.add_argument("--fine-tune-minutes", type=float, default=d.fine_tune_minutes,
                   help=f"plant minutes of learning on the real arm (default "
                        f"{d.fine_tune_minutes:g})")
    p.add_argument("--epsilon", type=float, default=d.epsilon,
                   help=f"exploration while fine-tuning (default {d.epsilon})")
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes,
                   help=f"greedy episodes judging each policy on the real arm, the same start "
                        f"states for all (default {d.eval_episodes})")
    p.add_argument("--eval-seed", type=int, default=d.eval_seed,
                   help=f"seed of those start states and of the encoder noise "
                        f"(default {d.eval_seed})")
    p.add_argument("--delay", type=float, default=d.delay,
                   help=f"control delay, s, in training and on the real arm (default {d.delay})")
    p.add_argument("--workers", type=int, default=d.workers, help="processes (default 2)")
    p.add_argument("--out", type=Path, default=Path("out/sim_to_real"), help="output folder")
    p.add_argument("--report-again", action="store_true",
                   help="run nothing: the table and plot again from OUT/study.csv.gz")
    p.set_defaults(func=run)


def run(args) -> int:
    from delay_rl_ros.core.learning.agents import Method
    from delay_rl_ros.experiments.sim_to_real import StudyPlan, print_table, report_again, run_study

    if args.report_again:
        if not (args.out / "study.csv.gz").is_file():
            raise UsageError(f"--out {args.out}: no study.csv.gz of a study in it")
        print_table(report_again(args.out))
        return 0
    Method.parse(args.method)
    for name in ("policies", "episodes", "eval_episodes", "workers"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 1, got "
                             f"{getattr(args, name)}")
    if not (math.isfinite(args.delay) and args.delay >= 0):
        raise UsageError(f"--delay must be a finite number >= 0, got {args.delay}")
    try:
        plan = StudyPlan(args.out, args.policies, tuple(args.goals), args.episodes,
                         args.fine_tune_minutes, args.eval_episodes, args.epsilon, args.method,
                         args.delay, args.workers, args.eval_seed)
    except ValueError as e:
        raise UsageError(str(e)) from None
    summary = run_study(plan)
    print_table(summary)
    print(f"figure: {args.out / 'sim_to_real.png'}; data: {args.out / 'summary.json'}, "
          f"{args.out / 'study.csv.gz'}")
    return 0
