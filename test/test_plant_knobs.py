"""Reality knobs (core.plants.knobs) in both engines, the sensor model, and what the sim's
event-driven plant does with them (held commands, accumulated angles, applied torque)."""

import dataclasses
import math

import numpy as np
import pytest

from delay_rl_ros.core.arm.plant import EventDrivenPlant, SimConfig
from delay_rl_ros.core.envs.two_link_arm import ArmParameters
from delay_rl_ros.core.plants import PlantKnobs, SensorKnobs, SensorModel, make_engine
from delay_rl_ros.core.plants.knobs import FRICTION_VELOCITY

PLANTS = ["analytic", pytest.param("mujoco", marks=pytest.mark.skipif(
    __import__("importlib").util.find_spec("mujoco") is None, reason="mujoco not installed"))]
X = np.array([0.3, -0.5, 1.0, -0.5])
TAU = np.array([1.0, 0.5])


def _engine(plant, **knobs):
    return make_engine(plant, knobs=PlantKnobs(**knobs))


@pytest.mark.parametrize("plant", PLANTS)
def test_mass_scale_is_a_heavier_arm(plant):
    # the same as the analytic arm with every mass and inertia scaled by hand
    p = ArmParameters()
    heavy = dataclasses.replace(p, m1=1.5 * p.m1, m2=1.5 * p.m2, I1=1.5 * p.I1, I2=1.5 * p.I2)
    want, _ = make_engine("analytic", params=heavy).step(X, TAU, 0.05)
    got, _ = _engine(plant, mass_scale=1.5).step(X, TAU, 0.05)
    nominal, _ = _engine(plant).step(X, TAU, 0.05)
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert np.abs(got - nominal).max() > 1e-3


@pytest.mark.parametrize("plant", PLANTS)
def test_damping_scale_scales_the_viscous_damping(plant):
    p = ArmParameters()
    want, _ = make_engine("analytic", params=dataclasses.replace(p, b1=3 * p.b1, b2=3 * p.b2)
                          ).step(X, TAU, 0.05)
    got, _ = _engine(plant, damping_scale=3.0).step(X, TAU, 0.05)
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert np.abs(got - _engine(plant).step(X, TAU, 0.05)[0]).max() > 1e-3


@pytest.mark.parametrize("plant", PLANTS)
def test_armature_adds_rotor_inertia_on_the_diagonal(plant):
    a = 0.05
    p = ArmParameters().as_array()
    x0 = np.array([0.0, 0.7, 0.0, 0.0])
    m = np.array([[p[0] + p[1] + 2 * p[2] * math.cos(0.7) + a, p[1] + p[2] * math.cos(0.7)],
                  [p[1] + p[2] * math.cos(0.7), p[1] + a]])
    dt = 1e-4
    y, _ = _engine(plant, armature=a).step(x0, TAU, dt)
    np.testing.assert_allclose(y[2:] / dt, np.linalg.solve(m, TAU), rtol=1e-3)


@pytest.mark.parametrize("plant", PLANTS)
def test_coulomb_friction_opposes_motion_and_holds_a_small_torque(plant):
    f = 0.1
    moving = np.array([0.0, 0.0, 1.0, -1.0])
    free, _ = _engine(plant).step(moving, np.zeros(2), 0.05)
    rubbing, _ = _engine(plant, coulomb_friction=f).step(moving, np.zeros(2), 0.05)
    assert abs(rubbing[2]) < abs(free[2]) - 0.01 and abs(rubbing[3]) < abs(free[3]) - 0.01
    # a torque below the friction barely moves the arm from rest (analytic: it creeps)
    push = np.array([0.05, 0.0])
    free, _ = _engine(plant).step(np.zeros(4), push, 0.5)
    stuck, _ = _engine(plant, coulomb_friction=f).step(np.zeros(4), push, 0.5)
    assert np.abs(stuck[2:]).max() < 0.2 * np.abs(free[2:]).max()
    if plant == "analytic":  # the regularized sign settles at f·tanh(v/v_s) = τ
        assert abs(stuck[2]) < 2 * FRICTION_VELOCITY


@pytest.mark.parametrize("plant", PLANTS)
def test_motor_lag_is_a_first_order_response_of_the_applied_torque(plant):
    lag = 0.02
    engine = _engine(plant, motor_lag=lag)
    x, motor = np.zeros(4), np.zeros(2)
    for k in range(1, 6):
        x, motor = engine.step(x, TAU, 0.01, motor)
        np.testing.assert_allclose(motor, TAU * (1 - math.exp(-0.01 * k / lag)), rtol=2e-3)
    no_lag, _ = _engine(plant).step(np.zeros(4), TAU, 0.05)
    assert np.abs(x[2:]).max() < 0.8 * np.abs(no_lag[2:]).max()  # less impulse delivered
    lagged_a, _ = _engine("analytic", motor_lag=lag).step(np.zeros(4), TAU, 0.05)
    np.testing.assert_allclose(x, lagged_a, atol=1e-4)  # both engines agree


@pytest.mark.parametrize("bad, match", [
    (dict(mass_scale=0.0), "mass_scale"), (dict(damping_scale=-1.0), "damping_scale"),
    (dict(coulomb_friction=math.nan), "coulomb_friction"), (dict(motor_lag=-0.1), "motor_lag"),
    (dict(armature="x"), "armature")])
def test_bad_knobs_name_the_parameter(bad, match):
    with pytest.raises(ValueError, match=match):
        PlantKnobs(**bad)


def test_sensor_noise_is_seeded_gaussian_on_positions_and_velocities():
    knobs = SensorKnobs(position_noise=1e-3, velocity_noise=5e-3)
    q, v = np.array([0.1, -0.2]), np.array([0.5, 0.0])
    a = [SensorModel(knobs, np.random.default_rng(7)).measure(q, q, v) for _ in range(2)]
    assert a[0] == a[1]  # same seed, same noise
    model = SensorModel(knobs, np.random.default_rng(0))
    draws = np.array([sum(model.measure(q, q, v), []) for _ in range(4000)])
    np.testing.assert_allclose(draws.mean(0), [0.1, -0.2, 0.5, 0.0], atol=5e-4)
    np.testing.assert_allclose(draws.std(0), [1e-3, 1e-3, 5e-3, 5e-3], rtol=0.06)
    exact = SensorModel(SensorKnobs(), np.random.default_rng(0)).measure(q, q + 7.0, v)
    assert exact == (q.tolist(), v.tolist())  # off: the wrapped truth as it is


def test_encoder_quantizes_to_its_resolution():
    assert SensorKnobs(encoder_bits=12).resolution == pytest.approx(1.534e-3, rel=1e-3)
    model = SensorModel(SensorKnobs(encoder_bits=12), np.random.default_rng(0))
    q = np.array([0.1234567, -1.0])
    pos, _ = model.measure(q, q, np.zeros(2))
    counts = np.array(pos) / (2 * math.pi / 4096)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.abs(np.array(pos) - q).max() <= math.pi / 4096 + 1e-12
    assert pos != q.tolist()


def test_unwrapped_positions_and_missing_velocities():
    wrapped, turned = np.array([0.1, -3.0]), np.array([0.1 + 2 * math.pi, -3.0])
    q, v = SensorModel(SensorKnobs(unwrapped=True), None).measure(wrapped, turned, [1.0, 2.0])
    assert q == pytest.approx([2 * math.pi + 0.1, -3.0]) and v == [1.0, 2.0]
    q, v = SensorModel(SensorKnobs(velocity_output="none"), None).measure(wrapped, turned,
                                                                           [1.0, 2.0])
    assert q == pytest.approx([0.1, -3.0]) and v == []
    _, v = SensorModel(SensorKnobs(velocity_output="nan_filled"), None).measure(wrapped, turned,
                                                                          [1.0, 2.0])
    assert len(v) == 2 and all(math.isnan(x) for x in v)
    # quantized but reported wrapped: wrapped again after counting the accumulated angle
    q, _ = SensorModel(SensorKnobs(encoder_bits=14), None).measure(wrapped, turned, [0, 0])
    assert q[0] == pytest.approx(0.1, abs=4e-4)
    with pytest.raises(ValueError, match="velocity_output"):
        SensorKnobs(velocity_output="zero")
    with pytest.raises(ValueError, match="encoder_bits"):
        SensorKnobs(encoder_bits=-1)


def test_plant_without_timeout_holds_the_last_command_indefinitely():
    ns = 1_000_000_000
    held = EventDrivenPlant(make_engine(), [0.0, 0.0, 0.0, 0.0], 0, None)
    timed = EventDrivenPlant(make_engine(), [0.0, 0.0, 0.0, 0.0], 0, ns // 4)
    for plant in (held, timed):
        plant.command(0, np.array([0.2, -0.1]))
    s_held, s_timed = held.advance_to(60 * ns), timed.advance_to(60 * ns)
    assert list(s_held.torque) == [0.2, -0.1] and held.watchdog.trips == 0
    assert list(s_timed.torque) == [0.0, 0.0] and timed.watchdog.trips == 1
    assert SimConfig(hardware_profile="ros2_control").watchdog_timeout_ns is None
    assert SimConfig().watchdog_timeout_ns == SimConfig().command_timeout_ns


def test_plant_accumulates_angles_and_reports_the_applied_torque():
    ns = 1_000_000_000
    engine = make_engine(knobs=PlantKnobs(motor_lag=0.05))
    plant = EventDrivenPlant(engine, [3.0, 0.0, 0.0, 0.0], 0, None)
    plant.command(0, np.array([1.5, 0.0]))
    s = plant.advance_to(ns // 100)
    assert s.motor[0] == pytest.approx(1.5 * (1 - math.exp(-0.2)), rel=1e-9)
    assert list(s.torque) == [1.5, 0.0]
    s = plant.advance_to(3 * ns)
    assert s.positions[0] > math.pi + 1.0  # turned past π: accumulated ...
    assert -math.pi <= s.x[0] < math.pi  # ... while the state stays wrapped
    assert (s.positions[0] - s.x[0]) / (2 * math.pi) == pytest.approx(
        round((s.positions[0] - s.x[0]) / (2 * math.pi)), abs=1e-9)
    plant.reset(3 * ns, [0.5, 0.0, 0.0, 0.0])
    s = plant.advance_to(3 * ns)
    assert list(s.positions) == [0.5, 0.0] and list(s.motor) == [0.0, 0.0]


def test_sim_config_validates_the_plant_and_knob_parameters():
    cfg = SimConfig(plant="analytic", coulomb_friction=0.05, encoder_bits=12,
                    velocity_output="nan_filled", unwrapped_positions=True)
    assert cfg.plant_knobs.coulomb_friction == 0.05 and cfg.sensor_knobs.encoder_bits == 12
    assert cfg.engine().name == "analytic"
    for bad, match in [(dict(plant="ode"), "'plant'"), (dict(model="x.xml"), "'model'"),
                       (dict(mass_scale=-2.0), "'mass_scale'"),
                       (dict(velocity_output="zero"), "'velocity_output'"),
                       (dict(encoder_bits=2.5), "'encoder_bits'"),
                       (dict(plant="mujoco", arm=ArmParameters(m1=2.0)), "'arm.\\*'")]:
        with pytest.raises(ValueError, match=match):
            SimConfig(**bad)
