"""Joint states as ros2_control sends them (core/live/joint_state_filter.py): NaN or missing
velocities estimated from stamped positions, continuous joints wrapped to (−π, π]."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from delay_rl_ros.core.live.input_checks import InputError, JointStateReader
from delay_rl_ros.core.live.joint_state_filter import (
    JointStateFilter,
    VelocityEstimator,
    continuous_flags,
    continuous_joints_from_urdf,
    wrap_angle,
)

URDF = Path(__file__).resolve().parents[1] / "urdf"
ROS2_CONTROL_URDF = URDF / "two_link_arm_ros2_control.urdf"


@pytest.mark.parametrize("q, wrapped", [
    (0.1, 0.1), (math.pi, math.pi), (-math.pi, math.pi), (2 * math.pi + 0.1, 0.1),
    (-2 * math.pi - 0.1, -0.1), (7 * math.pi, math.pi), (3 * math.pi / 2, -math.pi / 2)])
def test_wrap_angle_is_half_open(q, wrapped):
    assert wrap_angle(q) == pytest.approx(wrapped, abs=1e-12)


def _trajectory(t):
    """A swinging joint: both velocity and acceleration change."""
    return 1.2 * np.sin(3.0 * t) + 0.5 * t, 3.6 * np.cos(3.0 * t) + 0.5


def test_position_only_with_noise_and_irregular_stamps_gives_the_velocity():
    """500 Hz with ±30 % stamp jitter, 1 mrad noise, then a 12-bit quantizer: the estimate
    stays within a small error of the true velocity (lag ≈ window/2 accounted)."""
    rng = np.random.default_rng(1)
    dt = 0.002 * (1 + rng.uniform(-0.3, 0.3, 3000))
    t = 1.0 + np.cumsum(dt)
    q, v = _trajectory(t)
    step = 2 * math.pi / 4096
    measured = np.round((q + rng.normal(0, 1e-3, t.size)) / step) * step
    est = VelocityEstimator(window=0.02)
    out = np.array([est.update(ti, qi) for ti, qi in zip(t, measured, strict=True)])
    _, v_lagged = _trajectory(t - 0.01)  # the fit's centre is window/2 back
    err = out[50:] - v_lagged[50:]
    assert np.sqrt(np.mean(err ** 2)) < 0.12  # ≈ 0.06 rad/s of noise (docstring figure)
    raw_diff = np.diff(measured) / np.diff(t)  # what a two-sample difference would give
    assert np.std(raw_diff - v[1:]) > 5 * np.sqrt(np.mean(err ** 2))


def test_the_first_sample_and_a_reset_give_zero_then_a_real_estimate():
    est = VelocityEstimator(window=0.02)
    assert est.update(1.0, 0.5) == 0.0 and not est.ready
    assert est.update(1.01, 0.52) == pytest.approx(2.0)  # the two-sample case
    assert est.ready
    est.reset()
    assert not est.ready and est.update(1.02, 9.0) == 0.0  # no 850 rad/s spike
    assert est.update(1.03, 9.01) == pytest.approx(1.0)


def test_a_gap_or_a_stamp_going_back_restarts_the_estimate():
    est = VelocityEstimator(window=0.02, max_gap=0.1)
    est.update(1.0, 0.0)
    est.update(1.01, 0.01)
    assert est.update(2.0, 5.0) == 0.0 and est.restarts == 1  # a 1 s gap
    est.update(2.01, 5.01)
    assert est.update(0.5, 0.0) == 0.0 and est.restarts == 2  # a restarted source
    assert est.update(0.5, 0.0) == 0.0 and est.restarts == 3  # a duplicate stamp


def test_a_continuous_joint_wrapped_by_the_hardware_gives_no_spike():
    est = VelocityEstimator(window=0.02, continuous=True)
    t = np.arange(0, 0.1, 0.002)
    q = 3.0 + 2.0 * t
    wrapped = [wrap_angle(x) for x in q]  # crosses π at t ≈ 0.07
    out = [est.update(ti, qi) for ti, qi in zip(t, wrapped, strict=True)]
    np.testing.assert_allclose(out[1:], 2.0, rtol=1e-6)


def test_the_filter_wraps_continuous_joints_and_fills_only_missing_velocities():
    f = JointStateFilter([True, False])
    q, v = f.update(1.0, [2 * math.pi + 0.1, 2 * math.pi + 0.1], [math.nan, 0.7])
    assert q == pytest.approx([0.1, 2 * math.pi + 0.1]) and v == [0.0, 0.7]
    q, v = f.update(1.01, [2 * math.pi + 0.12, 2 * math.pi + 0.1], [math.nan, 0.7])
    assert q[0] == pytest.approx(0.12) and v == pytest.approx([2.0, 0.7])
    q, v = f.update(1.02, [2 * math.pi + 0.14, 2 * math.pi + 0.1])  # no velocities at all
    assert v == pytest.approx([2.0, 0.0], abs=1e-9) and f.estimated == 4
    with pytest.raises(ValueError, match="expected 2 positions"):
        f.update(1.03, [0.0], [])


def test_the_reader_passes_missing_velocities_only_when_estimation_is_on():
    names = ["joint1", "joint2"]
    strict = JointStateReader(names)
    with pytest.raises(InputError, match="NaN"):
        strict.read(names, [0.1, 0.2], [math.nan, 0.0])
    with pytest.raises(InputError, match="one velocity"):
        strict.read(names, [0.1, 0.2], [])
    reader = JointStateReader(names, estimate_velocity=True)
    x = reader.read(["joint2", "joint1"], [0.2, 0.1], [])
    assert x[:2] == (0.1, 0.2) and all(math.isnan(v) for v in x[2:])
    x = reader.read(names, [0.1, 0.2], [math.nan, 0.3])
    assert math.isnan(x[2]) and x[3] == 0.3
    with pytest.raises(InputError, match="position is NaN"):
        reader.read(names, [math.nan, 0.2], [])
    with pytest.raises(InputError, match="or no velocities"):
        reader.read(names, [0.1, 0.2], [0.0])
    f = JointStateFilter([True, True])
    assert f.state(1.0, reader.read(names, [2 * math.pi + 0.1, 0.2], []))[0] == \
        pytest.approx(0.1)


def test_continuous_joints_come_from_the_urdf_or_the_parameter():
    assert continuous_joints_from_urdf(ROS2_CONTROL_URDF) == ["joint1", "joint2"]
    assert continuous_joints_from_urdf(URDF / "two_link_arm.urdf") == []  # revolute
    assert continuous_flags(["joint1", "joint2"], ["joint2"]) == [False, True]
    with pytest.raises(ValueError, match="not among joint_names"):
        continuous_flags(["joint1", "joint2"], ["jiont2"])
    with pytest.raises(ValueError, match="entities"):
        continuous_joints_from_urdf('<!DOCTYPE r [<!ENTITY a "x">]><robot/>')
    with pytest.raises(ValueError, match="not XML"):
        continuous_joints_from_urdf("<robot>")
