"""The main job's pipeline (issue 10 §3): measure → train → deploy, and its statistics."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

from delay_rl_ros.experiments.delays import empirical_delay
from delay_rl_ros.experiments.sim_to_live import (
    Deployment,
    Plan,
    floor_ratio,
    ratio_ci,
    write_session,
)


def test_the_ratio_counts_goal_steps_above_the_no_goal_floor():
    offline = np.array([41.0, -60.0, 142.0])  # 1, 0 and 2 goal steps
    assert floor_ratio(offline, offline, 60) == 1.0
    assert floor_ratio(np.array([-60.0, -60.0, 41.0]), offline, 60) == pytest.approx(1 / 3)
    point, lo, hi = ratio_ci([(np.array([-60.0, 41.0] * 20), np.array([41.0, 41.0] * 20))], 60)
    assert point == pytest.approx(0.5) and lo < 0.5 < hi


def test_the_interval_over_policies_covers_their_spread():
    pairs = [(np.full(10, 41.0 * k), np.full(10, 41.0 * 2)) for k in (1, 2, 3)]
    point, lo, hi = ratio_ci(pairs, 60)
    assert lo <= point <= hi and hi - lo > 0.1


def _deployment(method: str, trained_s: float, live_s: float, live: list[float],
                offline: list[float]) -> Deployment:
    """A finished deployment: ``live``/``offline`` returns from the same start states, every
    offline draw at the measured distribution equal to ``offline``."""
    d = Deployment(method, 0, "measured", 1.0, trained_s, f"/nowhere/{method}.ckpt", 1.0,
                   1e5, list(offline), list(offline), [list(offline)] * 5)
    d.live_returns, d.live_goal_steps = list(live), [(r + 60) / 101 for r in live]
    d.live_delays = list(live_s + np.linspace(-5e-4, 5e-4, 401))  # median live_s
    return d


def test_the_report_says_in_words_what_nan_and_a_loaded_machine_hid(tmp_path, capsys):
    """Issue 29, item 2: a method that never reached the goal is said so (not ``nan``), no
    warning is printed, and a deployment that ran at another delay than it was trained at
    (a measurement on a loaded machine: 49.1 ms, deployed idle at 40.0 ms) is warned about
    with what to do; one within what the learner absorbs is not."""
    measured = empirical_delay(0.0491 + np.random.default_rng(1).uniform(-1e-3, 1e-3, 500),
                               "test")
    goal = [142.0, -60.0] * 10  # hold: 2 goal steps (+100 each, −1 each other step), none
    deployments = [_deployment("dSARSA(0.92)", measured.percentiles()[0], 0.040, goal, goal),
                   _deployment("SARSA(0.92)", measured.percentiles()[0], 0.0491, [-60.0] * 20,
                               [-60.0] * 20),
                   _deployment("SARSA(0.92)+aug", measured.percentiles()[0], 0.0449, goal, goal),
                   _deployment("dQ(0.92)", measured.percentiles()[0], 0.0491, [], goal)]
    failed = deployments[-1]
    failed.live_delays, failed.live_error = [], "the loop did not come up"  # a row of dashes
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning or UserWarning fails the test
        summary = write_session(tmp_path, Plan(tmp_path), measured, deployments,
                                {"total": 1.0})
    out = capsys.readouterr().out
    assert not re.search(r"\bnan\b", out, re.IGNORECASE), out
    never = [line for line in out.splitlines() if line.strip().startswith("SARSA(0.92) @")]
    assert len(never) == 1 and "never reached the goal" in never[0], out
    assert "goal time 0 of 20 episodes" in never[0], never
    mismatch = [line for line in out.splitlines() if line.startswith("warning:")]
    assert len(mismatch) == 1, out  # +aug's 4.2 ms (0.08 h) is absorbed, SARSA's 0 too
    assert "dSARSA(0.92) seed 0" in mismatch[0] and "49.1 ms" in mismatch[0] \
        and "40.0 ms" in mismatch[0] and "0.18" in mismatch[0], mismatch
    assert "--delay-from" in mismatch[0] and "idle" in mismatch[0], mismatch
    assert summary["warnings"] == [m.removeprefix("warning: ") for m in mismatch]
    rows = {r["method"]: r for r in summary["deployments"]}
    assert rows["dSARSA(0.92)"]["delay_mismatch_periods"] == pytest.approx(-0.18, abs=0.01)


@pytest.mark.dds
def test_measure_train_deploy_end_to_end(tmp_path):
    out = tmp_path / "s2l"
    r = subprocess.run(
        [sys.executable, "-m", "delay_rl_ros.cli.main", "sim-to-live", "--methods",
         "dSARSA(0.92)", "--episodes", "250", "--live-episodes", "2", "--measure-seconds", "3",
         "--runs", "1", "--real-time-factor", "5", "--workers", "1", "--first-seed", "3",
         "--out", str(out)],
        capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["measured"]["n"] > 20 and summary["measured"]["median_s"] >= 0.037
    row, real = summary["deployments"]  # the policy on the model, then on the real arm
    assert (row["plant"], real["plant"]) == ("model", "real arm")
    for r_ in (row, real):
        assert r_["live_episodes"] == 2 and r_["live_error"] == ""
        assert r_["live_median_ms"] >= 37.0
    assert row["seed"] == 3 and (out / "checkpoints/dSARSA092_measured_seed3.ckpt").is_file()
    logs = out / "live/dSARSA092_measured_seed3_real_arm/logs/sim_node.log"
    assert "(mujoco plant)" in logs.read_text() and "mass_scale=1.2" in logs.read_text()
    assert "reality knobs: nominal" in (out / "live/dSARSA092_measured_seed3/logs/sim_node.log"
                                        ).read_text()
    assert "dSARSA(0.92) on the real arm @ measured" in summary["groups"]
    assert math.isfinite(row["offline_reference_mean_return"])  # what pool.py pools from
    assert set(summary["phases_s"]) == {"measure", "train", "deploy", "total"}
    assert (out / "sim_to_live.png").stat().st_size > 10_000
    assert "live return" in r.stdout and "wall: measure" in r.stdout


def test_a_negative_first_seed_is_one_line_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "sim-to-live",
                        "--first-seed", "-1", "--out", str(tmp_path / "s")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--first-seed must be >= 0" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "s").exists()


def _pool_main(script: str = "pool.py"):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "docs/results/sim_to_live" / script
    spec = importlib.util.spec_from_file_location(script[:-3], path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main, path.parent


def test_paired_comparison_pairs_by_method_and_seed(tmp_path, capsys):
    """docs/results/sim_to_live/paired.py: B − A per seed, only where both have the seed."""
    def session(name, train_at, live, offline, seeds=(0, 1, 2, 3)):
        rows = [{"method": "dSARSA(0.92)", "train_at": train_at, "seed": s, "live_error": None,
                 "live_mean_return": lv, "offline_reference_mean_return": of}
                for s, lv, of in zip(seeds, live, offline, strict=True)]
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps({"deployments": rows}))
        return str(path)

    main, _ = _pool_main("paired.py")
    a = session("a", "measured", [10, 20, 30, 40], [5, 5, 5, 5])
    b = session("b", "median", [15, 30, 45, 60, 99], [5, 5, 5, 5, 99], seeds=(0, 1, 2, 3, 4))
    assert main(["--a", a, "--b", b, "--json", str(tmp_path / "out.json")]) == 0
    row = json.loads((tmp_path / "out.json").read_text())["methods"]["dSARSA(0.92)"]
    assert row["pairs"] == 4 and row["seeds"] == [0, 1, 2, 3]  # seed 4 has no partner
    live = row["live"]
    assert live["mean_diff"] == pytest.approx(12.5) and live["b_wins"] == 4  # 5, 10, 15, 20
    assert live["mean_diff_ci95"][0] >= 5 and live["mean_diff_ci95"][1] <= 20
    assert live["wilcoxon_p"] == pytest.approx(0.125)  # exact: all 4 of 2**4 signs, two-sided
    assert row["offline_reference"]["mean_diff"] == 0 and row["offline_reference"]["b_wins"] == 0
    twice = session("twice", "measured", [1, 2], [1, 2], seeds=(0, 0))
    with pytest.raises(SystemExit, match="twice"):
        main(["--a", twice, "--b", b])


def test_pooling_one_session_gives_its_own_groups_and_a_seed_twice_is_refused(tmp_path, capsys):
    """docs/results/sim_to_live/pool.py pools sessions from the per-deployment means: for one
    session that must be the session's own ratios and intervals, exactly."""
    main, folder = _pool_main()
    summary = folder / "rtf5_5seeds_summary.json"
    assert main([str(summary), "--json", str(tmp_path / "p.json")]) == 0
    pooled = json.loads((tmp_path / "p.json").read_text())["groups"]
    own = json.loads(summary.read_text())["groups"]
    assert set(pooled) == set(own)
    for key, g in own.items():
        assert pooled[key]["ratio_vs_offline_at_measured"] == pytest.approx(
            g["ratio_vs_offline_at_measured"], rel=1e-12)
        assert pooled[key]["ratio_vs_offline_at_measured_ci95"] == pytest.approx(
            g["ratio_vs_offline_at_measured_ci95"], rel=1e-12)
        assert pooled[key]["ratio_one_draw"] == pytest.approx(g["ratio"], rel=1e-12)
        assert pooled[key]["live_mean_return"] == pytest.approx(g["live_mean_return"])
    assert main([str(summary), str(summary)]) == 2
    assert "is also in" in capsys.readouterr().err
