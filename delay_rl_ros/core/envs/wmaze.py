"""W-maze grid worlds with integer control delay (Schuitema et al. 2010, Sec. IV-A).

Layouts are ASCII strings, one text line per grid row:

* ``#`` wall (cannot be entered),
* ``.`` free cell (a possible start cell),
* ``G`` goal cell (entering it ends the episode).

The edge of the grid is a wall too: a move off the grid, like a move into ``#``, leaves the agent
where it is. Free and goal cells are numbered row-major (walls get no number). Actions are
``0`` up, ``1`` right, ``2`` down, ``3`` left; every action costs a reward of −1, the only reward
of the task ("the only reward in the system is −1 for every action").

Two layouts are provided (see ``docs/ENVIRONMENTS.md`` for their provenance):

* :data:`LARGE_WMAZE_LAYOUT` — the *large* W-maze of the paper: 7×11, three arms 3 cells wide,
  a 3-cell goal region at the top of the middle arm, 60 start cells.
* :data:`WMAZE_LAYOUT` — a reconstruction of the original, narrow W-maze of Walsh, Nouri, Li and
  Littman (2009): the same shape with 1-cell-wide corridors and a 1-cell goal.

:func:`maze_step` is the numba kernel for jitted experiment loops; :class:`DelayedGridMazeEnv`
is a Gymnasium environment that executes each action a fixed number of steps late.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np

from delay_rl_ros.core.envs.gym_base import Discrete, EnvBase

__all__ = [
    "ACTION_NAMES",
    "DOWN",
    "LARGE_WMAZE",
    "LARGE_WMAZE_LAYOUT",
    "LEFT",
    "REWARD_PER_ACTION",
    "RIGHT",
    "UP",
    "WMAZE",
    "WMAZE_LAYOUT",
    "DelayedGridMazeEnv",
    "GridMaze",
    "maze_step",
    "optimal_total_trial_time",
    "render_layouts",
    "shortest_path_lengths",
]

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
ACTION_NAMES = ("up", "right", "down", "left")
_MOVES = ((-1, 0), (0, 1), (1, 0), (0, -1))  # (d_row, d_col) per action
REWARD_PER_ACTION = -1.0

WALL, FREE, GOAL = "#", ".", "G"

LARGE_WMAZE_LAYOUT = """\
####GGG####
...#...#...
...#...#...
...#...#...
...........
...........
...........
"""
"""Large W-maze (7 rows × 11 columns): 3 goal cells in the top row, arms 3 cells wide in rows
1–3 (walls at columns 3 and 7), a 3-row corridor joining the arms; 60 start cells."""

WMAZE_LAYOUT = """\
###G###
.##.##.
.##.##.
.##.##.
.......
"""
"""Narrow W-maze (5 rows × 7 columns), reconstructed: 1-cell arms and corridor, 1 goal cell
at the top of the middle arm; 16 start cells."""


def _parse_layout(layout: str) -> list[str]:
    rows = [line.strip() for line in layout.strip().splitlines()]
    if not rows or not rows[0]:
        raise ValueError("layout must contain at least one row")
    if any(len(row) != len(rows[0]) for row in rows):
        raise ValueError(f"layout rows must all have the same length, got {[len(r) for r in rows]}")
    bad = sorted(set("".join(rows)) - {WALL, FREE, GOAL})
    if bad:
        raise ValueError(f"layout may only contain '#', '.' and 'G', got {bad}")
    return rows


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class GridMaze:
    """A deterministic grid maze built from an ASCII ``layout`` (see the module docstring).

    Derived, read-only attributes: ``shape`` (rows, columns), ``n_cells`` (non-wall cells, goal
    included), ``goal_mask`` (bool per cell), ``start_cells`` (the free non-goal cells, int64),
    ``next_cell`` (int32 ``[n_cells, 4]``, successor per action) and ``positions``
    (``[n_cells, 2]`` row/column per cell). Every cell must be able to reach a goal cell.
    """

    layout: str
    name: str = ""
    shape: tuple[int, int] = field(init=False)
    n_cells: int = field(init=False)
    goal_mask: np.ndarray = field(init=False, repr=False)
    start_cells: np.ndarray = field(init=False, repr=False)
    next_cell: np.ndarray = field(init=False, repr=False)
    positions: np.ndarray = field(init=False, repr=False)
    _index: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        rows = _parse_layout(self.layout)
        n_rows, n_cols = len(rows), len(rows[0])
        index = np.full((n_rows, n_cols), -1, dtype=np.int64)
        positions = [(r, c) for r in range(n_rows) for c in range(n_cols) if rows[r][c] != WALL]
        for cell, (r, c) in enumerate(positions):
            index[r, c] = cell
        goal_mask = np.array([rows[r][c] == GOAL for r, c in positions], dtype=np.bool_)
        if not goal_mask.any():
            raise ValueError("layout must contain at least one goal cell 'G'")
        if goal_mask.all():
            raise ValueError("layout must contain at least one free cell '.'")
        next_cell = np.empty((len(positions), 4), dtype=np.int32)
        for cell, (r, c) in enumerate(positions):
            for action, (dr, dc) in enumerate(_MOVES):
                nr, nc = r + dr, c + dc
                inside = 0 <= nr < n_rows and 0 <= nc < n_cols
                next_cell[cell, action] = index[nr, nc] if inside and index[nr, nc] >= 0 else cell
        derived = {
            "shape": (n_rows, n_cols),
            "n_cells": len(positions),
            "goal_mask": _readonly(goal_mask),
            "start_cells": _readonly(np.flatnonzero(~goal_mask).astype(np.int64)),
            "next_cell": _readonly(next_cell),
            "positions": _readonly(np.array(positions, dtype=np.int64).reshape(-1, 2)),
            "_index": _readonly(index),
        }
        for key, value in derived.items():
            object.__setattr__(self, key, value)
        unreachable = np.flatnonzero(shortest_path_lengths(self) < 0)
        if unreachable.size:
            cells = [self.position_of(int(c)) for c in unreachable]
            raise ValueError(f"layout has cells that cannot reach the goal: {cells}")

    def cell_of(self, row: int, col: int) -> int:
        """Cell index of grid position ``(row, col)``; ``ValueError`` for walls or off the grid."""
        n_rows, n_cols = self.shape
        if not (0 <= row < n_rows and 0 <= col < n_cols) or self._index[row, col] < 0:
            raise ValueError(f"(row, col) = ({row}, {col}) is not a free or goal cell")
        return int(self._index[row, col])

    def position_of(self, cell: int) -> tuple[int, int]:
        """Grid position ``(row, col)`` of cell index ``cell``."""
        if not 0 <= cell < self.n_cells:
            raise ValueError(f"cell must be in [0, {self.n_cells}), got {cell}")
        row, col = self.positions[cell]
        return int(row), int(col)

    def to_ascii(self, agent_cell: int | None = None) -> str:
        """The layout as text, with the agent drawn as ``A`` at ``agent_cell`` if given."""
        grid = [list(row) for row in _parse_layout(self.layout)]
        if agent_cell is not None:
            row, col = self.position_of(agent_cell)
            grid[row][col] = "A"
        return "\n".join("".join(row) for row in grid) + "\n"


@numba.njit(cache=True)
def maze_step(
    next_cell: np.ndarray, goal_mask: np.ndarray, cell: int, action: int
) -> tuple[int, float, bool]:
    """One undelayed move: ``(next cell, reward −1, whether the next cell is a goal)``."""
    nxt = next_cell[cell, action]
    return nxt, REWARD_PER_ACTION, goal_mask[nxt]


def shortest_path_lengths(maze: GridMaze) -> np.ndarray:
    """BFS number of actions from every cell to the nearest goal (0 on goals, −1 if unreachable)."""
    predecessors: list[list[int]] = [[] for _ in range(maze.n_cells)]
    for cell in range(maze.n_cells):
        for nxt in set(maze.next_cell[cell].tolist()) - {cell}:
            predecessors[nxt].append(cell)
    dist = np.full(maze.n_cells, -1, dtype=np.int64)
    frontier = deque(np.flatnonzero(maze.goal_mask).tolist())
    dist[list(frontier)] = 0
    while frontier:
        cell = frontier.popleft()
        for prev in predecessors[cell]:
            if dist[prev] < 0:
                dist[prev] = dist[cell] + 1
                frontier.append(prev)
    return dist


def optimal_total_trial_time(maze: GridMaze) -> int:
    """Sum over all start cells of the undelayed shortest path length to the goal.

    A lower bound on the paper's performance measure (sum of greedy trial times from every start
    cell); 405 for :data:`LARGE_WMAZE`.
    """
    return int(shortest_path_lengths(maze)[maze.start_cells].sum())


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


class DelayedGridMazeEnv(EnvBase):
    """A :class:`GridMaze` whose actions take effect ``delay_steps`` steps late.

    Delay semantics (paper eq. 7, integer delay τ = ``delay_steps``): the action executed at
    step k of an episode is the action chosen τ steps earlier, a_{k−τ}. In the first τ steps no
    earlier action of the episode exists, so the first action a_0 is executed; in short, step k
    executes a_{max(k−τ, 0)}. With τ = 0 every action is executed at once. The observation (the
    current cell) is not delayed. Each step returns reward −1 and ``info["executed_action"]``.

    The episode terminates when a goal cell is entered and is truncated after ``max_steps``
    steps (if given). Each reset starts at ``options["start_cell"]``, else at the constructor's
    ``start_cell``, else at a uniformly random cell of ``maze.start_cells``.
    """

    metadata = {"render_modes": ["ansi"]}

    def __init__(
        self,
        maze: GridMaze,
        delay_steps: int = 2,
        max_steps: int | None = None,
        start_cell: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.maze = maze
        self.delay_steps = _check_int("delay_steps", delay_steps, 0)
        self.max_steps = None if max_steps is None else _check_int("max_steps", max_steps, 1)
        self.start_cell = (
            None if start_cell is None else self._check_start("start_cell", start_cell)
        )
        if render_mode not in (None, "ansi"):
            raise ValueError(f"render_mode must be None or 'ansi', got {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = Discrete(maze.n_cells)
        self.action_space = Discrete(4)
        self._cell: int | None = None
        self._pending: deque[int] = deque()
        self._steps = 0
        self._done = True

    def _check_start(self, name: str, cell: Any) -> int:
        if isinstance(cell, bool) or not isinstance(cell, (int, np.integer)):
            raise ValueError(f"{name} must be an integer cell index, got {cell!r}")
        if int(cell) not in self.maze.start_cells:
            raise ValueError(
                f"{name} must be one of the maze's start cells (free, non-goal), got {cell}"
            )
        return int(cell)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        """Start an episode; returns ``(cell, {"start_cell": cell})``."""
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"start_cell"}
        if unknown:
            raise ValueError(f"options may only contain 'start_cell', got {sorted(unknown)}")
        if options.get("start_cell") is not None:
            cell = self._check_start("options['start_cell']", options["start_cell"])
        elif self.start_cell is not None:
            cell = self.start_cell
        else:
            starts = self.maze.start_cells
            cell = int(starts[self.np_random.integers(len(starts))])
        self._cell = cell
        self._pending.clear()
        self._steps = 0
        self._done = False
        return cell, {"start_cell": cell}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Choose ``action``; the action executed now is a_{max(k−τ, 0)} (see the class doc)."""
        if self._done:
            raise RuntimeError("the episode has ended (or never started): call reset() first")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in [0, 4), got {action!r}")
        if self._steps == 0:
            self._pending.extend([int(action)] * self.delay_steps)
        self._pending.append(int(action))
        executed = self._pending.popleft()
        nxt, reward, terminated = maze_step(
            self.maze.next_cell, self.maze.goal_mask, self._cell, executed
        )
        self._cell = int(nxt)
        self._steps += 1
        truncated = not terminated and self.max_steps is not None and self._steps >= self.max_steps
        self._done = bool(terminated or truncated)
        return self._cell, float(reward), bool(terminated), truncated, {"executed_action": executed}

    def render(self) -> str | None:
        """With ``render_mode="ansi"``: the maze as text with the agent as ``A``."""
        if self.render_mode != "ansi":
            return None
        return self.maze.to_ascii(self._cell)


LARGE_WMAZE = GridMaze(LARGE_WMAZE_LAYOUT, name="large W-maze")
WMAZE = GridMaze(WMAZE_LAYOUT, name="W-maze")


def render_layouts(path: str | Path, mazes: tuple[GridMaze, ...] = (WMAZE, LARGE_WMAZE)) -> Path:
    """Draw ``mazes`` side by side (walls, goal, BFS distance per cell) to a PNG at ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure

    widths = [maze.shape[1] for maze in mazes]
    fig = Figure(figsize=(0.55 * sum(widths) + 1.2 * len(mazes), 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(mazes), width_ratios=widths, squeeze=False)[0]
    cmap = ListedColormap(["#2f3542", "#ffffff", "#7bed9f"])  # wall, free, goal
    for ax, maze in zip(axes, mazes, strict=True):
        kind = np.zeros(maze.shape, dtype=np.int64)
        rows, cols = maze.positions[:, 0], maze.positions[:, 1]
        kind[rows, cols] = np.where(maze.goal_mask, 2, 1)
        ax.imshow(kind, cmap=cmap, vmin=0, vmax=2)
        dist = shortest_path_lengths(maze)
        for cell, (row, col) in enumerate(maze.positions):
            text = "G" if maze.goal_mask[cell] else str(dist[cell])
            ax.text(col, row, text, ha="center", va="center", fontsize=9)
        ax.set_xticks(np.arange(-0.5, maze.shape[1]), minor=True)
        ax.set_yticks(np.arange(-0.5, maze.shape[0]), minor=True)
        ax.grid(which="minor", color="#a4b0be", linewidth=0.6)
        ax.tick_params(which="both", length=0)
        ax.set_xticks(range(maze.shape[1]))
        ax.set_yticks(range(maze.shape[0]))
        ax.set_title(
            f"{maze.name}: {len(maze.start_cells)} start cells, "
            f"{int(maze.goal_mask.sum())} goal\noptimal total trial time "
            f"{optimal_total_trial_time(maze)}",
            fontsize=10,
        )
    fig.suptitle("W-mazes (numbers: shortest path length to the goal, in actions)", fontsize=11)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path
