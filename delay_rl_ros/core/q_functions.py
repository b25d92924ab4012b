"""Action-value functions as sparse linear maps: a table for grid worlds, tile coding for arms.

Both (and ``HybridTileQ``, two tile codings summed) expose the same small protocol used by
``TDAgent`` and by the offline loops:
``weights`` (flat float64), ``n_active`` (features per pair), ``n_actions`` (discrete grid),
``features(state, action)`` and ``grid_values(state)``.
"""

from __future__ import annotations

import numba
import numpy as np

from delay_rl_ros.core.td import q_value
from delay_rl_ros.core.tile_coding import (
    TileCoder,
    grid_coordinates,
    grid_features,
    scale_point,
    tile_features,
)


class TabularQ:
    """Q(s, a) for ``n_states`` × ``n_actions`` discrete pairs; feature index ``s·n_a + a``."""

    n_active = 1

    def __init__(self, n_states: int, n_actions: int, initial_value: float = 0.0) -> None:
        if n_states < 1:
            raise ValueError(f"n_states must be >= 1, got {n_states}")
        if n_actions < 1:
            raise ValueError(f"n_actions must be >= 1, got {n_actions}")
        self.n_states = int(n_states)
        self.n_actions = int(n_actions)
        self.weights = np.full(self.n_states * self.n_actions, float(initial_value))

    @property
    def table(self) -> np.ndarray:
        """The weights viewed as a [state, action] table."""
        return self.weights.reshape(self.n_states, self.n_actions)

    def _check(self, state: int, action: int | None = None) -> None:
        if not 0 <= int(state) < self.n_states:
            raise ValueError(f"state must be in [0, {self.n_states}), got {state}")
        if action is not None and not 0 <= int(action) < self.n_actions:
            raise ValueError(f"action must be in [0, {self.n_actions}), got {action}")

    def features(self, state: int, action: int) -> np.ndarray:
        self._check(state, action)
        return np.array([int(state) * self.n_actions + int(action)], dtype=np.int64)

    def grid_values(self, state: int) -> np.ndarray:
        self._check(state)
        return self.table[int(state)].copy()

    def value(self, state: int, action: int) -> float:
        return float(q_value(self.weights, self.features(state, action)))


@numba.njit(cache=True)
def tile_q_grid_values(weights, state, inv_widths, periods, wrap_tiles, grid_coords,
                       n_tilings, mask, state_buf, feat_buf, out) -> None:
    """Q(state, a) for every grid action into ``out`` (feature indices left in ``feat_buf``);
    ``grid_coords`` is the grid's ``tile_coding.grid_coordinates``."""
    n_state = state.shape[0]
    scale_point(state, inv_widths[:n_state], periods[:n_state], state_buf)
    grid_features(state_buf, wrap_tiles, grid_coords, n_tilings, mask, feat_buf)
    for a in range(grid_coords.shape[1]):
        out[a] = q_value(weights, feat_buf[a])


@numba.njit(cache=True)
def tile_q_features(state, action, inv_widths, periods, wrap_tiles, n_tilings, mask,
                    point_buf, out) -> None:
    """Active features of (state, continuous action) into ``out``."""
    n_state = state.shape[0]
    for j in range(n_state):
        point_buf[j] = state[j]
    for j in range(action.shape[0]):
        point_buf[n_state + j] = action[j]
    scale_point(point_buf, inv_widths, periods, point_buf)
    tile_features(point_buf, wrap_tiles, n_tilings, mask, out)


class TileCodedQ:
    """Tile-coded Q(s, a) over a continuous state and a continuous action.

    Args:
        state_widths: tile width per state dimension.
        action_widths: tile width per action dimension (1 Nm in the paper).
        action_grid: [n_actions, action_dims] grid actions that the policy chooses from.
        n_tilings: tilings (16 in the paper); step sizes are divided by this (α per feature).
        table_size: weights in the hash table (power of two).
        state_periods: wrap-around period per state dimension (2π for angles), 0 for none.
    """

    def __init__(self, state_widths, action_widths, action_grid, n_tilings: int = 16,
                 table_size: int = 2**22, state_periods=None, initial_value: float = 0.0) -> None:
        state_widths = np.asarray(state_widths, dtype=np.float64).ravel()
        action_widths = np.asarray(action_widths, dtype=np.float64).ravel()
        grid = np.atleast_2d(np.asarray(action_grid, dtype=np.float64))
        if grid.shape[1] != action_widths.size:
            raise ValueError(f"action_grid must have {action_widths.size} columns, "
                             f"got shape {grid.shape}")
        periods = np.zeros(state_widths.size) if state_periods is None else np.asarray(
            state_periods, dtype=np.float64).ravel()
        if periods.size != state_widths.size:
            raise ValueError(
                f"state_periods must have {state_widths.size} values, got {periods.size}")
        self.coder = TileCoder(np.concatenate([state_widths, action_widths]), n_tilings,
                               table_size, np.concatenate([periods, np.zeros(action_widths.size)]))
        self.state_dims = state_widths.size
        self.action_dims = action_widths.size
        self.n_active = self.coder.n_tilings
        self.action_grid = grid
        self.n_actions = grid.shape[0]
        self.grid_scaled = grid * self.coder.inv_widths[self.state_dims:]
        self.grid_coords = grid_coordinates(self.grid_scaled, self.state_dims,
                                            self.coder.n_tilings, self.coder.wrap_tiles)
        # Tiles are the sum of n_tilings weights: spread the initial value over them.
        self.weights = np.full(self.coder.table_size, float(initial_value) / self.n_active)
        self._state_buf = np.empty(self.state_dims)
        self._point_buf = np.empty(self.coder.dims)
        self._grid_feat = np.empty((self.n_actions, self.n_active), dtype=np.int64)
        self._values = np.empty(self.n_actions)

    def _state(self, state) -> np.ndarray:
        s = np.asarray(state, dtype=np.float64).ravel()
        if s.size != self.state_dims:
            raise ValueError(f"state must have {self.state_dims} values, got {s.size}")
        return s

    def features(self, state, action) -> np.ndarray:
        """Active features of ``(state, action)``; ``action`` is a torque vector or a grid index."""
        if np.ndim(action) == 0:
            action = self.action_grid[int(action)]
        a = np.asarray(action, dtype=np.float64).ravel()
        if a.size != self.action_dims:
            raise ValueError(f"action must have {self.action_dims} values, got {a.size}")
        out = np.empty(self.n_active, dtype=np.int64)
        c = self.coder
        tile_q_features(self._state(state), a, c.inv_widths, c.periods, c.wrap_tiles,
                        c.n_tilings, c.mask, self._point_buf, out)
        return out

    def grid_values(self, state) -> np.ndarray:
        """Q(state, a) for every grid action."""
        c = self.coder
        tile_q_grid_values(self.weights, self._state(state), c.inv_widths, c.periods,
                           c.wrap_tiles, self.grid_coords, c.n_tilings, c.mask,
                           self._state_buf, self._grid_feat, self._values)
        return self._values.copy()

    def value(self, state, action) -> float:
        return float(q_value(self.weights, self.features(state, action)))


class HybridTileQ:
    """The hybrid's Q (``agents.HybridAgent``): ``Q(i, a) = Q_m(s, a) + Q_r(i, a)``.

    ``memoryless`` codes ``(s, a)``, ``augmented`` codes ``(i, a)`` with ``i`` the augmented
    state ``(s, a_{k−1}, …)`` whose first ``memoryless.state_dims`` values are ``s``. Both hash
    into one weight table (``weights``, shared); their different dimension counts keep their
    tiles apart but for hash collisions. States given to this class are augmented.
    """

    def __init__(self, memoryless: TileCodedQ, augmented: TileCodedQ) -> None:
        if augmented.state_dims <= memoryless.state_dims:
            raise ValueError("the augmented coding must have more state dimensions "
                             f"({augmented.state_dims}) than the memoryless one "
                             f"({memoryless.state_dims})")
        if (augmented.weights.size != memoryless.weights.size
                or augmented.n_active != memoryless.n_active
                or not np.array_equal(augmented.action_grid, memoryless.action_grid)):
            raise ValueError("the two codings need the same table size, tilings and grid")
        augmented.weights = memoryless.weights
        self.memoryless = memoryless
        self.augmented = augmented
        self.weights = memoryless.weights
        self.n_active = memoryless.n_active  # per coding: each part's step size is α / n_active
        self.action_grid = memoryless.action_grid
        self.n_actions = memoryless.n_actions
        self.state_dims = augmented.state_dims
        self.action_dims = augmented.action_dims

    def memoryless_state(self, state) -> np.ndarray:
        """``s`` of the augmented state ``i`` (a one-line error for a wrong length)."""
        i = self.augmented._state(state)
        return i[:self.memoryless.state_dims]

    def features(self, state, action) -> np.ndarray:
        """Active features of the sum: the memoryless ones of ``(s, a)``, then the augmented
        ones of ``(i, a)`` (``Q = Σ w`` over them)."""
        return np.concatenate([self.memoryless.features(self.memoryless_state(state), action),
                               self.augmented.features(state, action)])

    def grid_values(self, state) -> np.ndarray:
        """Q(i, a) = Q_m(s, a) + Q_r(i, a) for every grid action (the policy's scores)."""
        return (self.memoryless.grid_values(self.memoryless_state(state))
                + self.augmented.grid_values(state))

    def value(self, state, action) -> float:
        return (self.memoryless.value(self.memoryless_state(state), action)
                + self.augmented.value(state, action))
