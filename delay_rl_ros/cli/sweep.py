"""``delay-rl sweep``: final performance over a grid of α, λ and delay, per method.

  delay-rl sweep arm --grid 'alpha=0.1,0.2,0.4' 'lambda=0.8,0.92' 'delay=0.5,0.74,1.0' \\
      --methods dSARSA SARSA --runs 10 [--backend ray [--address HOST:PORT]]

Writes OUT/sweep.csv (one row per run: method, lambda, alpha, delay, jitter, run, seed, final,
diverged), OUT/sweep.png (final performance against each swept parameter, per method, 95 %
confidence intervals) and OUT/sweep.json, and prints a summary. Rows are written as runs
finish; Ctrl-C (exit 130) or SIGTERM (exit 143) keeps them and --resume continues. A cell of
the grid has the seeds of ``delay-rl experiment`` with the same options.
"""

from __future__ import annotations

import signal
import sys
import time
import types
from pathlib import Path

from delay_rl_ros.cli.experiment import (
    OneLineParser,
    _one_line_error,
    add_backend_options,
    backend_spec,
)
from delay_rl_ros.cli.main import add_command


def register(subparsers) -> None:
    """``delay-rl sweep arm|wmaze`` and their options."""
    p = add_command(subparsers, "sweep", "grid of α × λ × delay: CSV + summary plot", __doc__)
    p.error = types.MethodType(_one_line_error, p)
    sub = p.add_subparsers(dest="sweep", metavar="KIND", parser_class=OneLineParser)
    for kind, text in (("arm", "two-link arm (Sec. IV-B), fractional delay"),
                       ("wmaze", "large W-maze (Sec. IV-A), integer delay")):
        s = sub.add_parser(kind, help=text, description=f"Sweep on the {text}.")
        s.add_argument("--grid", nargs="+", required=True, metavar="NAME=V1,V2",
                       help="swept parameters: alpha=…, lambda=… (then --methods without λ, "
                            "e.g. dSARSA SARSA), delay=… (time steps; integer for the "
                            "W-maze); unswept: α " + ("0.4, delay 0.74" if kind == "arm"
                                                      else "0.2, delay 2"))
        s.add_argument("--methods", nargs="+", metavar="M",
                       help="methods: the paper's names ('dSARSA(0.92)'), or families "
                            "(dSARSA SARSA dQ Q SARSA+aug) when λ is in the grid (default: "
                            "dSARSA and SARSA)")
        s.add_argument("--runs", type=int, default=10, metavar="N",
                       help="runs (seeds) per setting (default 10)")
        if kind == "arm":
            s.add_argument("--episodes", type=int, default=20_000, metavar="N",
                           help="3 s episodes per run (default 20000, the paper's)")
            s.add_argument("--jitter", type=float, default=0.0, metavar="S",
                           help="half-width of the uniform delay jitter, seconds (default 0)")
        else:
            s.add_argument("--steps", type=int, default=1_000_000, metavar="N",
                           help="learning steps per run (default 10⁶, the paper's)")
        s.add_argument("--seed", type=int, default=0,
                       help="base seed; each run's seed is derived from it and the run's "
                            "identity, as in 'delay-rl experiment' (default 0)")
        s.add_argument("--workers", type=int, metavar="N",
                       help="worker processes (default: all cores); --backend ray: CPUs of "
                            "the local Ray instance, or at most N tasks at once on a cluster")
        s.add_argument("--out", type=Path, default=Path("out/sweep"), metavar="DIR",
                       help="output folder for sweep.csv/png/json (default out/sweep)")
        add_backend_options(s)
        s.set_defaults(func=run)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def _sweep_record(kind: str, jobs: list, done, config: dict, spec,
                  csv_path: Path) -> tuple[dict, str]:
    """sweep.json's record of a finished or interrupted sweep, and its timing line."""
    from delay_rl_ros.experiments.runner import NOT_RESULT_OPTIONS
    from delay_rl_ros.experiments.sweep import SWEEP_FORMAT

    computed = [jobs[i] for i in done.results if i not in done.resumed]
    steps = sum(j.agent_steps for j in computed)
    timing = {"wall_seconds": done.wall_seconds, "workers": done.workers,
              "runs_computed": len(computed), "runs_resumed": len(done.resumed),
              "agent_steps": steps, "steps_per_second": steps / max(done.wall_seconds, 1e-9),
              "tasks_per_node": done.tasks_per_node}
    meta = {"kind": kind, "complete": done.complete, "config": config,
            "not_result_options": list(NOT_RESULT_OPTIONS),
            "interrupted_by": None if done.signum is None else int(done.signum),
            "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "csv": csv_path.name,
            "csv_columns": list(SWEEP_FORMAT.columns), "runs_total": len(jobs),
            "runs_done": len(done.results), "backend": spec.describe(), "timing": timing}
    timing_line = (f"{len(computed)} runs (+{len(done.resumed)} resumed) in "
                   f"{done.wall_seconds:.1f} s wall on {spec.describe()}: {steps:,} agent-steps")
    return meta, timing_line


def _write_summary(kind: str, grid: dict, pairs: list, meta: dict, csv_path: Path,
                   title: str) -> None:
    """A complete sweep's plot against each swept parameter, its summary and sweep.json."""
    from delay_rl_ros.experiments.streaming import write_json
    from delay_rl_ros.experiments.sweep import GRID_KEYS, plot_sweep, summarize_sweep

    swept = [k for k in GRID_KEYS if k in grid and len(grid[k]) > 1] or \
        [k for k in GRID_KEYS if k in grid]
    text, meta["summary"] = summarize_sweep(kind, pairs)
    png = plot_sweep(kind, pairs, swept, csv_path.with_suffix(".png"), title)
    meta["png"] = png.name
    json_path = csv_path.with_suffix(".json")
    write_json(json_path, meta)
    print(text)
    print(f"wrote {csv_path}, {png}, {json_path}")


def run(args) -> int:
    """Run the sweep ``args`` describe (module docstring); the exit status."""
    from delay_rl_ros.experiments.backends import BackendError
    from delay_rl_ros.experiments.runner import (
        _worker_init,
        check_resumable,
        default_workers,
        execute,
        prepare_out,
    )
    from delay_rl_ros.experiments.specs import build_jobs
    from delay_rl_ros.experiments.streaming import run_jobs, write_json
    from delay_rl_ros.experiments.sweep import SWEEP_FORMAT, build_sweep, parse_grid

    kind = args.sweep
    grid = parse_grid(args.grid)
    workers = args.workers if args.workers is not None else default_workers()
    cfg = build_sweep(kind, grid, methods=args.methods, runs=args.runs, seed=args.seed,
                      workers=workers, out=args.out, steps=getattr(args, "steps", None),
                      episodes=getattr(args, "episodes", None),
                      jitter=getattr(args, "jitter", None))
    jobs = build_jobs(cfg)
    csv_path = args.out / "sweep.csv"
    json_path = csv_path.with_suffix(".json")
    config = cfg.to_json() | {"grid": {k: list(v) for k, v in grid.items()}}
    resume = args.resume and csv_path.is_file()
    if resume:
        check_resumable(json_path, config)
    else:
        prepare_out(args.out, "sweep")
    write_json(json_path, {"config": config, "complete": False, "runs_total": len(jobs)})
    spec = backend_spec(args, max(1, min(workers, len(jobs))))
    print(f"sweep: {len(jobs)} runs ({len(cfg.methods)} methods × {len(cfg.alphas)} α × "
          f"{len(cfg.delays)} delays × {cfg.runs} runs) on {spec.describe()}", file=sys.stderr)
    try:
        done = run_jobs(jobs, execute, csv_path, SWEEP_FORMAT, spec,
                        initializer=_worker_init, initargs=(kind,), resume=resume,
                        desc="sweep")
    except BackendError as exc:
        print(f"delay-rl sweep: error: {exc}; the finished runs are in {csv_path}: run again "
              "with --resume", file=sys.stderr)
        return 1
    pairs = [(jobs[i], done.results[i]) for i in sorted(done.results)]
    meta, timing_line = _sweep_record(kind, jobs, done, config, spec, csv_path)
    if not done.complete:
        write_json(json_path, meta)
        name = signal.Signals(done.signum).name
        print(f"delay-rl sweep: interrupted by {name}: kept {len(done.results)} of {len(jobs)} "
              f"runs in {csv_path}; --resume continues", file=sys.stderr)
        print(timing_line, file=sys.stderr)
        return 128 + int(done.signum)
    _write_summary(kind, grid, pairs, meta, csv_path,
                   f"{kind} sweep: {', '.join(args.grid)} ({cfg.runs} runs)")
    print(timing_line)
    return 0
