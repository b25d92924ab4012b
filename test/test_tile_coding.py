"""Tile coding: generalisation between nearby points, hash collisions, wrap-around."""

import math

import numpy as np
import pytest

from delay_rl_ros.core.learning.q_functions import TileCodedQ
from delay_rl_ros.core.learning.tile_coding import TileCoder


def _shared(a, b) -> int:
    return len(set(a.tolist()) & set(b.tolist()))


def test_generalisation_falls_off_linearly_with_distance():
    coder = TileCoder([1.0], n_tilings=16, table_size=2**16)
    base = coder.features([0.3])
    assert _shared(base, coder.features([0.3])) == 16
    # Offsets are 1/16 tile apart in 1-D: moving by m/16 of a tile changes exactly m tilings.
    for m in range(17):
        assert _shared(base, coder.features([0.3 + m / 16 + 1e-9])) == 16 - m
    assert _shared(base, coder.features([5.0])) == 0


def test_multidimensional_neighbours_share_more_than_distant_points():
    coder = TileCoder([0.5, 0.5, 2.0], n_tilings=16)
    x = np.array([0.1, -0.2, 0.7])
    near = _shared(coder.features(x), coder.features(x + [0.05, -0.05, 0.1]))
    far = _shared(coder.features(x), coder.features(x + [0.6, 0.6, 3.0]))
    assert near >= 10 and far == 0


def test_collisions_match_the_hash_expectation():
    """N distinct tiles hashed into M slots: distinct slots ≈ M·(1 − (1 − 1/M)^N)."""
    m, n = 2**14, 12_000
    coder = TileCoder([1.0, 1.0], n_tilings=1, table_size=m)
    idx = {int(coder.features([i % 200 + 0.5, i // 200 + 0.5])[0]) for i in range(n)}
    expected = m * (1 - (1 - 1 / m) ** n)
    # Occupancy variance is below the binomial bound n·p·(1−p) with p the collision rate.
    sd = math.sqrt(n * (1 - expected / n))
    assert abs(len(idx) - expected) < 5 * sd + 1, (len(idx), expected)


def test_tilings_of_one_point_do_not_share_slots_beyond_chance():
    coder = TileCoder([0.1] * 4, n_tilings=16, table_size=2**22)
    rng = np.random.default_rng(0)
    dup = sum(16 - len(set(coder.features(rng.uniform(-3, 3, 4)).tolist())) for _ in range(500))
    assert dup <= 2  # expected ≈ 500·C(16,2)/2^22 ≈ 0.014


def test_angles_wrap_around():
    coder = TileCoder([math.pi / 10, 1.0], n_tilings=16, periods=[2 * math.pi, 0.0])
    shifted = coder.features([0.4 + 2 * math.pi, 0.2])
    np.testing.assert_array_equal(coder.features([0.4, 0.2]), shifted)
    # Just below +π and just above −π are neighbours.
    below_pi, above_minus_pi = [math.pi - 0.01, 0.2], [-math.pi + 0.01, 0.2]
    assert _shared(coder.features(below_pi), coder.features(above_minus_pi)) >= 12
    # Without wrapping they would share nothing.
    flat = TileCoder([math.pi / 10, 1.0], n_tilings=16)
    assert _shared(flat.features(below_pi), flat.features(above_minus_pi)) == 0


def test_wrapped_width_is_adjusted_to_a_whole_number_of_tiles():
    coder = TileCoder([1 / 12], periods=[2 * math.pi])
    assert coder.wrap_tiles[0] == 75
    assert coder.widths[0] == pytest.approx(2 * math.pi / 75)


def test_grid_values_equal_continuous_values_at_grid_points():
    grid = np.array([[a, b] for a in np.linspace(-1.5, 1.5, 5) for b in np.linspace(-1, 1, 5)])
    q = TileCodedQ([math.pi / 10] * 2 + [math.pi] * 2, [1.0, 1.0], grid, 16, 2**20,
                   [2 * math.pi, 2 * math.pi, 0, 0])
    q.weights[:] = np.random.default_rng(1).normal(size=q.weights.size)
    s = np.array([0.3, -2.9, 1.0, -0.5])
    values = q.grid_values(s)
    for a in range(25):
        assert values[a] == pytest.approx(q.value(s, grid[a]))
        np.testing.assert_array_equal(q.features(s, a), q.features(s, grid[a]))
    # An effective action between grid points has its own, blended value.
    between = 0.74 * grid[12] + 0.26 * grid[13]
    assert _shared(q.features(s, between), q.features(s, grid[12])) > 0


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"widths": [0.0]}, "widths"), ({"widths": [1.0], "n_tilings": 0}, "n_tilings"),
    ({"widths": [1.0], "periods": [-1.0]}, "periods")])
def test_invalid_tile_coder_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TileCoder(**kwargs)
