"""Per-run data of an experiment, compact (issue 20): ``figN_runs.npz``, one file per experiment.

A figure CSV holds every measurement (up to 130 MB); this file keeps, per run, what the tables
and figures of docs/RESULTS.md need, in a compressed ``.npz`` read with ``allow_pickle=False``
(plain arrays only, strings as fixed-width unicode, nothing that runs code):

* identity: ``method``, ``lam``, ``alpha``, ``delay`` (τ_d in steps), ``jitter``, ``effective``,
  ``run`` (index), ``seed`` (−1: unknown), ``goal``, ``table_size``;
* ``final``: the run's final performance exactly as the summary computes it from the full data
  (arm: mean return of the last 10 % of episodes; W-maze: mean of the evaluations in the last
  half of learning), so it is not re-derived from blocks;
* ``curves`` (runs × points, NaN past a run's end) at ``x``: arm figures: the mean return per
  block of ``BLOCK_EPISODES`` episodes, ``x`` = the block's last episode (the last block of a
  run whose length is no multiple of it is shorter); Fig. 4: every greedy evaluation (every
  ``eval_every`` = 10⁴ learning steps: the CSV's own resolution), ``x`` = learning steps;
  Fig. 3: no curve (its CSV holds each run's final only);
* ``length`` (episodes or evaluations of each run), ``diverged``;
* ``census_*`` (arm, where the run counted its hash-table tiles): ``table_size``,
  ``distinct_tiles``, ``distinct_weights``, ``table_fill``, ``collision_rate``; NaN: none;
* ``settings``: JSON text: the figure, the block size, the experiment's config (from
  ``figN.json``, null without it) and the source CSV's name.

``from_csv`` builds it from a figure CSV and the ``figN.json`` beside it (seeds, goal, census);
the runner writes it the same way at the end of every experiment (``report.finish``).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delay_rl_ros.experiments.results import Group, GroupKey, final_arm, load_csv

FORMAT = "delay_rl_ros.run_data/1"
BLOCK_EPISODES = 100
CENSUS_FIELDS = ("table_size", "distinct_tiles", "distinct_weights", "table_fill",
                 "collision_rate")
STR_FIELDS = ("method", "effective", "goal")
FLOAT_FIELDS = ("lam", "alpha", "delay", "jitter", "final")
INT_FIELDS = ("run", "seed", "table_size", "length")


@dataclass
class RunData:
    """The runs of one experiment (or of several pooled batches of one figure), in CSV order."""

    settings: dict
    runs: dict[str, np.ndarray]  # identity and per-run fields, one entry per run
    x: np.ndarray  # abscissa of the curves
    curves: np.ndarray  # runs × points
    census: dict[str, np.ndarray]  # CENSUS_FIELDS, NaN where a run has none

    @property
    def figure(self) -> str:
        return str(self.settings["figure"])

    @property
    def kind(self) -> str:
        return "wmaze" if self.figure in ("3", "4") else "arm"

    def __len__(self) -> int:
        return len(self.runs["run"])


def _block_means(returns: np.ndarray, block: int) -> np.ndarray:
    n = len(returns)
    starts = np.arange(0, n, block)
    return np.add.reduceat(np.asarray(returns, dtype=np.float64), starts) / np.diff(
        np.append(starts, n))


def _record_key(rec: dict) -> tuple:
    return (rec["method"], float(rec["alpha"]), float(rec["delay_steps"]),
            float(rec.get("jitter", 0.0)), rec.get("effective", "none"), int(rec["run"]))


def read_metadata(json_path: Path) -> dict | None:
    """The experiment's ``figN.json`` (None when absent); a broken one is an error."""
    try:
        text = json_path.read_text()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise ValueError(f"{json_path}: {exc.strerror or exc}") from None
    try:
        meta = json.loads(text)
    except ValueError as exc:
        raise ValueError(f"{json_path}: not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{json_path}: not an experiment's figN.json")
    return meta


def from_csv(csv_path: Path, meta: dict | None = None) -> RunData:
    """Per-run data of a figure CSV; ``meta`` (its ``figN.json``) adds seeds, goal and census."""
    csv_path = Path(csv_path)
    figure, pairs = load_csv(csv_path)
    if not pairs:
        raise ValueError(f"{csv_path}: no runs")
    config = (meta or {}).get("config")
    records = {_record_key(r): r for r in (meta or {}).get("runs", [])}
    kind = pairs[0][0].kind
    rows: dict[str, list] = {f: [] for f in (*STR_FIELDS, *FLOAT_FIELDS, *INT_FIELDS)}
    rows["diverged"] = []
    census: dict[str, list] = {f: [] for f in CENSUS_FIELDS}
    curves, xs = [], np.zeros(0)
    for job, res in pairs:
        rec = records.get((job.method, job.alpha, float(job.delay), job.jitter, job.effective,
                           job.run), {})
        if kind == "wmaze":
            final = res.tail_performance(job.steps)
            curve = (np.zeros(0) if figure == "3"
                     else np.asarray(res.performance, dtype=np.float64))
            x = np.zeros(0) if figure == "3" else np.asarray(res.eval_steps, dtype=np.float64)
            length = len(res.performance)
        else:
            final = final_arm(res.returns)
            curve = _block_means(res.returns, BLOCK_EPISODES)
            length = len(res.returns)
            x = np.minimum(np.arange(1, len(curve) + 1) * BLOCK_EPISODES, length).astype(float)
        if len(x) > len(xs):
            xs = x
        tiles = rec.get("tiles") or {}
        seed = rec.get("seed", job.seed)
        if kind == "arm":
            goal = rec.get("goal") or (config or {}).get("goal") or "hold"
            table_size = int(tiles.get("table_size") or (config or {}).get("table_size") or -1)
        else:
            goal, table_size = "none", -1
        values = {"method": job.method, "effective": job.effective, "goal": goal,
                  "lam": job.lam, "alpha": job.alpha, "delay": float(job.delay),
                  "jitter": job.jitter, "final": final, "run": job.run,
                  "seed": -1 if seed is None else int(seed),
                  "table_size": table_size,
                  "length": length, "diverged": bool(res.diverged)}
        for f, v in values.items():
            rows[f].append(v)
        for f in CENSUS_FIELDS:
            census[f].append(float(tiles[f]) if f in tiles else math.nan)
        curves.append(curve)
    width = max(len(c) for c in curves)
    stack = np.full((len(curves), width), np.nan)
    for i, c in enumerate(curves):
        stack[i, :len(c)] = c
    settings = {"format": FORMAT, "figure": figure, "kind": kind,
                "block_episodes": BLOCK_EPISODES if kind == "arm" else None,
                "config": config, "source_csv": csv_path.name,
                "complete": (meta or {}).get("complete")}
    return RunData(settings, _typed(rows), xs, stack,
                   {f: np.asarray(v, dtype=np.float64) for f, v in census.items()})


def _typed(rows: dict[str, list]) -> dict[str, np.ndarray]:
    out = {}
    for f, v in rows.items():
        if f in STR_FIELDS:
            out[f] = np.asarray(v, dtype=str)
        elif f in FLOAT_FIELDS:
            out[f] = np.asarray(v, dtype=np.float64)
        elif f in INT_FIELDS:
            out[f] = np.asarray(v, dtype=np.int64)
        else:
            out[f] = np.asarray(v, dtype=bool)
    return out


def save(data: RunData, path: Path) -> Path:
    """Write ``data`` to ``path`` (compressed npz, atomically: a temporary file, a rename)."""
    path = Path(path)
    arrays = {"format": np.asarray(FORMAT), "settings": np.asarray(json.dumps(data.settings)),
              "x": data.x, "curves": data.curves}
    arrays |= {f"run_{k}": v for k, v in data.runs.items()}
    arrays |= {f"census_{k}": v for k, v in data.census.items()}
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    os.replace(tmp, path)
    return path


def is_run_data(path: Path) -> bool:
    """Whether ``path`` is a readable per-run file of this format."""
    try:
        load(path)
    except (ValueError, FileNotFoundError):
        return False
    return True


def load(path: Path) -> RunData:
    """Read a per-run file; anything else (or a damaged one) is a one-line ``ValueError``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # noqa: BLE001 - any damage (zip, zlib, npy header) is bad input
        raise ValueError(f"{path}: not a per-run .npz file ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())})") from None
    if "format" not in arrays or str(arrays["format"]) != FORMAT:
        raise ValueError(f"{path}: not a per-run file of format {FORMAT}")
    try:
        settings = json.loads(str(arrays["settings"]))
        if not isinstance(settings, dict) or "figure" not in settings:
            raise ValueError("settings without a figure")
        runs = {k[4:]: arrays[k] for k in arrays if k.startswith("run_")}
        census = {f: arrays[f"census_{f}"] for f in CENSUS_FIELDS}
        data = RunData(settings, runs, arrays["x"], arrays["curves"], census)
        n = len(runs["run"])
        kinds = {**dict.fromkeys(STR_FIELDS, "U"), **dict.fromkeys(FLOAT_FIELDS, "f"),
                 **dict.fromkeys(INT_FIELDS, "i"), "diverged": "b"}
        if any(runs[f].shape != (n,) or runs[f].dtype.kind != k for f, k in kinds.items()) \
                or data.curves.shape != (n, len(data.x)) or data.curves.dtype.kind != "f" \
                or any(c.shape != (n,) or c.dtype.kind != "f" for c in census.values()):
            raise ValueError("arrays of the wrong shape or type")
    except (KeyError, ValueError, TypeError) as exc:
        raise ValueError(f"{path}: damaged per-run file ({exc})") from None
    return data


def join(parts: list[RunData]) -> RunData:
    """Runs of several files of one figure (batches with their own base seeds), pooled."""
    if len(parts) == 1:
        return parts[0]
    figures = {p.figure for p in parts}
    if len(figures) != 1:
        raise ValueError(f"cannot pool per-run files of different figures: {sorted(figures)}")
    width = max(p.curves.shape[1] for p in parts)
    x = next(p.x for p in parts if p.curves.shape[1] == width)
    curves = np.full((sum(len(p) for p in parts), width), np.nan)
    row = 0
    for p in parts:
        curves[row:row + len(p), :p.curves.shape[1]] = p.curves
        row += len(p)
    runs = {k: np.concatenate([p.runs[k] for p in parts]) for k in parts[0].runs}
    census = {k: np.concatenate([p.census[k] for p in parts]) for k in CENSUS_FIELDS}
    settings = dict(parts[0].settings, pooled=[p.settings for p in parts])
    return RunData(settings, runs, x, curves, census)


def groups(data: RunData) -> list[Group]:
    """The figure's groups (curves), as ``results.group_results`` makes them from the CSV:
    first-seen order, runs sorted by index, curves cut to the shortest run; ``finals`` exact."""
    r = data.runs
    keys = [GroupKey(str(r["method"][i]), float(r["alpha"][i]), float(r["delay"][i]),
                     float(r["jitter"][i]), str(r["effective"][i])) for i in range(len(data))]
    members: dict[GroupKey, list[int]] = {}
    for i, k in enumerate(keys):
        members.setdefault(k, []).append(i)
    out = []
    for key, idx in members.items():
        idx.sort(key=lambda i: int(r["run"][i]))
        n = min(int(np.sum(~np.isnan(data.curves[i]))) for i in idx)
        out.append(Group(key, [int(r["run"][i]) for i in idx], data.x[:n].copy(),
                         data.curves[idx, :n].copy(), r["final"][idx].copy(),
                         r["diverged"][idx].copy()))
    return out


def census_of(data: RunData, group: Group) -> list[int]:
    """Row indices of ``group``'s runs in ``data`` (run order), for its census columns."""
    r = data.runs
    k = group.key
    idx = [i for i in range(len(data))
           if (str(r["method"][i]), float(r["alpha"][i]), float(r["delay"][i]),
               float(r["jitter"][i]), str(r["effective"][i]))
           == (k.method, k.alpha, k.delay, k.jitter, k.effective)]
    return sorted(idx, key=lambda i: int(r["run"][i]))


def default_output(csv_path: Path) -> Path:
    """``figN.csv`` → ``figN_runs.npz`` beside it."""
    return Path(csv_path).with_name(Path(csv_path).stem + "_runs.npz")


def merge_metadata(metas: list[dict | None]) -> dict | None:
    """Several figN.json of one CSV (e.g. a run's first JSON and its ``--resume``'s, which
    lacks the census of the runs it kept): the first config, each run's record with the
    census where any JSON has it."""
    metas = [m for m in metas if m is not None]
    if not metas:
        return None
    records: dict[tuple, dict] = {}
    for m in metas:
        for rec in m.get("runs", []):
            old = records.get(_record_key(rec))
            if old is None or (rec.get("tiles") and not old.get("tiles")):
                records[_record_key(rec)] = rec
    config = next((m["config"] for m in metas if m.get("config")), None)
    return {"config": config, "complete": metas[0].get("complete"),
            "runs": list(records.values())}


def convert(csv_path: Path, out: Path | None = None,
            json_paths: list[Path] | None = None) -> tuple[Path, RunData]:
    """``delay-rl experiment runs``: a figure CSV and its figN.json (``json_paths``, default
    the one beside the CSV) → its per-run file.

    Never overwrites an input or a file that is not a per-run file of this format.
    """
    csv_path = Path(csv_path)
    out = default_output(csv_path) if out is None else Path(out)
    if json_paths:  # named: each must exist; default: the JSON beside the CSV, if any
        json_paths = [Path(p) for p in json_paths]
        for p in json_paths:
            if not p.is_file():
                raise FileNotFoundError(f"--json {p}: no such file")
    else:
        json_paths = [csv_path.with_suffix(".json")]
    if out.suffix != ".npz":
        raise ValueError(f"{out}: the per-run file's name must end in .npz")
    if out.exists():
        same = any(out.resolve() == p.resolve() for p in (csv_path, *json_paths) if p.exists())
        if same or not is_run_data(out):
            raise ValueError(f"{out} exists and is not a per-run file: refusing to overwrite it")
    data = from_csv(csv_path, merge_metadata([read_metadata(p) for p in json_paths]))
    return save(data, out), data
