"""Action-value functions as sparse linear maps: a table for grid worlds, tile coding for arms.

Both (and ``HybridTileQ``, two tile codings of one augmented pair) expose the same small
protocol used by ``TDAgent`` and by the offline loops:
``weights`` (flat float64), ``n_active`` (features per pair), ``n_actions`` (discrete grid),
``features(state, action)`` and ``grid_values(state)``.
"""

from __future__ import annotations

import numba
import numpy as np

from delay_rl_ros.core.learning.td import q_value
from delay_rl_ros.core.learning.tile_coding import (
    TileCoder,
    action_coordinates,
    grid_coordinates,
    grid_features,
    scale_point,
    tile_features,
)
from delay_rl_ros.core.timing.effective_action import split_delay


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


@numba.njit(cache=True)
def predicted_effective_grid(past, grid, n, f, out) -> bool:
    """ē(i, a) for every grid action ``a`` into ``out`` (rows): eq. (9) generalised to
    τ = n + f, ``ē = f·a_{k−n−1} + (1 − f)·a_{k−n}`` with ``a_k = a`` and ``a_{k−j}`` the
    augmented state's ``past`` torques (flat, newest first: ``a_{k−1}`` at ``past[0:2]``).
    Beyond the oldest torque the state holds, the oldest stands in (``augment_steps`` shorter
    than the delay). Returns whether ē depends on ``a`` (n = 0); if not, only row 0 is
    written."""
    nj = grid.shape[1]
    m = past.shape[0] // nj
    rows = grid.shape[0] if n == 0 else 1
    for a in range(rows):
        for j in range(nj):
            if n == 0:
                new = grid[a, j]
            else:
                new = past[min(n, m) * nj - nj + j]
            old = past[min(n + 1, m) * nj - nj + j]
            out[a, j] = f * old + (1.0 - f) * new
    return n == 0


@numba.njit(cache=True)
def tile_q_action_values(weights, state, actions, rows, inv_widths, periods, wrap_tiles,
                         n_tilings, mask, state_buf, coords_buf, feat_buf, out) -> None:
    """Q(state, actions[a]) for the first ``rows`` actions into ``out`` (continuous actions
    that change from step to step, e.g. predicted effective ones); with ``rows`` 1 every
    entry of ``out`` gets row 0's. The state's part of each hash is computed once
    (``grid_features``); ``coords_buf`` is (n_tilings, ≥ rows, action dims)."""
    n_state = state.shape[0]
    for a in range(rows):
        for j in range(actions.shape[1]):
            actions[a, j] *= inv_widths[n_state + j]  # scaled in place, as scale_point does
    action_coordinates(actions, rows, n_state, n_tilings, wrap_tiles, coords_buf)
    scale_point(state, inv_widths[:n_state], periods[:n_state], state_buf)
    grid_features(state_buf, wrap_tiles, coords_buf[:, :rows], n_tilings, mask, feat_buf)
    for a in range(rows):
        out[a] = q_value(weights, feat_buf[a])
    for a in range(rows, out.shape[0]):
        out[a] = out[0]


class HybridTileQ:
    """The hybrid's Q (``agents.HybridAgent``): ``Q(i, a) = w·φ_m(s, â) + w·φ_r(i, a)``.

    One linear function of the augmented pair ``(i, a)``, ``i = (s, a_{k−1}, …, a_{k−m})``,
    with two codings in one weight table:

    * ``memoryless`` codes ``(s, â)``, ``â`` the *effective* action of the pair: dSARSA(λ)'s
      coding, shared by every ``(a_{k−1}, a)`` that acts alike on the plant;
    * ``augmented`` codes ``(i, a)`` (the coding of ``+aug``), whose first
      ``memoryless.state_dims`` values are ``s``.

    For a grid action not yet sent (the policy's scores), ``â`` is predicted from ``i`` by
    eq. (9) at ``delay_steps`` (``predicted_effective_grid``); for an update it is the
    measured one (``features(..., effective=â)``). Both hash into one table (the same memory
    as the other methods); ``n_active`` counts both codings' features.

    ``previous`` (``dSARSA(λ)+hyb-prev``): ``memoryless`` codes ``(s, a_{k−1})`` instead, the
    newest previous action of ``i``: a coding of the augmented state alone, the same for every
    grid action (so it moves no score difference; ``effective`` and ``delay_steps`` are then
    unused).
    """

    def __init__(self, memoryless: TileCodedQ, augmented: TileCodedQ,
                 delay_steps: float, previous: bool = False) -> None:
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
        self.n_active = memoryless.n_active + augmented.n_active  # step size α / n_active
        self.action_grid = memoryless.action_grid
        self.n_actions = memoryless.n_actions
        self.state_dims = augmented.state_dims
        self.action_dims = augmented.action_dims
        self.delay_steps = delay_steps
        self.previous = bool(previous)
        self._predicted = np.empty((self.n_actions, self.action_dims))
        self._values_m = np.empty(self.n_actions)
        self._state_buf = np.empty(memoryless.state_dims)
        self._coords_buf = np.empty((memoryless.n_active, self.n_actions, self.action_dims),
                                    dtype=np.int64)
        self._feat_buf = np.empty((self.n_actions, memoryless.n_active), dtype=np.int64)

    @property
    def delay_steps(self) -> float:
        """τ (steps) at which the policy predicts a grid action's effective action."""
        return self._n + self._f

    @delay_steps.setter
    def delay_steps(self, tau: float) -> None:
        self._n, self._f = split_delay(float(tau))

    def memoryless_state(self, state) -> np.ndarray:
        """``s`` of the augmented state ``i`` (a one-line error for a wrong length)."""
        i = self.augmented._state(state)
        return i[:self.memoryless.state_dims]

    def predicted_effective(self, state, action) -> np.ndarray:
        """ē(i, a): the effective action of sending ``action`` in augmented state ``i``."""
        i = self.augmented._state(state)
        if np.ndim(action) == 0:
            action = self.action_grid[int(action)]
        a = np.array(action, dtype=np.float64).reshape(1, self.action_dims)  # writable: one
        # signature of the kernel for grid rows and measured torques alike
        out = np.empty((1, self.action_dims))
        predicted_effective_grid(i[self.memoryless.state_dims:], a, self._n, self._f, out)
        return out[0]

    def previous_action(self, state) -> np.ndarray:
        """``a_{k−1}`` of the augmented state ``i`` (what ``previous`` codes)."""
        i = self.augmented._state(state)
        n = self.memoryless.state_dims
        return i[n:n + self.action_dims]

    def features(self, state, action, effective=None) -> np.ndarray:
        """Active features of the pair: the memoryless ones of ``(s, â)`` (``effective``, or
        predicted when None; ``previous``: of ``(s, a_{k−1})``), then the augmented ones of
        ``(i, a)`` (``Q = Σ w``)."""
        if self.previous:
            eff = self.previous_action(state)
        else:
            eff = self.predicted_effective(state, action) if effective is None else effective
        return np.concatenate([self.memoryless.features(self.memoryless_state(state), eff),
                               self.augmented.features(state, action)])

    def grid_values(self, state) -> np.ndarray:
        """Q(i, a) for every grid action, ``â`` predicted (the policy's scores)."""
        i = self.augmented._state(state)
        s = i[:self.memoryless.state_dims]
        if self.previous:
            base = self.memoryless.value(s, self.previous_action(i))
            return base + self.augmented.grid_values(i)
        rows = self.n_actions if predicted_effective_grid(
            i[self.memoryless.state_dims:], self.action_grid, self._n, self._f,
            self._predicted) else 1
        c = self.memoryless.coder
        tile_q_action_values(self.weights, s, self._predicted, rows, c.inv_widths, c.periods,
                             c.wrap_tiles, c.n_tilings, c.mask, self._state_buf,
                             self._coords_buf, self._feat_buf, self._values_m)
        return self._values_m + self.augmented.grid_values(i)

    def value(self, state, action, effective=None) -> float:
        return float(q_value(self.weights, self.features(state, action, effective)))
