"""``delay-rl experiment``: the paper's offline experiments (Fig. 3, 4, 6, 7 and beyond), no ROS.

  delay-rl experiment wmaze --figure 3|4 [options]          large W-maze (Sec. IV-A)
  delay-rl experiment arm --figure 6|7|jitter|delay1.5 ...  two-link arm (Sec. IV-B)
  delay-rl experiment plot out/fig7.csv                     re-plot / summarize a CSV
  delay-rl experiment compare a/fig7.csv b/fig7.csv         block-wise Welch tests, panels
  delay-rl experiment runs out/fig7.csv                     the CSV's compact per-run file
  delay-rl experiment recompute docs/results/runs --out D   RESULTS.md's numbers from it

Runs go in parallel over all cores; rows are appended to OUT/figN.csv as each run finishes, so
Ctrl-C (exit 130) or SIGTERM (exit 143) keeps the finished runs (--resume continues). A complete
experiment also writes OUT/figN.png and OUT/figN.json and prints a summary and a timing line;
every one (also an interrupted one) writes OUT/figN_runs.npz, each run's curve per 100 episodes,
its final and census (docs/EXPERIMENTS.md, "Per-run data").
--backend ray [--address HOST:PORT] runs every run as a Ray task (docs/CLUSTER.md).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import types
from pathlib import Path

from delay_rl_ros.cli.experiment_csv import add_compare, add_plot, add_runs
from delay_rl_ros.cli.main import add_command
from delay_rl_ros.experiments.specs import ARM_FIGURES, PRESETS, WMAZE_FIGURES, build_config


class OneLineParser(argparse.ArgumentParser):
    """Errors as one line (``prog: error: message``, exit 2) instead of usage + message."""

    def error(self, message: str):  # noqa: D102 - argparse API
        _one_line_error(self, message)

    def parse_known_args(self, args=None, namespace=None):
        ns, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns, extras


def _one_line_error(parser: argparse.ArgumentParser, message: str):
    print(f"{parser.prog}: error: {message} (see --help)", file=sys.stderr)
    sys.exit(2)


def _preset_help(figure: str, key: str) -> str:
    full = PRESETS[figure]["full"].get(key)
    quick = PRESETS[figure]["quick"].get(key)
    return f"{full} (quick: {quick})"


def _common(p: argparse.ArgumentParser, figures: tuple[str, ...]) -> None:
    p.add_argument("--figure", required=True, metavar="ID",
                   help=f"figure to run: {', '.join(figures)}")
    p.add_argument("--methods", nargs="+", metavar="M",
                   help="methods by the paper's names, e.g. 'dSARSA(0.8)' 'Q(0.8)' "
                        "(default: the figure's)")
    p.add_argument("--runs", type=int, metavar="N", help="runs per setting (default: the "
                   "figure's: 20, Fig. 7 60)")
    p.add_argument("--alphas", nargs="+", type=float, metavar="A",
                   help="learning rates α (Fig. 3: the sweep, default 0.005 … 1, 8 values; "
                        "Fig. 4: one, or one per method; arm: default 0.4)")
    p.add_argument("--delay", nargs="+", type=float, metavar="TAU", dest="delays",
                   help="control delay(s) in time steps τ_d (default: the figure's)")
    p.add_argument("--seed", type=int, default=0, help="base seed; each run's seed is derived "
                   "from it and the run's identity (default 0)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes (default: all cores); --backend ray: CPUs of the "
                        "local Ray instance, or at most N tasks at once on a cluster "
                        "(--address; default: all the cluster schedules)")
    p.add_argument("--out", type=Path, default=Path("out"), metavar="DIR",
                   help="output folder for figN.csv/png/json (default out/)")
    p.add_argument("--quick", action="store_true",
                   help="small preset (seconds): for tests and the README")
    add_backend_options(p)
    p.set_defaults(func=run)


def add_backend_options(p: argparse.ArgumentParser, resume: bool = True) -> None:
    """--backend, --address and (``resume``) --resume: also used by ``delay-rl sweep`` and,
    without --resume (it writes no CSV to continue), by ``delay-rl train``."""
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="where runs execute: 'local' process pool (default) or 'ray' (one Ray "
                        "task per run; see docs/CLUSTER.md)")
    p.add_argument("--address", metavar="ADDR",
                   help="--backend ray: join the Ray cluster at HOST:PORT (what 'ray start "
                        "--head' prints) or 'auto'; without it a local Ray instance with "
                        "--workers CPUs is started")
    if not resume:
        return
    p.add_argument("--resume", action="store_true",
                   help="keep the runs already in OUT's CSV (an interrupted call with the "
                        "same options) and run only the missing ones")


def backend_spec(args, workers: int):
    """The BackendSpec of the parsed options (``--workers`` caps tasks on a cluster).

    ``--backend ray`` without ``--address`` joins the cluster in ``RAY_ADDRESS`` when that is
    set (as Ray's own tools do: a job submitted to a cluster gets it), checked like --address.
    """
    from delay_rl_ros.experiments.backends import BackendSpec, check_reachable

    if args.address and args.backend != "ray":
        raise ValueError("--address needs --backend ray")
    address = args.address
    if args.backend == "ray" and not address and os.environ.get("RAY_ADDRESS", "").strip():
        address = os.environ["RAY_ADDRESS"].strip()
        check_reachable(address, what="RAY_ADDRESS")
    if args.backend == "ray" and address:
        workers = args.workers or 0
    return BackendSpec(args.backend, workers, address)


def _add_wmaze(sub) -> None:
    """``experiment wmaze``: the large W-maze (Fig. 3 and 4)."""
    w = sub.add_parser("wmaze", help="large W-maze: Fig. 3 (α sweep) and Fig. 4 (curves)",
                       description="Large W-maze, integer delay (Sec. IV-A, Fig. 3 and 4).")
    _common(w, WMAZE_FIGURES)
    w.add_argument("--steps", type=int, metavar="N",
                   help=f"learning steps per run (default {_preset_help('3', 'steps')})")
    w.add_argument("--eval-every", type=int, default=10_000, metavar="N",
                   help="learning steps between greedy evaluations (default 10000)")


def _add_arm(sub) -> None:
    """``experiment arm``: the two-link arm (Fig. 6, 7, jitter, delay1.5)."""
    a = sub.add_parser("arm", help="two-link arm: Fig. 6, 7, jitter, delay1.5",
                       description="Two-link manipulator, fractional delay (Sec. IV-B). "
                                   "Figures: 6 (SARSA(λ) at τ_d = 0 … 1), 7 (dSARSA(λ) vs "
                                   "augmented-state SARSA(λ) at τ_d = 0.74), jitter (τ_d = 0.74 "
                                   "± 10 ms uniform: measured vs constant-τ effective action), "
                                   "delay1.5 (τ_d = 1.5).")
    _common(a, ARM_FIGURES)
    a.add_argument("--episodes", type=int, metavar="N",
                   help=f"3 s episodes per run (default {_preset_help('7', 'episodes')})")
    a.add_argument("--jitter", type=float, metavar="S",
                   help="half-width of the uniform delay jitter in seconds (default 0; "
                        "figure jitter: 0.01)")
    a.add_argument("--effective", nargs="+", choices=("measured", "constant"), metavar="MODE",
                   help="effective action of delay-aware methods: 'measured' (exact "
                        "time-weighted mean of the applied torques) and/or 'constant' (eq. 9 "
                        "with the nominal τ) (default measured; figure jitter: both)")
    a.add_argument("--state-widths", choices=("pi", "paper"), default="pi",
                   help="state tile widths: pi = π/10 rad, π rad/s (the group's later code); "
                        "paper = 1/12 rad, 1/6 rad/s (the text) (default pi)")
    a.add_argument("--goal", choices=("hold", "absorbing"), default="hold",
                   help="goal protocol: hold = +100 per step in the goal region, 3 s episodes; "
                        "absorbing = +100 on reaching it, the episode ends there as terminal "
                        "(default hold)")
    a.add_argument("--table-size", type=int, default=2**22, metavar="N",
                   help="weights in the tile-coding hash table, a power of two "
                        "(default 4194304 = 2^22)")
    a.add_argument("--smooth", type=int, default=0, metavar="N",
                   help="moving-average window of the plotted curves in episodes "
                        "(default: episodes/20, at most 100)")
    a.add_argument("--plant", choices=("analytic", "mujoco"), default="analytic",
                   help="plant engine: analytic (the jitted paper's arm, default) or mujoco "
                        "(--model; stepped by core/runs/plant_arm.py as train arm is)")
    a.add_argument("--model", default="", metavar="FILE",
                   help="--plant mujoco: a two-joint MJCF/URDF or a shipped model's name "
                        "(default two_link_arm.xml, the paper's arm)")
    a.add_argument("--randomize", action="store_true",
                   help="domain randomization: every episode draws the plant's knobs from the "
                        "arm description's ranges")


def _add_recompute(sub) -> None:
    """``experiment recompute``: recomputing RESULTS.md from per-run data."""
    rc = sub.add_parser("recompute", help="recompute RESULTS.md's tables and figures from "
                                          "committed per-run data",
                        description="Recompute the tables and figures of docs/RESULTS.md from "
                                    "the per-run files a manifest lists (docs/results/runs/"
                                    "manifest.json); lists the entries without per-run data.")
    rc.add_argument("manifest", type=Path, nargs="?", default=Path("docs/results/runs"),
                    help="a manifest.json or the folder holding it (default docs/results/runs)")
    rc.add_argument("--out", type=Path, default=Path("out/recompute"), metavar="DIR",
                    help="folder for the recomputed tables (JSON) and figures (default "
                         "out/recompute)")
    rc.add_argument("--only", nargs="+", metavar="ID", help="only these manifest entries")
    rc.set_defaults(func=run_recompute)


def _add_projection(sub) -> None:
    """``experiment projection``: the hybrid's projection experiment."""
    pj = sub.add_parser("projection", help="the hybrid's control: a trained augmented policy "
                                           "acting without the previous action",
                        description="Train SARSA(0.92)+aug and dSARSA(0.92) per seed, judge the "
                                    "augmented policy greedy as trained, and its memoryless "
                                    "projections (argmax_a of sum_b p(b) Q(s, b, a), p uniform "
                                    "or the policy's own action frequencies), beside dSARSA, "
                                    "from the same start states (experiments/projection.py).")
    pj.add_argument("--policies", type=int, default=10, help="training seeds (default 10)")
    pj.add_argument("--episodes", type=int, default=20000,
                    help="training episodes per policy (default 20000)")
    pj.add_argument("--eval-episodes", type=int, default=100,
                    help="greedy episodes judging each policy (default 100)")
    pj.add_argument("--goal", choices=("hold", "absorbing"), default="hold",
                    help="goal protocol (default hold, where the gap is)")
    pj.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    pj.add_argument("--out", type=Path, default=Path("out/projection"), metavar="DIR",
                    help="folder for projection.json (default out/projection)")
    pj.set_defaults(func=run_projection)


def _add_equalize(sub) -> None:
    eq = sub.add_parser("equalize", help="the equalizer study: nominal τ, measured â and "
                                         "equalized at p90/p99 under three jitter models",
                        description="Per jitter model (uniform ±10 ms, log-normal, the loop "
                                    "measured beside a CPU-bound job), dSARSA(0.92) with the "
                                    "nominal τ, the measured effective action, and the "
                                    "commands equalized to D = p90 / p99 with τ = D/h, the same "
                                    "seeds in every cell (experiments/equalize.py).")
    eq.add_argument("--runs", type=int, default=20, help="runs per cell (default 20)")
    eq.add_argument("--episodes", type=int, default=10_000,
                    help="episodes per run (default 10000)")
    eq.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    eq.add_argument("--models", nargs="+", default=None, metavar="MODEL",
                    help="jitter models (default: uniform lognormal loaded)")
    eq.add_argument("--out", type=Path, default=Path("out/equalize"), metavar="DIR",
                    help="folder for equalize_<model>_runs.npz and equalize.json")
    eq.add_argument("--report-again", action="store_true",
                    help="only re-derive DIR/equalize.json's summary from the per-run files")
    eq.set_defaults(func=run_equalize)


def register(subparsers) -> None:
    """``delay-rl experiment`` and its kinds, one ``_add_<kind>`` each."""
    p = add_command(subparsers, "experiment", "the paper's offline experiments (CSV + plot)",
                    __doc__)
    p.error = types.MethodType(_one_line_error, p)
    sub = p.add_subparsers(dest="experiment", metavar="KIND", parser_class=OneLineParser)
    _add_wmaze(sub)
    _add_arm(sub)
    add_plot(sub)
    add_compare(sub)
    add_runs(sub)
    _add_recompute(sub)
    _add_projection(sub)
    _add_equalize(sub)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def run_projection(args) -> int:
    from delay_rl_ros.cli.main import UsageError
    from delay_rl_ros.experiments.projection import ProjectionPlan
    from delay_rl_ros.experiments.projection import run_projection as run_control

    for name in ("policies", "episodes", "eval_episodes", "workers"):
        if getattr(args, name) < (2 if name == "policies" else 1):
            raise UsageError(f"--{name.replace('_', '-')} must be >= "
                             f"{2 if name == 'policies' else 1}, got {getattr(args, name)}")
    s = run_control(ProjectionPlan(args.out, args.policies, args.episodes, args.eval_episodes,
                                   args.goal, workers=args.workers))
    for k, v in s["policies"].items():
        print(f"{k:18s} greedy return {v['mean']:8.1f} ± {v['ci95']:.1f} (95 % CI, "
              f"{len(v['per_policy'])} policies)")
    for k, t in s["tests"].items():
        print(f"Welch {k}: t = {t['t']:.2f}, p = {t['p_value']:.3g} (Holm {t['p_holm']:.3g})")
    print(f"data: {args.out / 'projection.json'}")
    return 0


def run(args) -> int:
    from delay_rl_ros.experiments.backends import BackendError
    from delay_rl_ros.experiments.report import finish
    from delay_rl_ros.experiments.runner import default_workers, run_experiment

    kind = args.experiment
    options = {k: getattr(args, k, None) for k in
               ("methods", "runs", "alphas", "delays", "steps", "episodes", "jitter",
                "effective", "workers")}
    if kind == "wmaze":
        options["eval_every"] = args.eval_every
    else:
        options |= {"state_widths": args.state_widths, "smooth": args.smooth,
                    "goal": args.goal, "table_size": args.table_size,
                    "plant": args.plant, "model": args.model, "randomize": args.randomize}
    if options["workers"] is None:
        options["workers"] = default_workers()
    cfg = build_config(kind, args.figure, quick=args.quick, seed=args.seed, out=args.out,
                       **options)
    try:
        outcome = run_experiment(cfg, backend=backend_spec(args, cfg.workers),
                                 resume=args.resume)
    except BackendError as exc:
        print(f"delay-rl experiment: error: {exc}; the finished runs are in "
              f"{cfg.out / (cfg.stem + '.csv')}: run again with --resume", file=sys.stderr)
        return 1
    text, meta = finish(outcome)
    if not outcome.complete:
        name = signal.Signals(outcome.signum).name
        print(f"delay-rl experiment: interrupted by {name}: kept {len(outcome.results)} of "
              f"{len(outcome.jobs)} runs in {outcome.csv_path} (complete runs only)",
              file=sys.stderr)
        print(outcome.timing_line(), file=sys.stderr)
        return 128 + int(outcome.signum)
    print(cfg.title())
    print(text)
    print(f"wrote {outcome.csv_path}, {outcome.csv_path.with_suffix('.png')}, "
          f"{outcome.csv_path.with_suffix('.json')}, {meta['runs_file']}")
    print(outcome.timing_line())
    return 0


def run_equalize(args) -> int:
    from delay_rl_ros.experiments.equalize import MODELS, report_again, run_study

    models = tuple(args.models or MODELS)
    if args.report_again:
        report = report_again(args.out, models)
        for m, s in report["summary"].items():
            print(m, json.dumps(s["learners"]))
        return 0
    unknown = sorted(set(models) - set(MODELS))
    if unknown:
        print(f"delay-rl experiment equalize: error: --models: unknown {', '.join(unknown)} "
              f"(known: {', '.join(MODELS)})", file=sys.stderr)
        return 2
    if args.runs < 2 or args.episodes < 1 or args.workers < 1:
        print("delay-rl experiment equalize: error: --runs must be >= 2, --episodes and "
              "--workers >= 1", file=sys.stderr)
        return 2
    report = run_study(args.out, args.runs, args.episodes, args.workers, models,
                       log=lambda t: print(t, flush=True))
    for m, s in report["summary"].items():
        print(m, json.dumps(s["learners"]))
    print(f"wrote {args.out}; {report['wall_s']:.0f} s wall")
    return 0


def run_recompute(args) -> int:
    from delay_rl_ros.experiments.recompute import recompute

    text, _ = recompute(args.manifest, args.out, args.only)
    print(text)
    return 0
