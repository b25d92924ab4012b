"""Hashed tile coding over state and *continuous* action (Sutton & Barto 2018, Sec. 9.5.4).

Offsets follow Sutton's ``tiles3``: tiling ``t`` is displaced by ``t·(2j+1)/n`` tiles in
dimension ``j`` (asymmetric, deterministic). Each tile's integer coordinates are hashed with
splitmix64 into a table of ``2**k`` weights. Angle dimensions wrap around: a dimension with
period ``P`` and requested width ``w`` gets ``round(P/w)`` tiles per period, so its effective
width is ``P/round(P/w)`` (for ``w = π/10`` that is exact; for ``w = 1/12`` rad it is 0.45 % wider).

The action is coded like any other dimension, so ``Q(s, a)`` is defined for the effective
action, which lies *between* grid actions (paper eq. 9). Greedy selection evaluates the grid
reusing the state part of each tiling's hash.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@numba.njit(cache=True, inline="always")
def _mix(h: np.uint64) -> np.uint64:
    """splitmix64 finaliser: a bijection on 64-bit words with good avalanche."""
    h = (h ^ (h >> np.uint64(30))) * _MIX1
    h = (h ^ (h >> np.uint64(27))) * _MIX2
    return h ^ (h >> np.uint64(31))


@numba.njit(cache=True, inline="always")
def _coordinate(scaled: float, tiling: int, dim: int, n_tilings: int, wrap: int) -> int:
    """Integer tile coordinate of one dimension in one tiling (tiles3's offset scheme)."""
    q = np.int64(math.floor(scaled * n_tilings))
    c = (q + tiling * (2 * dim + 1)) // n_tilings
    if wrap > 0:
        c = c % wrap
    return c


@numba.njit(cache=True, inline="always")
def _extend(h: np.uint64, coordinate: int) -> np.uint64:
    return _mix(h + np.uint64(coordinate) + _GOLDEN)


@numba.njit(cache=True)
def tile_features(scaled: np.ndarray, wrap_tiles: np.ndarray, n_tilings: int, mask: int,
                  out: np.ndarray) -> None:
    """Write the ``n_tilings`` active feature indices of a scaled point into ``out``.

    ``scaled`` is the point divided by the tile widths (wrapped dims already in [0, wrap)).
    """
    for t in range(n_tilings):
        h = _mix(np.uint64(t + 1) * _GOLDEN)
        for j in range(scaled.shape[0]):
            h = _extend(h, _coordinate(scaled[j], t, j, n_tilings, wrap_tiles[j]))
        out[t] = np.int64(h & np.uint64(mask))


@numba.njit(cache=True)
def grid_coordinates(grid_scaled: np.ndarray, n_state: int, n_tilings: int,
                     wrap_tiles: np.ndarray) -> np.ndarray:
    """Integer tile coordinates of every grid action in every tiling: ``[t, a, j]``.

    They do not depend on the state, so a Q function computes them once (``grid_features``).
    ``grid_scaled`` is the grid divided by the action tile widths; action dimension ``j`` is
    dimension ``n_state + j`` of the coded point.
    """
    n_actions, action_dims = grid_scaled.shape
    out = np.empty((n_tilings, n_actions, action_dims), dtype=np.int64)
    action_coordinates(grid_scaled, n_actions, n_state, n_tilings, wrap_tiles, out)
    return out


@numba.njit(cache=True)
def action_coordinates(actions_scaled: np.ndarray, rows: int, n_state: int, n_tilings: int,
                       wrap_tiles: np.ndarray, out: np.ndarray) -> None:
    """``grid_coordinates`` of the first ``rows`` actions into ``out[t, a, j]`` (actions that
    change from step to step, e.g. predicted effective ones)."""
    for t in range(n_tilings):
        for a in range(rows):
            for j in range(actions_scaled.shape[1]):
                dim = n_state + j
                out[t, a, j] = _coordinate(actions_scaled[a, j], t, dim, n_tilings,
                                           wrap_tiles[dim])


@numba.njit(cache=True)
def grid_features(state_scaled: np.ndarray, wrap_tiles: np.ndarray, grid_coords: np.ndarray,
                  n_tilings: int, mask: int, out: np.ndarray) -> None:
    """Feature indices of (state, a) for every grid action a: ``out[a, t]``.

    Identical to ``tile_features`` on the concatenated point, but the state part of each
    tiling's hash is computed once instead of once per action, the action coordinates come
    precomputed (``grid_coordinates``), and the first action dimension's part is hashed once
    per run of grid rows sharing it (5 times instead of 25 on the row-major 5×5 grid).
    """
    n_state = state_scaled.shape[0]
    for t in range(n_tilings):
        h_state = _mix(np.uint64(t + 1) * _GOLDEN)
        for j in range(n_state):
            h_state = _extend(h_state, _coordinate(state_scaled[j], t, j, n_tilings, wrap_tiles[j]))
        h_first = h_state
        for a in range(grid_coords.shape[1]):
            if a == 0 or grid_coords[t, a, 0] != grid_coords[t, a - 1, 0]:
                h_first = _extend(h_state, grid_coords[t, a, 0])
            h = h_first
            for j in range(1, grid_coords.shape[2]):
                h = _extend(h, grid_coords[t, a, j])
            out[a, t] = np.int64(h & np.uint64(mask))


@numba.njit(cache=True)
def scale_point(point: np.ndarray, inv_widths: np.ndarray, periods: np.ndarray,
                out: np.ndarray) -> None:
    """Divide by the tile widths; wrapped dimensions (period > 0) are first mapped to [0, P)."""
    for j in range(point.shape[0]):
        x = point[j]
        if periods[j] > 0.0:
            x = x % periods[j]
        out[j] = x * inv_widths[j]


class TileCoder:
    """Hashed tile coder: ``n_tilings`` feature indices in ``[0, table_size)`` per point.

    Args:
        widths: tile width per dimension (same units as the point).
        n_tilings: number of offset tilings (the paper uses 16).
        table_size: number of weights; rounded up to a power of two.
        periods: per dimension, the wrap-around period (e.g. ``2π`` for an angle), or 0.
    """

    def __init__(self, widths, n_tilings: int = 16, table_size: int = 2**22,
                 periods=None) -> None:
        widths = np.asarray(widths, dtype=np.float64).ravel()
        if widths.size == 0 or not np.all(np.isfinite(widths)) or np.any(widths <= 0):
            raise ValueError(f"widths must be finite and > 0, got {widths.tolist()}")
        if int(n_tilings) != n_tilings or n_tilings < 1:
            raise ValueError(f"n_tilings must be an integer >= 1, got {n_tilings}")
        if table_size < n_tilings:
            raise ValueError(f"table_size must be >= n_tilings, got {table_size}")
        periods = np.zeros_like(widths) if periods is None else np.asarray(
            periods, dtype=np.float64).ravel()
        if periods.shape != widths.shape or np.any(periods < 0):
            raise ValueError(
                f"periods must be one value >= 0 per dimension, got {periods.tolist()}")
        wrap_tiles = np.zeros(widths.size, dtype=np.int64)
        for j, period in enumerate(periods):
            if period > 0:
                wrap_tiles[j] = max(1, round(period / widths[j]))
                widths[j] = period / wrap_tiles[j]
        self.dims = widths.size
        self.n_tilings = int(n_tilings)
        self.table_size = 1 << int(math.ceil(math.log2(table_size)))
        self.mask = self.table_size - 1
        self.widths = widths
        self.inv_widths = 1.0 / widths
        self.periods = periods
        self.wrap_tiles = wrap_tiles

    def scale(self, point) -> np.ndarray:
        point = np.asarray(point, dtype=np.float64).ravel()
        if point.size != self.dims:
            raise ValueError(f"point must have {self.dims} values, got {point.size}")
        out = np.empty(self.dims)
        scale_point(point, self.inv_widths, self.periods, out)
        return out

    def features(self, point) -> np.ndarray:
        """The active feature indices (one per tiling) of ``point``."""
        out = np.empty(self.n_tilings, dtype=np.int64)
        tile_features(self.scale(point), self.wrap_tiles, self.n_tilings, self.mask, out)
        return out


# ---------------------------------------------------------------------------------------------
# Tile census: which distinct tiles a run touched, to measure the hash table's collisions.
# ---------------------------------------------------------------------------------------------

#: Mask that keeps 63 bits of a tile's hash: passed as ``mask`` to ``tile_features`` it gives
#: the tile's identity (two distinct tiles share it with probability ~2⁻⁶³); ``& table mask``
#: of that identity is the tile's weight index.
TILE_ID_MASK = (1 << 63) - 1


@numba.njit(cache=True)
def census_new(capacity: int) -> np.ndarray:
    """An empty open-addressing set of tile identities (power-of-two capacity, −1 = empty)."""
    cap = 1
    while cap < capacity:
        cap *= 2
    return np.full(cap, -1, dtype=np.int64)


@numba.njit(cache=True)
def _census_put(table: np.ndarray, key: np.int64) -> bool:
    mask = table.shape[0] - 1
    pos = np.int64(_mix(np.uint64(key)) & np.uint64(mask))
    while True:
        k = table[pos]
        if k == key:
            return False
        if k < 0:
            table[pos] = key
            return True
        pos = (pos + 1) & mask


@numba.njit(cache=True)
def census_add(table: np.ndarray, n: int, keys: np.ndarray) -> tuple[np.ndarray, int]:
    """Add tile identities ``keys`` to the set holding ``n``; grows it (×2) beyond half full.

    Returns the (possibly new) table and the new count.
    """
    for i in range(keys.shape[0]):
        if 2 * (n + 1) > table.shape[0]:
            bigger = census_new(2 * table.shape[0])
            for j in range(table.shape[0]):
                if table[j] >= 0:
                    _census_put(bigger, table[j])
            table = bigger
        if _census_put(table, keys[i]):
            n += 1
    return table, n


def census_stats(tile_ids: np.ndarray, table_size: int) -> dict:
    """Collision figures of the distinct tiles ``tile_ids`` in a table of ``table_size`` weights.

    ``distinct_tiles``: tiles touched; ``distinct_weights``: weights they map to;
    ``table_fill``: distinct_weights / table_size; ``collision_rate``: fraction of the touched
    tiles that share their weight with another touched tile.
    """
    ids = np.asarray(tile_ids, dtype=np.int64)
    slots = ids & np.int64(table_size - 1)
    _, counts = np.unique(slots, return_counts=True)
    n = int(ids.size)
    shared = int(counts[counts > 1].sum())
    return {"table_size": int(table_size), "distinct_tiles": n,
            "distinct_weights": int(counts.size),
            "table_fill": counts.size / table_size,
            "collision_rate": shared / n if n else 0.0}
