"""Parallel experiment runs with crash-safe long-format CSV output.

Each :class:`~delay_rl_ros.experiments.specs.Job` runs on a backend (``backends``: a ``spawn``
process pool, or Ray tasks) as ``execute(job)``, which calls the jitted core runs
(``run_wmaze`` / ``run_arm``; an arm job on another plant or randomized: ``run_plant_arm``).
``streaming.run_jobs`` appends all CSV rows of a run in one write as it finishes, keeps the
finished runs on an interrupt (Ctrl-C or SIGTERM), resumes a partial CSV, and rewrites a
complete one with the runs in job order, so the final CSV is byte-identical for a given seed
whatever the backend, worker count or finishing order.
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delay_rl_ros.experiments.backends import BackendSpec
from delay_rl_ros.experiments.specs import ExperimentConfig, Job, build_jobs
from delay_rl_ros.experiments.streaming import CsvFormat, rewrite_sorted, run_jobs, write_json

WMAZE_CURVE_COLUMNS = ("method", "lambda", "alpha", "delay", "run", "step", "performance",
                       "diverged")
WMAZE_FINAL_COLUMNS = ("method", "lambda", "alpha", "delay", "steps", "run", "seed",
                       "performance", "diverged")
ARM_COLUMNS = ("method", "lambda", "alpha", "delay_steps", "jitter", "effective", "run",
               "episode", "return")


def csv_columns(figure: str) -> tuple[str, ...]:
    """The CSV header of a figure."""
    if figure == "3":
        return WMAZE_FINAL_COLUMNS
    if figure == "4":
        return WMAZE_CURVE_COLUMNS
    return ARM_COLUMNS


@dataclass
class JobResult:
    """What a worker sends back for one run (small: no Q table)."""

    index: int
    elapsed: float  # seconds inside the worker
    eval_steps: np.ndarray | None = None  # W-maze: learning step of each evaluation
    performance: np.ndarray | None = None  # W-maze: sum of greedy trial times per evaluation
    diverged: bool = False
    returns: np.ndarray | None = None  # arm: return of each episode
    mean_delay_s: float = float("nan")  # arm: mean command delay actually simulated
    steps: int = -1  # arm: agent+environment steps done (absorbing episodes end early)
    tiles: dict | None = None  # arm: hash-table census (core.learning.tile_coding.census_stats)

    def tail_performance(self, steps: int) -> float:
        """Fig. 3's measure: mean of the evaluations in the last half of learning."""
        keep = self.eval_steps > steps - steps // 2
        return float(self.performance[keep].mean())

    def agent_steps(self, job: Job) -> int:
        """Learning steps done. A diverged W-maze run stops early; it counts up to its last
        evaluation before the Q-values blew up (a lower bound)."""
        if job.kind == "arm":
            return self.steps if self.steps >= 0 else job.agent_steps
        if not self.diverged:
            return job.steps
        worst = 60 * 300
        real = len(self.performance)
        while real > 0 and self.performance[real - 1] == worst:
            real -= 1
        return real * job.eval_every


def execute(job: Job) -> JobResult:
    """Run one job (in a worker process): the core's jitted run, nothing re-implemented."""
    t0 = time.perf_counter()
    if job.kind == "wmaze":
        from delay_rl_ros.core.envs.wmaze import LARGE_WMAZE
        from delay_rl_ros.core.runs.wmaze import run_wmaze

        steps, perf, _, diverged = run_wmaze(LARGE_WMAZE, job.method, job.alpha,
                                             delay=int(job.delay), n_steps=job.steps,
                                             eval_every=job.eval_every, seed=job.seed)
        return JobResult(job.index, time.perf_counter() - t0, eval_steps=np.asarray(steps),
                         performance=np.asarray(perf), diverged=bool(diverged))
    if job.plant != "analytic" or job.randomize:
        return _execute_on_plant(job, t0)
    from delay_rl_ros.core.runs.arm import run_arm

    info: dict = {}
    returns, mean_delay, _ = run_arm(job.method, delay_steps=job.delay, jitter=job.jitter,
                                     effective="measured" if job.effective == "none"
                                     else job.effective,
                                     n_episodes=job.episodes, alpha=job.alpha,
                                     state_widths=job.state_widths, seed=job.seed,
                                     goal_protocol=job.goal, table_size=job.table_size,
                                     info=info, count_tiles=True)
    return JobResult(job.index, time.perf_counter() - t0, returns=np.asarray(returns),
                     mean_delay_s=float(mean_delay), steps=info["steps"], tiles=info["tiles"])


_ENGINES: dict = {}  # (plant, model, randomize) -> (engine, description), one per worker


def _execute_on_plant(job: Job, t0: float) -> JobResult:
    """An arm job on a plant engine (``core/runs/plant_arm.py``, the path of ``train arm
    --plant mujoco``): the model's description (the paper's arm on the analytic plant) with the
    job's tile widths; on the analytic engine the returns are ``run_arm``'s bit for bit."""
    import math

    from delay_rl_ros.core.arm.arm_description import PAPER_ARM, ArmDescription
    from delay_rl_ros.core.learning.agents import Method
    from delay_rl_ros.core.plants import AnalyticEngine, make_engine
    from delay_rl_ros.core.runs.plant_arm import plant_engine, run_plant_arm

    key = (job.plant, job.model, job.randomize)
    if key not in _ENGINES:
        desc = PAPER_ARM
        if job.plant == "mujoco":
            desc = ArmDescription.from_engine(make_engine("mujoco", job.model))
        _ENGINES[key] = (plant_engine(job.plant, job.model, desc, job.randomize), desc)
    engine, desc = _ENGINES[key]
    desc = desc.with_changes(tile_widths=tuple(job.state_widths))
    m = Method.parse(job.method)
    aug_m = int(math.ceil(job.delay - 1e-12)) if m.augmented else 0
    info: dict = {}
    returns, mean_delay, _ = run_plant_arm(
        m, engine, description=desc, delay_steps=job.delay, jitter=job.jitter,
        effective="measured" if job.effective == "none" else job.effective,
        n_episodes=job.episodes, alpha=job.alpha, seed=job.seed, goal_protocol=job.goal,
        q=desc.q_function(aug_m, table_size=job.table_size), aug_m=aug_m, info=info,
        randomize=job.randomize, make_engine=lambda knobs: AnalyticEngine(None, knobs))
    return JobResult(job.index, time.perf_counter() - t0, returns=np.asarray(returns),
                     mean_delay_s=float(mean_delay), steps=info["steps"])


def _num(x: float) -> str:
    """Shortest round-trip text of a float (deterministic)."""
    return repr(float(x))


def format_rows(figure: str, job: Job, res: JobResult) -> str:
    """All CSV rows of one finished run (figure's columns, see ``docs/EXPERIMENTS.md``)."""
    if figure == "3":
        return (f"{job.method},{_num(job.lam)},{_num(job.alpha)},{int(job.delay)},{job.steps},"
                f"{job.run},{job.seed},{_num(res.tail_performance(job.steps))},"
                f"{int(res.diverged)}\n")
    if figure == "4":
        head = f"{job.method},{_num(job.lam)},{_num(job.alpha)},{int(job.delay)},{job.run},"
        tail = f",{int(res.diverged)}\n"
        return "".join(f"{head}{int(s)},{int(p)}{tail}"
                       for s, p in zip(res.eval_steps, res.performance, strict=True))
    head = (f"{job.method},{_num(job.lam)},{_num(job.alpha)},{_num(job.delay)},"
            f"{_num(job.jitter)},{job.effective},{job.run},")
    return "".join(f"{head}{e},{_num(r)}\n" for e, r in enumerate(res.returns, start=1))


def _worker_init(kind: str) -> None:
    """Workers leave interrupts to the main process, which terminates the pool; they load the
    jitted kernels (numba cache) before the first job, so a job's time is its compute only."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if kind == "wmaze":
        from delay_rl_ros.core.envs.wmaze import LARGE_WMAZE
        from delay_rl_ros.core.runs.wmaze import run_wmaze

        run_wmaze(LARGE_WMAZE, "dSARSA(0.8)", 0.1, n_steps=100, eval_every=100)
    else:
        from delay_rl_ros.core.runs.arm import run_arm

        run_arm("dSARSA(0.92)", delay_steps=0.74, n_episodes=1, episode_seconds=0.1,
                table_size=2**12)


@dataclass
class Outcome:
    """The result of :func:`run_experiment`."""

    config: ExperimentConfig
    jobs: list[Job]
    results: dict[int, JobResult]  # by job index
    csv_path: Path
    complete: bool
    signum: int | None
    wall_seconds: float
    workers: int
    resumed: frozenset[int] = frozenset()  # runs kept from the CSV (--resume), not re-run

    @property
    def agent_steps(self) -> int:
        """Learning steps computed in this call (resumed runs not counted)."""
        return sum(r.agent_steps(self.jobs[i]) for i, r in self.results.items()
                   if i not in self.resumed)

    @property
    def busy_seconds(self) -> float:
        return sum(r.elapsed for i, r in self.results.items() if i not in self.resumed)

    def pairs(self) -> list[tuple[Job, JobResult]]:
        """Finished runs in job order."""
        return [(self.jobs[i], self.results[i]) for i in sorted(self.results)]

    def timing_line(self) -> str:
        steps = self.agent_steps
        wall = max(self.wall_seconds, 1e-9)
        busy = max(self.busy_seconds, 1e-9)
        kept = f" (+{len(self.resumed)} resumed)" if self.resumed else ""
        return (f"{len(self.results) - len(self.resumed)} runs{kept} in "
                f"{self.wall_seconds:.1f} s wall on {self.workers} "
                f"worker(s): {steps:,} agent-steps, {steps / wall:,.0f} steps/s overall, "
                f"{steps / wall / self.workers:,.0f} steps/s per worker "
                f"({steps / busy:,.0f} while computing)")


def prepare_out(out: Path, stem: str) -> Path:
    """Create ``out`` and check the CSV can be written there; errors name ``--out``."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{stem}.csv"
        with open(path, "wb"):
            pass
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot write there: {exc.strerror or exc}") from None
    return path


def _parse_rows(figure: str):
    """Rebuild a run's result from its CSV rows (``--resume``); the inverse of format_rows."""
    cols = {c: i for i, c in enumerate(csv_columns(figure))}

    def parse(job: Job, rows: list[list[str]]) -> JobResult:
        if figure == "3":
            r = rows[0]
            return JobResult(job.index, 0.0, eval_steps=np.array([job.steps]),
                             performance=np.array([float(r[cols["performance"]])]),
                             diverged=r[cols["diverged"]] == "1")
        if figure == "4":
            return JobResult(job.index, 0.0,
                             eval_steps=np.array([int(r[cols["step"]]) for r in rows]),
                             performance=np.array([float(r[cols["performance"]])
                                                   for r in rows]),
                             diverged=rows[0][cols["diverged"]] == "1")
        return JobResult(job.index, 0.0,
                         returns=np.array([float(r[cols["return"]]) for r in rows]))

    return parse


def _expected_rows(figure: str):
    def expected(job: Job) -> int:
        if figure == "3":
            return 1
        if figure == "4":
            return job.steps // job.eval_every
        return job.episodes

    return expected


def figure_format(figure: str) -> CsvFormat:
    """The CSV of a figure: columns, rows of a run, and how to read a run back."""
    return CsvFormat(csv_columns(figure), lambda job, res: format_rows(figure, job, res),
                     _expected_rows(figure), _parse_rows(figure))


# Options that do not change any run's result (a resumed CSV may differ in these).
NOT_RESULT_OPTIONS = ("workers", "out", "quick", "smooth")


def check_resumable(json_path: Path, cfg_json: dict) -> None:
    """``--resume``: refuse when ``json_path`` (the partial run's metadata) has other options."""
    try:
        old = json.loads(json_path.read_text()).get("config", {})
    except (OSError, ValueError):
        return  # no metadata (killed before it was written): the CSV's identities decide
    cfg_json = json.loads(json.dumps(cfg_json))  # tuples as lists, as in the file
    diff = sorted(k for k in cfg_json.keys() & old.keys()
                  if k not in NOT_RESULT_OPTIONS and old[k] != cfg_json[k])
    if diff:
        raise ValueError(f"--resume: {json_path.with_suffix('.csv')} was written with other "
                         f"options ({', '.join(f'{k}: {old[k]!r}' for k in diff)}); use the "
                         "same options, or another --out")


def write_start_metadata(json_path: Path, cfg_json: dict, jobs: int) -> None:
    """``figN.json`` at the start (complete: false), so a killed run can be resumed safely."""
    write_json(json_path, {"config": cfg_json, "complete": False, "runs_total": jobs})


def run_experiment(cfg: ExperimentConfig, *, progress: bool | None = None,
                   on_result: Callable[[Job, JobResult], None] | None = None,
                   backend: BackendSpec | None = None, resume: bool = False) -> Outcome:
    """Run every job of ``cfg`` on ``backend`` (default: ``cfg.workers`` local processes),
    appending rows to the CSV; ``resume`` keeps the runs already in it.

    ``progress``: tqdm bar on stderr (default: only when stderr is a terminal). Never raises on
    SIGINT/SIGTERM: returns an Outcome with ``complete=False`` and the signal number.
    """
    jobs = build_jobs(cfg)
    csv_path = cfg.out / f"{cfg.stem}.csv"
    json_path = csv_path.with_suffix(".json")
    cfg_json = cfg.to_json()
    if resume and csv_path.is_file():
        check_resumable(json_path, cfg_json)
    else:
        resume = False
        csv_path = prepare_out(cfg.out, cfg.stem)
    if backend is None:
        backend = BackendSpec("local", cfg.workers)
    if backend.name == "local" or not backend.address:
        backend = BackendSpec(backend.name, max(1, min(backend.workers, len(jobs))),
                              backend.address, backend.max_retries)
    write_start_metadata(json_path, cfg_json, len(jobs))
    done = run_jobs(jobs, execute, csv_path, figure_format(cfg.figure), backend,
                    initializer=_worker_init, initargs=(cfg.kind,), resume=resume,
                    progress=progress, desc=cfg.stem, on_result=on_result)
    return Outcome(cfg, jobs, done.results, csv_path, done.complete, done.signum,
                   done.wall_seconds, done.workers, frozenset(done.resumed))


_rewrite_sorted = rewrite_sorted  # the old private name


def default_workers() -> int:
    """All cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
