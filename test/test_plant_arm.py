"""The plant-stepping arm run (core.runs.plant_arm): the same algorithm as the jitted run_arm
(bit for bit on the analytic arm), MuJoCo's segments at the analytic plant's accuracy, any
number of joints, the goal pose, domain randomization, and train arm on it."""

import math

import numpy as np
import pytest
from test_arm_description import chain_mjcf

from delay_rl_ros.core.arm.arm_description import PAPER_ARM, ArmDescription
from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS
from delay_rl_ros.core.plants import (
    PAPER_ARM_MODEL,
    VERTICAL_ARM_MODEL,
    AnalyticEngine,
    PlantKnobs,
    make_engine,
)
from delay_rl_ros.core.runs.arm import paper_arm_q, run_arm
from delay_rl_ros.core.runs.plant_arm import (
    nominal_arrays,
    retune,
    run_plant_arm,
    stepper_for,
)
from delay_rl_ros.experiments.delays import constant_delay
from delay_rl_ros.experiments.train import TrainSpec, checkpoint_of, train_run

SMALL = 2**14
mujoco = pytest.importorskip("mujoco")


@pytest.mark.parametrize("method, tau, jitter, effective, goal", [
    ("dSARSA(0.92)", 0.74, 0.0, "measured", "hold"),
    ("dQ(0.8)", 0.5, 0.01, "constant", "absorbing"),
    ("SARSA(0.92)+aug", 1.5, 0.0, "measured", "hold"),
])
def test_on_the_analytic_arm_it_is_run_arm_bit_for_bit(method, tau, jitter, effective, goal):
    aug = 2 if "aug" in method else 0
    starts = np.random.default_rng(1).uniform(-0.3, 0.3, (40, 4)) * [1, 1, 0, 0]
    kw = dict(delay_steps=tau, jitter=jitter, effective=effective, n_episodes=40, seed=5,
              goal_protocol=goal, start_states=starts)
    q1, q2 = paper_arm_q(aug, table_size=SMALL), paper_arm_q(aug, table_size=SMALL)
    r1, d1, _ = run_arm(method, q=q1, **kw)
    r2, d2, _ = run_plant_arm(method, AnalyticEngine(), q=q2, **kw)
    assert (r1 > 0).any()  # the goal region was reached: the reward path is exercised
    assert np.array_equal(r1, r2) and d1 == d2
    assert np.array_equal(q1.weights, q2.weights)


def test_mujoco_segments_match_the_analytic_plant():
    rng = np.random.default_rng(2)
    mj = stepper_for(make_engine("mujoco", PAPER_ARM_MODEL))
    an = stepper_for(AnalyticEngine())
    for _ in range(20):
        x = np.r_[rng.uniform(-math.pi, math.pi, 2), rng.uniform(-3, 3, 2)]
        seg_t = rng.uniform(-1, 1, (2, 2)) * [1.5, 1.0]
        f = rng.uniform(0, 1)
        seg_d = np.array([f * 0.05, (1 - f) * 0.05])
        mj.reset(x)
        an.reset(x)
        q1, v1 = (a.copy() for a in mj.run(seg_t, seg_d, 2))
        q2, v2 = an.run(seg_t, seg_d, 2)
        dq = (q1 - q2 + math.pi) % (2 * math.pi) - math.pi
        assert np.abs(dq).max() < 1e-6 and np.abs(v1 - v2).max() < 1e-6


@pytest.mark.parametrize("n", [1, 3])
def test_one_and_three_joints_run_through(tmp_path, n):
    path = tmp_path / "chain.xml"
    path.write_text(chain_mjcf(n))
    engine = make_engine("mujoco", str(path))
    desc = ArmDescription.from_engine(engine)
    info: dict = {}
    q = desc.q_function(table_size=SMALL)
    returns, delay, q = run_plant_arm("dSARSA(0.92)", engine, description=desc, q=q,
                                      delay_steps=0.5, n_episodes=5, info=info)
    assert q.state_dims == 2 * n and q.action_grid.shape == (5**n, n)
    assert info["steps"] == 5 * 60 and np.isfinite(returns).all()
    assert delay == pytest.approx(0.025) and np.count_nonzero(q.weights) > 0


def test_the_goal_pose_decides_the_reward():
    engine = make_engine("mujoco", VERTICAL_ARM_MODEL)
    up = ArmDescription.from_engine(engine)
    at_goal = np.r_[up.goal_pose, 0.0, 0.0]
    # two steps of delay: step 0 runs at zero torque, the arm stays balanced upright
    kw = dict(n_episodes=2, start_states=at_goal, learn=False, goal_protocol="absorbing",
              q=up.q_function(table_size=SMALL), delay_steps=2.0)
    returns, _, _ = run_plant_arm("dSARSA(0.92)", engine, description=up, **kw)
    assert np.array_equal(returns, [100.0, 100.0])  # reached at once, the episode over
    zero = up.with_changes(goal_pose=(0.0, 0.0))
    returns, _, _ = run_plant_arm("dSARSA(0.92)", engine, description=zero, **kw)
    assert (returns < 0).all()


def test_retune_is_the_compiled_engine_with_those_knobs():
    knobs = PlantKnobs(mass_scale=1.2, damping_scale=0.7, coulomb_friction=0.03,
                       armature=0.002, motor_lag=0.01)
    base = make_engine("mujoco", PAPER_ARM_MODEL, knobs=PlantKnobs(motor_lag=0.005))
    nominal = nominal_arrays(base)
    retune(base, nominal, knobs)
    want = make_engine("mujoco", PAPER_ARM_MODEL, knobs=knobs).model
    for name in (*nominal, "actuator_dynprm"):
        assert np.array_equal(getattr(base.model, name), getattr(want, name)), name


def test_randomized_runs_draw_in_range_per_episode_seeded_and_restore_the_engine():
    engine = make_engine("mujoco", PAPER_ARM_MODEL, knobs=PlantKnobs(motor_lag=0.005))
    before = nominal_arrays(engine)

    def run(seed):
        info: dict = {}
        run_plant_arm("dSARSA(0.92)", engine, n_episodes=6, seed=seed, randomize=True,
                      info=info, q=paper_arm_q(table_size=SMALL), episode_seconds=0.5)
        return info["knobs"]

    a, b, c = run(1), run(1), run(2)
    assert a == b and a != c
    for knob, (lo, hi) in PAPER_ARM.randomize.items():
        values = [getattr(k, knob) for k in a]
        assert min(values) >= lo and max(values) <= hi and len(set(values)) == len(values)
    after = nominal_arrays(engine)
    assert all(np.array_equal(before[k], after[k]) for k in before)
    # the analytic plant is rebuilt per draw
    info: dict = {}
    run_plant_arm("dSARSA(0.92)", AnalyticEngine(), n_episodes=3, randomize=True, info=info,
                  q=paper_arm_q(table_size=SMALL), episode_seconds=0.5,
                  make_engine=lambda k: AnalyticEngine(None, k))
    assert len(set(info["knobs"])) == 3


def test_train_arm_on_the_mujoco_plant_writes_the_arm_into_the_checkpoint():
    params = dict(LEARNER_DEFAULTS) | {"table_size": SMALL}
    assert TrainSpec(params, constant_delay(0.037), 10).jitted  # today's path by default
    desc = ArmDescription.from_engine(make_engine("mujoco", VERTICAL_ARM_MODEL))
    spec = TrainSpec(params, constant_delay(0.037), episodes=10, eval_episodes=3,
                     plant="mujoco", model=VERTICAL_ARM_MODEL, description=desc,
                     randomize=True)
    assert not spec.jitted
    result, learner = train_run(spec)
    assert result.episodes == 10 and result.eval_returns.shape == (3,)
    assert np.array_equal(learner.grid, desc.torque_grid())  # torque_limits 4, 2 N·m
    meta = checkpoint_of(learner, spec, result)["trained_offline"]
    assert meta["arm_description"]["goal"]["pose"] == list(desc.goal_pose)
    assert meta["plant"] == {"plant": "mujoco", "model": VERTICAL_ARM_MODEL, "joints": [],
                             "randomize": True}
    assert meta["params"]["torque_limits"] == [4.0, 2.0]
    # the URDF's joints are limited to ±π: unwrapped tiles, the description's, not the
    # parameters' (which wrap every joint at 2π)
    from delay_rl_ros.core.live.learner_parameters import LearnerParameters, build_learner
    from delay_rl_ros.core.plants import models_dir
    from delay_rl_ros.experiments.train import check_layout

    urdf = ArmDescription.from_engine(make_engine(
        "mujoco", str(models_dir().parent / "urdf" / "two_link_arm.urdf")))
    assert urdf.continuous == (False, False)
    check_layout(build_learner(LearnerParameters.for_arm(params, urdf)), urdf)
    with pytest.raises(ValueError, match="could not deploy"):
        check_layout(build_learner(params | urdf.learner_overrides()), urdf)


@pytest.mark.parametrize("args, match", [
    (["--model", VERTICAL_ARM_MODEL], "for --plant mujoco"),
    (["--plant", "mujoco", "--model", "urdf_nowhere.xml"], "no file"),
    (["--param", "joint_names=[a, b, c]", "--param", "torque_limits=[1, 1, 1]"],
     "the analytic plant is the paper's two-joint arm"),
])
def test_train_cli_refuses_an_arm_the_learner_cannot_deploy(tmp_path, capsys, args, match):
    from delay_rl_ros.cli.main import main

    chain = tmp_path / "chain3.xml"
    chain.write_text(chain_mjcf(3))
    chain2 = tmp_path / "chain2.xml"  # joints limited to ±2 rad: 0.2 rad tiles, not π/10
    chain2.write_text(chain_mjcf(2, limited=True))
    args = [a.format(chain3=chain, chain2=chain2) for a in args]
    code = main(["train", "arm", *args, "--out", str(tmp_path / "x.ckpt"), "--episodes", "1"])
    err = capsys.readouterr().err
    assert code == 2 and match in err and err.count("\n") == 1
    assert not (tmp_path / "x.ckpt").exists()


@pytest.mark.parametrize("n, limited", [(3, False), (2, True), (1, True)])
def test_train_cli_trains_any_chain_and_its_checkpoint_deploys_from_itself(tmp_path, capsys,
                                                                           n, limited):
    """A 3-joint chain, joints limited to ±2 rad (0.2 rad tiles, not π/10), one joint: each
    was refused before; now it trains, the report says to deploy with ``arm_description:
    <checkpoint>`` where the parameters alone would not give the tiles, and a learner built
    from what the checkpoint says rebuilds them and resumes (issue 28, item 1)."""
    import json

    from delay_rl_ros.cli.main import main
    from delay_rl_ros.core.live.checkpoint import (
        deployment_parameters,
        load_checkpoint,
        resume_learner,
    )
    from delay_rl_ros.core.live.learner_parameters import build_learner

    model = tmp_path / "chain.xml"
    model.write_text(chain_mjcf(n, limited=limited))
    out = tmp_path / "c.ckpt"
    code = main(["train", "arm", "--plant", "mujoco", "--model", str(model), "--episodes", "2",
                 "--eval-episodes", "1", "--table-size", "1024", "--workers", "1",
                 "--no-progress", "--json", "--out", str(out)])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and out.exists()
    deploy = report["deploy_learner_parameters"]
    assert deploy["joint_names"] == [f"j{i}" for i in range(n)]
    state = load_checkpoint(out)
    learner_params, _ = deployment_parameters(state, out)
    if limited:  # the parameters alone would wrap every joint at 2π in π/10 tiles
        assert deploy["arm_description"] == str(out)
        assert learner_params["arm_description"] == str(out.resolve())
    else:  # they give this arm's tiles: nothing more to say
        assert "arm_description" not in deploy and not learner_params.get("arm_description")
    live = build_learner(dict(LEARNER_DEFAULTS) | learner_params | {"train": False})
    assert live.grid.shape == (5 ** n, n)
    assert live.agent.q.coder.inv_widths[0] == pytest.approx(1 / 0.2 if limited else 10 / math.pi)
    resume_learner(live, out)
    np.testing.assert_array_equal(live.agent.q.weights, state["weights"])
    plain = build_learner(dict(LEARNER_DEFAULTS) | deployment_parameters(state)[0])
    if limited:  # without the checkpoint's arm the tiles are not the trained ones
        with pytest.raises(ValueError, match="was trained for another setup: tiles"):
            resume_learner(plain, out)
    # a checkpoint from before the tiles were recorded learned the parameters' tiles (an old
    # one of the ±π URDF): its description is not taken for them
    del state["trained_for"]["tiles"]
    assert not deployment_parameters(state, out)[0].get("arm_description")


def test_train_cli_on_the_vertical_arm_reports_the_plant(tmp_path, capsys):
    import json

    from delay_rl_ros.cli.main import main

    out = tmp_path / "v.ckpt"
    code = main(["train", "arm", "--plant", "mujoco", "--model", VERTICAL_ARM_MODEL,
                 "--randomize", "--episodes", "4", "--eval-episodes", "2", "--table-size",
                 "1024", "--workers", "1", "--no-progress", "--json", "--out", str(out)])
    printed = capsys.readouterr()
    report = json.loads(printed.out)  # --json: stdout is the report alone, words on stderr
    assert code == 0 and out.exists()
    assert (report["plant"], report["model"], report["randomize"]) == (
        "mujoco", VERTICAL_ARM_MODEL, True)
    assert '"torque_limits": [4.0, 2.0]' in printed.err  # what to deploy with is printed
    assert report["deploy_learner_parameters"]["torque_limits"] == [4.0, 2.0]
