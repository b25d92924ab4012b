"""The sim-to-real study (experiments/sim_to_real.py): its metric, its tests and one tiny run."""

import gzip
import json
import math

import numpy as np
import pytest

from delay_rl_ros.core.plants import REAL_ARM
from delay_rl_ros.experiments.sim_to_real import (
    CSV_COLUMNS,
    StudyPlan,
    _train_job,
    kept_ratio,
    minute_curve,
    read_rows,
    run_study,
    summarize,
)


def _rows(goal, arm, scores, phase="eval"):
    return [(goal, arm, p, phase, k, "", s - 60.0, 0)
            for p, policy in enumerate(scores) for k, s in enumerate(policy)]


def test_kept_is_the_ratio_of_mean_goal_scores_and_its_interval_covers_it():
    arm = {0: np.array([50.0, 50.0]), 1: np.array([150.0, 150.0])}
    ref = {0: np.array([200.0]), 1: np.array([200.0])}
    point, lo, hi = kept_ratio(arm, ref)
    assert point == pytest.approx(0.5)
    assert lo < point < hi and lo >= 0.25 - 1e-9 and hi <= 0.75 + 1e-9
    assert all(math.isnan(v) for v in kept_ratio(arm, {0: np.zeros(3)}))  # nothing to keep


def test_summary_pairs_the_fine_tuning_gain_by_policy_and_holm_corrects():
    rows = (_rows("hold", "plant-trained", [[100.0] * 4, [300.0] * 4])
            + _rows("hold", "nominal", [[10.0] * 4, [30.0] * 4, [20.0] * 4])
            + _rows("hold", "nominal+fine-tune", [[20.0] * 4, [45.0] * 4, [29.0] * 4]))
    s = summarize(rows, ("hold",))["goals"]["hold"]
    assert s["arms"]["nominal"]["kept"][0] == pytest.approx(20.0 / 200.0)
    assert s["arms"]["plant-trained"]["return_mean"] == pytest.approx(200.0 - 60.0)
    gain = s["fine_tune_gain"]["nominal"]
    assert gain["mean"] == pytest.approx((10 + 15 + 9) / 3) and gain["raised"] == 3
    assert 0 < gain["p"] < 0.05 and gain["p_holm"] == gain["p"]  # one test: Holm is itself
    assert "randomized" not in s["fine_tune_gain"]


def test_return_per_live_minute_averages_policies_minute_by_minute():
    rows = [("hold", "nominal+fine-tune", p, "fine_tune", k, f"{t:.3f}", r, 0)
            for p, series in enumerate([[(10, -60.0), (70, 40.0)], [(20, -40.0), (80, 60.0)]])
            for k, (t, r) in enumerate(series)]
    x, y = minute_curve(rows, "hold", "nominal+fine-tune", 2.0)
    assert list(x) == [1.0, 2.0] and list(y) == [-50.0, 50.0]


def test_a_study_plan_refuses_what_cannot_be_summarized(tmp_path):
    with pytest.raises(ValueError, match="--policies must be >= 2"):
        StudyPlan(tmp_path, policies=1)
    with pytest.raises(ValueError, match="--goals: 'both'"):
        StudyPlan(tmp_path, goals=("both",))
    bad = tmp_path / "other.csv.gz"
    with gzip.open(bad, "wt") as f:
        f.write("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a sim-to-real study file"):
        read_rows(bad)


def test_a_tiny_study_trains_judges_fine_tunes_and_resumes(tmp_path):
    plan = StudyPlan(tmp_path, policies=2, goals=("hold",), episodes=20,
                     fine_tune_minutes=0.2, eval_episodes=3, workers=1)
    summary = run_study(plan, log=lambda _m: None)
    rows = read_rows(tmp_path / "study.csv.gz")
    arms = {r[1] for r in rows}
    assert arms == {"nominal", "randomized", "plant-trained", "nominal+fine-tune",
                    "randomized+fine-tune"}
    for arm in arms:  # every policy judged on the same number of greedy episodes
        assert sorted(r[2] for r in rows if r[1] == arm and r[3] == "eval") == [0] * 3 + [1] * 3
    tuned = [r for r in rows if r[3] == "fine_tune"]
    assert tuned and all(0 < float(r[5]) <= 12.0 + 3.5 for r in tuned)  # plant time of the end
    trained = {(t["kind"], t["policy"]) for t in summary["trained"]}
    assert len(trained) == 6 and summary["plan"]["real_arm"]["mass_scale"] == REAL_ARM.mass_scale
    json.loads((tmp_path / "summary.json").read_text())  # strict JSON: no NaN
    assert (tmp_path / "sim_to_real.png").stat().st_size > 10_000
    stamp = (tmp_path / "checkpoints/hold_randomized_0.json").stat().st_mtime_ns
    again = _train_job((plan, "hold", "randomized", 0))  # resumed: not trained again
    assert (tmp_path / "checkpoints/hold_randomized_0.json").stat().st_mtime_ns == stamp
    assert again == next(t for t in summary["trained"]
                         if (t["kind"], t["policy"]) == ("randomized", 0))
    assert CSV_COLUMNS[0] == "goal"
