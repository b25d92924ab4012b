"""``delay-rl sweep`` (issue 13): grid parsing, one-line errors, help, a tiny W-maze sweep.

The Ray side of the sweep (same CSV on both backends) is in ``test_ray_backend.py``.
"""

from __future__ import annotations

import argparse
import csv
import sys

import pytest
from cli_in_process import run_cli

from delay_rl_ros.cli.main import build_parser, main
from delay_rl_ros.experiments.specs import ConfigError, build_jobs, derive_seed
from delay_rl_ros.experiments.sweep import SWEEP_COLUMNS, build_sweep, expand_methods, parse_grid

CLI = [sys.executable, "-m", "delay_rl_ros.cli.main", "sweep"]
TINY = ["--grid", "alpha=0.2,1.0", "lambda=0,0.8", "--methods", "dSARSA", "Q", "--runs", "2",
        "--steps", "20000", "--workers", "2"]


def test_grid_parsing_and_method_expansion():
    grid = parse_grid(["alpha=0.1,0.2,0.4", "lambda=0.8,0.92", "delay=0.5,0.74,1.0"])
    assert grid == {"alpha": (0.1, 0.2, 0.4), "lambda": (0.8, 0.92), "delay": (0.5, 0.74, 1.0)}
    assert expand_methods("arm", ["dSARSA", "SARSA+aug"], (0.8, 0.92)) == [
        "dSARSA(0.8)", "dSARSA(0.92)", "SARSA(0.8)+aug", "SARSA(0.92)+aug"]
    assert expand_methods("arm", None, None) == ["dSARSA(0.92)", "SARSA(0.92)"]


def test_the_3x3x3_arm_grid_has_the_experiments_jobs_and_seeds(tmp_path):
    grid = parse_grid(["alpha=0.1,0.2,0.4", "lambda=0.8,0.92", "delay=0.5,0.74,1.0"])
    cfg = build_sweep("arm", grid, methods=["dSARSA", "SARSA"], runs=3, seed=5, workers=1,
                      out=tmp_path, episodes=10)
    jobs = build_jobs(cfg)
    assert len(jobs) == 2 * 2 * 3 * 3 * 3
    j = next(j for j in jobs if j.method == "dSARSA(0.92)" and j.alpha == 0.4
             and j.delay == 0.74 and j.run == 2)
    assert j.seed == derive_seed(5, "arm|dSARSA(0.92)|0.4|0.74|0.0|measured|pi|2")


@pytest.mark.parametrize("grid, needle", [
    (["alpha"], "expected NAME=V1,V2"),
    (["gamma=0.9"], "unknown parameter 'gamma'"),
    (["alpha=0.1,x"], "'x' is not a number"),
    (["alpha=0.1", "alpha=0.2"], "alpha is given twice"),
    (["alpha=0.1,0.1"], "a value is given twice"),
    (["lambda=0.5,1.5"], "λ must be in [0, 1]"),
    (["alpha=-0.1"], "--alphas must be > 0"),
    (["delay=0.5"], "integer number of steps"),
    (["alpha=nan"], "not finite"),
])
def test_bad_grids_give_one_line_errors(tmp_path, grid, needle):
    args = ["wmaze", "--grid", *grid, "--out", str(tmp_path)]
    # one case in a real process, the others here (cli_in_process)
    proc = run_cli("sweep", *args, real_process=grid == ["alpha"])
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and needle in proc.stderr, proc.stderr


def test_lambda_grid_needs_methods_without_lambda(tmp_path):
    with pytest.raises(ConfigError, match="without λ"):
        expand_methods("wmaze", ["dSARSA(0.8)"], (0.8,))
    assert main(["sweep", "wmaze", "--grid", "lambda=0.8", "--methods", "dSARSA(0.8)",
                 "--out", str(tmp_path)]) == 2


def test_every_sweep_option_has_help():
    sweep = build_parser()._subparsers._group_actions[0].choices["sweep"]
    kinds = next(a for a in sweep._actions if isinstance(a, argparse._SubParsersAction))
    for kind in ("arm", "wmaze"):
        for action in kinds.choices[kind]._actions:
            assert action.help, f"{kind} {action.option_strings} has no help"


def test_tiny_wmaze_sweep_writes_long_csv_plot_and_summary(tmp_path, capsys):
    assert main(["sweep", "wmaze", *TINY, "--out", str(tmp_path)]) == 0
    with open(tmp_path / "sweep.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert tuple(reader.fieldnames) == SWEEP_COLUMNS
    assert len(rows) == 4 * 2 * 2  # methods dSARSA(0), dSARSA(0.8), Q(0), Q(0.8) × α × runs
    assert {r["method"] for r in rows} == {"dSARSA(0)", "dSARSA(0.8)", "Q(0)", "Q(0.8)"}
    assert all(float(r["final"]) >= 405 for r in rows)  # ≥ the undelayed optimum
    assert (tmp_path / "sweep.png").stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "best dSARSA" in out and "best Q" in out
