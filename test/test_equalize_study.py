"""The equalizer study (experiments/equalize.py): its jitter models and cells, a tiny run
recomputed through a manifest, and the one-line errors of `bringup --equalize`."""

import json

import numpy as np
import pytest
from cli_in_process import run_cli

from delay_rl_ros.experiments import equalize as eq


def test_the_models_are_the_same_every_time_and_the_cells_follow_their_quantiles():
    a, b = eq.jitter_models(5000), eq.jitter_models(5000)
    for name in eq.MODELS:
        np.testing.assert_array_equal(a[name], b[name])
    u = a["uniform"]
    assert 0.027 <= u.min() and u.max() <= 0.047
    table = eq.delay_table()
    for row in table.values():
        for learner, q in (("equalized p90", 0.1), ("equalized p99", 0.01)):
            c = row["learners"][learner]
            assert c["late_fraction"] == pytest.approx(q, abs=1e-3)
            assert c["added_mean_ms"] > 0 and c["tau"] == pytest.approx(c["target_ms"] / 50)
        assert row["learners"]["constant"]["tau"] == pytest.approx(row["median_ms"] / 50)
    # the heavy tail costs the p99 equalizer far more delay than uniform jitter does
    assert table["lognormal"]["learners"]["equalized p99"]["added_mean_ms"] > 3 * \
        table["uniform"]["learners"]["equalized p99"]["added_mean_ms"]
    # the loaded model is the bench's: its median is 37 ms + the measured loop latency median
    bench = json.loads(eq.BENCH_FILE.read_text())["suites"]["live"]["at_20hz"]
    median = bench["loop_latency_sim_measurement_to_effect"]["median"]
    assert table["loaded"]["median_ms"] == pytest.approx(37 + median, abs=0.05)


def test_goal_steps_from_a_hold_return():
    np.testing.assert_allclose(eq.goal_steps([-60.0, 6000.0, 41.0]), [0.0, 60.0, 1.0])


def test_a_tiny_study_is_recomputed_from_its_per_run_files(tmp_path):
    from delay_rl_ros.experiments.recompute import recompute

    eq.run_study(tmp_path, runs=2, episodes=20, workers=1, models=("uniform",),
                 log=lambda _: None)
    (tmp_path / "manifest.json").write_text(json.dumps({"entries": [{
        "id": "equalize_uniform", "files": ["equalize_uniform_runs.npz"],
        "equalize_reference": "equalize.json#uniform"}]}))
    text, report = recompute(tmp_path, tmp_path / "rc")
    entry = report["entries"][0]
    assert entry["equalize_check"]["equal_exactly"], text
    learners = entry["equalize"]["learners"]
    assert list(learners) == list(eq.LEARNERS)
    assert all(v["runs"] == 2 for v in learners.values())
    # the equalized runs drew their delays from max(d, D): their mean command delay is higher
    assert learners["equalized p99"]["mean_command_delay_ms"] > \
        learners["constant"]["mean_command_delay_ms"]


@pytest.mark.parametrize("spec, named", [
    ("p100", "strictly between 0 and 1"),
    ("0.01", "below the minimum delay"),
    ("later", "expected off"),
])
def test_bringup_equalize_bad_input_is_one_line(spec, named, tmp_path):
    r = run_cli("bringup", "--jitter", "0.01", "--equalize", spec, "--out", str(tmp_path))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert named in lines[0]


def test_the_committed_study_recomputes_exactly_and_results_md_prints_it(tmp_path):
    from pathlib import Path

    from delay_rl_ros.experiments.recompute import recompute

    repo = Path(__file__).resolve().parents[1]
    ids = [f"equalize_{m}" for m in eq.MODELS]
    _, report = recompute(repo / "docs" / "results" / "runs", tmp_path, ids)
    results = (repo / "docs" / "RESULTS.md").read_text()
    for entry in report["entries"]:
        assert entry["equalize_check"]["equal_exactly"], entry["id"]
        assert all(v["runs"] == 20 for v in entry["equalize"]["learners"].values())
        for learner, v in entry["equalize"]["paired_vs_constant"].items():
            assert f"{v['mean']:+.1f} ± {v['sd']:.1f}".replace("-", "−") in results, learner
