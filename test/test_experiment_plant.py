"""``delay-rl experiment arm --plant mujoco`` (issue 22): every arm job carries the plant; on
MuJoCo it runs through ``core/runs/plant_arm.py`` (as ``train arm --plant mujoco``), on the
analytic engine that path is the jitted run bit for bit; the plant is in the JSON config."""

from __future__ import annotations

import csv
import json
import sys
from dataclasses import replace

import numpy as np
import pytest

from delay_rl_ros.experiments import runner
from delay_rl_ros.experiments.specs import ConfigError, build_config, build_jobs

pytest.importorskip("mujoco")
CLI = [sys.executable, "-m", "delay_rl_ros.cli.main", "experiment", "arm"]
SHORT = ["--figure", "7", "--quick", "--episodes", "30", "--runs", "1", "--table-size",
         "16384", "--workers", "1"]


def _returns(path) -> dict:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out: dict = {}
    for r in rows:
        out.setdefault((r["method"], r["run"]), []).append(float(r["return"]))
    return {k: np.array(v) for k, v in out.items()}


def test_a_quick_mujoco_experiment_records_its_plant_and_agrees_with_the_analytic_arm(
        tmp_path, capsys):
    from delay_rl_ros.cli.main import main  # in-process: the CLI's start-up costs seconds

    assert main(["experiment", "arm", *SHORT, "--plant", "mujoco", "--model",
                 "two_link_arm.xml", "--out", str(tmp_path)]) == 0
    assert "mujoco two_link_arm.xml" in capsys.readouterr().out  # the title says the plant
    meta = json.loads((tmp_path / "fig7.json").read_text())
    assert meta["complete"] and meta["config"]["plant"] == "mujoco"
    assert meta["config"]["model"] == "two_link_arm.xml" and meta["config"]["randomize"] is False
    mujoco = _returns(tmp_path / "fig7.csv")
    # the same jobs on the jitted analytic arm (what the same options without --plant run)
    cfg = build_config("arm", "7", quick=True, episodes=30, runs=1, table_size=16384)
    assert cfg.to_json()["plant"] == "analytic"
    jobs = build_jobs(cfg)
    assert len(mujoco) == len(jobs) == 2
    for job, run in zip(jobs, meta["runs"], strict=True):
        analytic = runner.execute(job)
        # the engines agree to ~1e-6 rad per step (test_plant_arm): the same seeds give the
        # same episodes until a trajectory grazes a goal-region or tile edge (in 300 episodes
        # of Fig. 7, one episode per run at most: docs/EXPERIMENTS.md)
        assert np.array_equal(analytic.returns, mujoco[(job.method, str(job.run))]), job
        assert run["mean_command_delay_s"] == pytest.approx(analytic.mean_delay_s, abs=1e-12)


def test_the_plant_path_on_the_analytic_engine_is_the_jitted_run_bit_for_bit():
    cfg = build_config("arm", "jitter", quick=True, episodes=20, runs=1, table_size=2**14)
    for job in build_jobs(cfg):  # dSARSA measured/constant and SARSA, ±10 ms jitter
        assert job.plant == "analytic" and not job.randomize
        jitted = runner.execute(job)
        stepped = runner._execute_on_plant(job, 0.0)
        assert np.array_equal(jitted.returns, stepped.returns)
        assert jitted.mean_delay_s == stepped.mean_delay_s and jitted.steps == stepped.steps


def test_randomized_jobs_run_on_the_plant_path_and_keep_the_seeds():
    cfg = build_config("arm", "7", quick=True, episodes=3, runs=1, table_size=2**12,
                       randomize=True, methods=("dSARSA(0.92)",))
    job, = build_jobs(cfg)
    plain, = build_jobs(replace(cfg, randomize=False))
    assert job.randomize and job.seed == plain.seed  # the plant is not in the identity
    res = runner.execute(job)
    assert res.returns.shape == (3,) and res.tiles is None  # not the jitted run's census


@pytest.mark.parametrize("options, needle", [
    ({"model": "two_link_arm.xml"}, "--model is for --plant mujoco"),
    ({"plant": "gazebo"}, "--plant"),
    ({"plant": "mujoco", "methods": ("dSARSA(0.92)+hyb",)}, "hybrid"),
    ({"plant": "mujoco", "model": "no_such_model.xml"}, "--model"),
])
def test_bad_plant_options_name_the_option(options, needle):
    with pytest.raises(ConfigError, match=needle.replace("+", r"\+")):
        build_config("arm", "7", quick=True, **options)
