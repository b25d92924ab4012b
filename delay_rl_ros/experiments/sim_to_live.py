"""Measure, train, deploy (the main job, docs/TRAINING.md): measure the live loop's control
delay, train policies offline on the simulated arm at that measured distribution, deploy each
greedily on the live loop from the same start states, and compare live with offline.

Phases, each timed:

1. *measure*: a short live run of sim + delay node + learner, the per-command delays from the
   sim's actuation echoes (``control_delay.csv``);
2. *train*: ``experiments.train`` per method (and per seed / training delay), at the measured
   distribution (or its median only, or the nominal injected delay);
3. *deploy*: ``learner_node`` with ``train: false`` and the checkpoint, the sim seeded so that
   every policy sees the same start states; the offline greedy evaluation runs from exactly
   those start states at the measured distribution.

The *sim-to-live ratio* compares returns above the no-goal floor (an episode that never enters
the goal region returns −T): ``(R_live + T) / (R_offline + T)`` = live goal steps / offline
goal steps, per pair of (policy, start states); its confidence interval is a bootstrap over
the policies (or, with one policy, over the episodes).

Long because the phases (and the real-arm deployment), their report
and the figure are read together top to bottom, as CleanRL's scripts are; the phases
themselves call ``train``, ``delays`` and ``bringup``.
"""

from __future__ import annotations

import csv
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY
from delay_rl_ros.experiments.delays import DelayDistribution, constant_delay, empirical_delay
from delay_rl_ros.experiments.plots import save_figure

TRAIN_AT = ("measured", "median", "nominal")

ABSORBED_MISMATCH_PERIODS = 0.15
"""How far a deployment's median delay may lie from the one its policy was trained at, in
control periods h, before the report warns. A shift of Δ·h moves Δ of every step's torque from
one command to the other (the effective action â = f·a_{k−1} + (1−f)·a_k with f shifted by Δ).
Measured (docs/RESULTS.md, sim-to-live): 0.15 h was absorbed (rtf 5, 20 dSARSA(0.92) policies
trained at a 67.1 ms median ran live at 63.0–74.5 ms and kept 1.05 [0.97, 1.13] of their offline
goal time); 0.58 h was not (trained at the nominal 37 ms, run at 66 ms: offline return 703 →
57), nor 1 h (trained at 66 ms, live at 115–131 ms: 0.07 kept). Between 0.15 and 0.58 h nothing
is measured, so the report warns beyond the largest mismatch shown to be harmless."""


@dataclass
class Deployment:
    """One trained policy, offline and live."""

    method: str
    seed: int
    train_at: str
    rtf: float
    trained_median_s: float
    checkpoint: str
    train_seconds: float
    train_steps_per_second: float
    offline_returns: list[float] = field(default_factory=list)  # greedy, at the delay trained at
    offline_measured_returns: list[float] = field(default_factory=list)  # ... at the measured
    offline_resampled: list[list[float]] = field(default_factory=list)  # ... other delay draws
    live_returns: list[float] = field(default_factory=list)
    live_goal_steps: list[float] = field(default_factory=list)
    live_delays: list[float] = field(default_factory=list, repr=False)
    live_wall_seconds: float = 0.0
    live_error: str = ""
    plant: str = "model"
    """Where it was deployed: ``model`` (the simulator it was trained on) or ``real arm``
    (``REAL_ARM_SIM``: the MuJoCo arm with the real-arm knobs and noisy encoders)."""

    @property
    def label(self) -> str:
        return self.method + ("" if self.plant == "model" else f" on the {self.plant}")

    @property
    def live_median_s(self) -> float:
        return float(np.median(self.live_delays)) if self.live_delays else float("nan")

    def delay_mismatch_periods(self, control_period: float) -> float | None:
        """(live − trained-at) median delay in control periods; None without live delays."""
        if not self.live_delays:
            return None
        return (self.live_median_s - self.trained_median_s) / control_period

    def summary(self, episode_steps: int, control_period: float) -> dict:
        live = np.array(self.live_returns)
        off = np.array(self.offline_returns[:live.size]) if live.size else np.zeros(0)
        return {"method": self.method, "seed": self.seed, "train_at": self.train_at,
                "plant": self.plant,
                "rtf": self.rtf, "trained_median_ms": 1e3 * self.trained_median_s,
                "live_median_ms": 1e3 * self.live_median_s, "live_episodes": int(live.size),
                "delay_mismatch_periods": self.delay_mismatch_periods(control_period),
                "live_mean_return": float(live.mean()) if live.size else float("nan"),
                "live_goal_pct": 100 * float(np.mean(np.array(self.live_goal_steps) > 0))
                if self.live_goal_steps else float("nan"),
                "offline_mean_return": float(off.mean()) if off.size else float("nan"),
                "offline_goal_pct": 100 * float(np.mean(off > -episode_steps))
                if off.size else float("nan"),
                "offline_at_measured_mean_return": float(np.mean(
                    self.offline_measured_returns[:live.size])) if live.size
                and self.offline_measured_returns else float("nan"),
                # the groups' reference (every draw at the measured distribution, averaged),
                # per policy: sessions pool from it (docs/results/sim_to_live/pool.py)
                "offline_reference_mean_return": float(np.mean(ref[:live.size]))
                if live.size and (ref := offline_reference(self)).size else float("nan"),
                "live_error": self.live_error}


def checked_delays(delays: list[float]) -> tuple[list[float], str]:
    """The live run's echoed delays without impossible ones (an effect before its
    observation: echoes of another loop on the same ROS_DOMAIN_ID), and a note if any."""
    good = [d for d in delays if np.isfinite(d) and d >= 0]
    bad = len(delays) - len(good)
    note = (f"{bad} of {len(delays)} echoes had a negative delay: another loop on the same "
            "ROS_DOMAIN_ID? (excluded from the groups)") if bad else ""
    return good, note


def live_folder(out: Path, d: Deployment) -> Path:
    """Where a deployment's live run (its logs, ``control_delay.csv``) is written."""
    return out / "live" / (Path(d.checkpoint).stem + ("_real_arm" if d.plant != "model" else ""))


def delay_mismatch_warnings(out: Path, deployments: list[Deployment],
                            control_period: float) -> list[str]:
    """One line per deployment whose live median delay lies further from the trained-at one
    than ``ABSORBED_MISMATCH_PERIODS``: what it means and what to do."""
    lines = []
    for d in deployments:
        m = d.delay_mismatch_periods(control_period)
        if m is None or abs(m) <= ABSORBED_MISMATCH_PERIODS:
            continue
        lines.append(
            f"{d.label} seed {d.seed} was trained at a median delay of "
            f"{d.trained_median_s * 1e3:.1f} ms ({d.train_at}) and ran live at "
            f"{d.live_median_s * 1e3:.1f} ms: {abs(m):.2f} control periods apart, more than the "
            f"{ABSORBED_MISMATCH_PERIODS} deployments were measured to absorb (docs/RESULTS.md), "
            "so its live/offline ratio measures the mismatch, not the transfer. Another job on "
            "the machine moves the loop's delay: stop it and re-run on an idle machine, or "
            f"train at the delay it ran at (--delay-from {live_folder(out, d)}/control_delay.csv)")
    return lines


def offline_reference(d: Deployment) -> np.ndarray:
    """Per start state, the mean greedy return over all offline draws at the measured delay."""
    draws = [r for r in [d.offline_measured_returns, *d.offline_resampled] if r]
    if not draws:
        return np.zeros(0)
    n = min(len(r) for r in draws)
    return np.mean([np.asarray(r[:n]) for r in draws], axis=0)


def floor_ratio(live: np.ndarray, offline: np.ndarray, episode_steps: int) -> float:
    """(Σ R_live + T) / (Σ R_off + T): the share of offline goal steps kept live."""
    den = float(np.sum(np.asarray(offline) + episode_steps))
    return float(np.sum(np.asarray(live) + episode_steps)) / den if den > 0 else float("nan")


def ratio_ci(pairs: list[tuple[np.ndarray, np.ndarray]], episode_steps: int,
             n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """The pooled floor ratio and a 95 % bootstrap interval over policies (one policy: over
    its episodes, paired by start state)."""
    rng = np.random.default_rng(seed)
    if not pairs:
        return (float("nan"),) * 3
    if len(pairs) == 1:
        live, off = pairs[0]
        n = min(len(live), len(off))
        live, off = np.asarray(live[:n]), np.asarray(off[:n])
        units = [(live[i:i + 1], off[i:i + 1]) for i in range(n)]
    else:
        units = [(np.asarray(a), np.asarray(b[:len(a)])) for a, b in pairs]
    lives = np.array([np.sum(a + episode_steps) for a, _ in units])
    offs = np.array([np.sum(b + episode_steps) for _, b in units])
    point = lives.sum() / offs.sum() if offs.sum() > 0 else float("nan")
    boots = []
    for _ in range(n_boot):
        i = rng.integers(0, len(units), len(units))
        if offs[i].sum() > 0:
            boots.append(lives[i].sum() / offs[i].sum())
    if not boots:
        return point, float("nan"), float("nan")
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return float(point), float(lo), float(hi)


def offline_resampled(checkpoint: Path, method: str, measured: DelayDistribution,
                      eval_seed: int, episodes: int, seeds: range = range(1, 6),
                      params: dict | None = None) -> list[list[float]]:
    """The sim-to-sim baseline: the same policy, the same start states, offline at the
    measured distribution, but other delay draws (``seeds``): how much of a live/offline gap
    the delay noise alone makes on this chaotic task."""
    from delay_rl_ros.core.live.checkpoint import resume_learner
    from delay_rl_ros.core.live.learner_parameters import build_learner, load_learner_parameters
    from delay_rl_ros.experiments.train import evaluate, sim_start_states

    p, _ = load_learner_parameters(None, dict(params or {}) | {"algorithm": method})
    learner = build_learner(p)
    resume_learner(learner, checkpoint)
    starts = sim_start_states(eval_seed, episodes)
    return [list(map(float, evaluate(learner, measured, starts, seed=s))) for s in seeds]


# ------------------------------------------------------------------------------------ phases
def measure(out: Path, delay: float, jitter: float, rtf: float, seconds: float,
            seed: int) -> DelayDistribution:
    """A short live run (learning, the default learner); the echoed per-command delays."""
    from delay_rl_ros.bringup import LoopError, run_loop, write_results
    from delay_rl_ros.graph import closed_loop_graph

    graph = closed_loop_graph(delay, jitter, rtf, seed=seed, monitors=1)
    loop = run_loop(graph, out, duration=seconds)
    write_results(out, loop.monitor)
    if loop.stopped_by is not None:
        raise KeyboardInterrupt
    if loop.died:
        raise LoopError(f"{', '.join(loop.died)} died during the run (logs: {out / 'logs'})")
    return empirical_delay([d for _, d in loop.monitor.truth],
                           f"{out / 'control_delay.csv'} (sim_echo)")


def _train_job(params: dict, delays: DelayDistribution, episodes: int, seed: int,
               eval_seed: int, eval_episodes: int, ckpt: str,
               measured: DelayDistribution, runs: int = 1) -> tuple[dict, list[float],
                                                                   list[float]]:
    """Train one policy (the best of ``runs`` seeds by a greedy evaluation on 100 *other*
    start states, so the choice is not fitted to the live episodes'); its greedy returns at
    the delay trained at and at the measured one, from the live deployment's start states."""
    from delay_rl_ros.core.live.checkpoint import save_checkpoint
    from delay_rl_ros.experiments.train import (
        TrainSpec,
        checkpoint_of,
        evaluate,
        sim_start_states,
        train_run,
    )

    spec = TrainSpec(params, delays, episodes, seed, eval_episodes, eval_seed)
    result, learner = train_run(spec)
    if runs > 1:
        pick = sim_start_states(eval_seed + 1, 100)
        best = evaluate(learner, delays, pick, seed=eval_seed + 1).mean()
        for r in range(1, runs):
            res_r, learner_r = train_run(spec, r)
            score = evaluate(learner_r, delays, pick, seed=eval_seed + 1).mean()
            if score > best:
                best, result, learner = score, res_r, learner_r
    save_checkpoint(Path(ckpt), checkpoint_of(learner, spec, result))
    at_measured = result.eval_returns if delays is measured else evaluate(
        learner, measured, sim_start_states(eval_seed, eval_episodes), seed=eval_seed)
    return result.as_dict(), result.eval_returns.tolist(), list(map(float, at_measured))


def train_delays(train_at: str, measured: DelayDistribution, nominal: float,
                 jitter: float) -> DelayDistribution:
    """The distribution a policy is trained at: measured, its median, or the injected delay."""
    if train_at == "measured":
        return measured
    if train_at == "median":
        return measured.at_median()
    return constant_delay(nominal, jitter)


def real_arm_sim_parameters() -> dict:
    """sim_node's parameters for "the real arm": the MuJoCo paper arm with ``REAL_ARM``'s
    physics and ``REAL_ARM_SENSORS``' encoders (the sim-to-real study's plant, live)."""
    from delay_rl_ros.core.plants import PAPER_ARM_MODEL, REAL_ARM, REAL_ARM_SENSORS

    s = REAL_ARM_SENSORS
    return {"plant": "mujoco", "model": PAPER_ARM_MODEL, **asdict(REAL_ARM),
            "position_noise": s.position_noise, "velocity_noise": s.velocity_noise,
            "encoder_bits": s.encoder_bits}


def deploy(ckpt: Path, method: str, delay: float, jitter: float, rtf: float, episodes: int,
           seed: int, out: Path, effective_action: str | None = None,
           sim_parameters: dict | None = None, params: dict | None = None):
    """The checkpoint live, greedy, for ``episodes`` episodes from sim seed ``seed``
    (``sim_parameters``: the plant, e.g. ``real_arm_sim_parameters()``; None: the model)."""
    from delay_rl_ros.bringup import LoopError, run_loop, write_results
    from delay_rl_ros.graph import closed_loop_graph

    learner = dict(params or {}) | {"checkpoint": str(Path(ckpt).resolve()), "train": False}
    if effective_action:
        learner["effective_action"] = effective_action
    graph = closed_loop_graph(delay, jitter, rtf, method, seed=seed, learner_parameters=learner,
                              sim_parameters=sim_parameters, monitors=1)
    # wall limit: episodes × T / rtf, plus the resets, times 3 on a loaded machine
    limit = 30.0 + 3.0 * episodes * (3.0 / rtf + 0.05)
    loop = run_loop(graph, out, duration=limit, episodes=episodes)
    write_results(out, loop.monitor)
    if loop.stopped_by is not None:
        raise KeyboardInterrupt
    if loop.died:
        raise LoopError(f"{', '.join(loop.died)} died during the run (logs: {out / 'logs'})")
    return loop


@dataclass
class Plan:
    """What a sim-to-live session runs."""

    out: Path
    methods: tuple[str, ...] = ("dSARSA(0.92)", "SARSA(0.92)")
    seeds: int = 1
    train_at: tuple[str, ...] = ("measured",)
    delay: float = PAPER_DELAY
    jitter: float = 0.0
    rtf: float = 1.0
    measure_seconds: float = 12.0
    train_episodes: int = 20000
    live_episodes: int = 20
    eval_seed: int = 0
    workers: int = 2
    effective_action: str | None = None
    delay_from: Path | None = None
    params: dict = field(default_factory=dict)
    runs: int = 1
    first_seed: int = 0  # policies are seeds first_seed .. first_seed + seeds - 1
    real_arm: tuple[str, ...] = ()
    """Methods whose policies are deployed a second time on the real arm (the gap)."""


def _measure_phase(plan: Plan) -> DelayDistribution:
    """The control delays to train at: from ``plan.delay_from``, or measured live."""
    from delay_rl_ros.experiments.delays import delays_from

    if plan.delay_from is not None:
        return delays_from(plan.delay_from)
    print(f"== measure: {plan.measure_seconds:.0f} s live at {plan.delay * 1e3:.0f} ms "
          f"injected, real-time factor {plan.rtf:g}")
    return measure(plan.out / "measure", plan.delay, plan.jitter, plan.rtf,
                   plan.measure_seconds, plan.eval_seed + 1000)


def _train_phase(plan: Plan, measured: DelayDistribution) -> list[Deployment]:
    """Train every (training delay, method, seed) policy in parallel; its offline evaluation."""
    from delay_rl_ros.core.live.learner_parameters import load_learner_parameters

    out = plan.out
    overrides = dict(plan.params)
    if plan.effective_action:
        overrides["effective_action"] = plan.effective_action
    jobs = []
    for train_at in plan.train_at:
        dist = train_delays(train_at, measured, plan.delay, plan.jitter)
        for method in plan.methods:
            params, _ = load_learner_parameters(None, overrides | {"algorithm": method})
            for s in range(plan.first_seed, plan.first_seed + plan.seeds):
                ckpt = out / "checkpoints" / f"{_slug(method)}_{train_at}_seed{s}.ckpt"
                jobs.append((method, s, train_at, dist, params, ckpt))
    print(f"== train: {len(jobs)} polic{'y' if len(jobs) == 1 else 'ies'} x "
          f"{plan.train_episodes} episodes ({plan.workers} worker(s))")
    deployments: list[Deployment] = []
    with ProcessPoolExecutor(max_workers=plan.workers, mp_context=get_context("fork")) as pool:
        futures = [pool.submit(_train_job, params, dist, plan.train_episodes, s, plan.eval_seed,
                               plan.live_episodes, str(ckpt), measured, plan.runs)
                   for method, s, train_at, dist, params, ckpt in jobs]
        for (method, s, train_at, dist, _params, ckpt), fut in zip(jobs, futures, strict=True):
            run, offline, at_measured = fut.result()
            d = Deployment(method, s, train_at, plan.rtf, dist.percentiles()[0], str(ckpt),
                           run["train_seconds"], run["steps_per_second"], offline, at_measured)
            deployments.append(d)
            print(f"  {method:14s} seed {s} at {train_at:8s}: {run['train_seconds']:.1f} s, "
                  f"{run['steps_per_second']:.0f} steps/s, offline greedy "
                  f"{np.mean(offline):.1f}")
    for d in deployments:
        d.offline_resampled = offline_resampled(Path(d.checkpoint), d.method, measured,
                                                plan.eval_seed, plan.live_episodes,
                                                params=overrides)
    return deployments


def _deploy_phase(plan: Plan, deployments: list[Deployment]) -> list[Deployment]:
    """Every policy greedy on the live loop (and the real arm's, again there), same starts."""
    print(f"== deploy: {len(deployments)} x {plan.live_episodes} live greedy episodes "
          f"(sim seed {plan.eval_seed}: the same start states)")
    deployments = deployments + [replace(d, plant="real arm") for d in deployments
                                 if d.method in plan.real_arm]
    for i, d in enumerate(deployments):
        real = d.plant != "model"
        try:
            loop = deploy(Path(d.checkpoint), d.method, plan.delay, plan.jitter, plan.rtf,
                          plan.live_episodes, plan.eval_seed, live_folder(plan.out, d),
                          plan.effective_action,
                          real_arm_sim_parameters() if real else None, plan.params)
        except ValueError as exc:  # the loop did not come up: recorded, the others go on
            d.live_error = str(exc).splitlines()[0]
            print(f"  {i}: {d.live_error}")
            continue
        m = loop.monitor
        d.live_returns = [r for _, r in m.returns][:plan.live_episodes]
        d.live_goal_steps = [g for _, g in m.goal_steps][:plan.live_episodes]
        d.live_delays, d.live_error = checked_delays([v for _, v in m.truth])
        d.live_wall_seconds = loop.wall_seconds
    return deployments


def run_session(plan: Plan) -> dict:
    """All three phases; writes ``summary.json``, ``deployments.csv`` and ``sim_to_live.png``
    to ``plan.out`` and returns the summary."""
    plan.out.mkdir(parents=True, exist_ok=True)
    phases: dict[str, float] = {}
    t0 = time.monotonic()
    measured = _measure_phase(plan)
    phases["measure"] = time.monotonic() - t0
    print(measured.describe())
    t1 = time.monotonic()
    deployments = _train_phase(plan, measured)
    phases["train"] = time.monotonic() - t1
    t2 = time.monotonic()
    deployments = _deploy_phase(plan, deployments)
    phases["deploy"] = time.monotonic() - t2
    phases["total"] = time.monotonic() - t0
    return write_session(plan.out, plan, measured, deployments, phases)


def _slug(method: str) -> str:
    return method.replace("(", "").replace(")", "").replace("+", "_").replace(".", "")


def control_period_of(params: dict | None = None) -> float:
    """The learner's control period h (s) with the plan's parameters."""
    from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS

    return float((LEARNER_DEFAULTS | (params or {}))["control_period"])


def episode_steps_of(params: dict | None = None) -> int:
    from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS

    p = LEARNER_DEFAULTS | (params or {})
    return max(1, round(p["episode_duration"] / control_period_of(params)))


def _group_ratios(ds: list[Deployment], T: int) -> dict:
    """One (method, training delay) group's live and offline returns and sim-to-live ratios."""
    pairs = [(np.array(d.live_returns), np.array(d.offline_returns)) for d in ds
             if d.live_returns]
    point, lo, hi = ratio_ci(pairs, T)
    # the offline reference: per start state, the mean over every delay draw at the
    # measured distribution (one draw is dominated by the rare long goal stays)
    refs = {id(d): offline_reference(d) for d in ds}
    pairs_m = [(np.array(d.live_returns), refs[id(d)]) for d in ds
               if d.live_returns and refs[id(d)].size]
    point_m, lo_m, hi_m = ratio_ci(pairs_m, T)
    # sim-to-sim: each single offline draw against that reference, same starts
    # (none defined when the reference never reached the goal: no goal time to keep)
    draws = [x for d in ds for r in [d.offline_measured_returns, *d.offline_resampled]
             if r and np.isfinite(x := floor_ratio(np.array(r), refs[id(d)][:len(r)], T))]
    point_s = float(np.median(draws)) if draws else float("nan")
    lo_s, hi_s = (float(np.min(draws)), float(np.max(draws))) if draws else \
        (float("nan"), float("nan"))
    ref_goal = [int(np.sum(refs[id(d)][:len(d.live_returns)] > -T)) for d in ds
                if d.live_returns and refs[id(d)].size]
    live = np.concatenate([p[0] for p in pairs]) if pairs else np.zeros(0)
    off = np.concatenate([p[1][:len(p[0])] for p in pairs]) if pairs else np.zeros(0)
    return {
        "policies": len(pairs), "live_episodes": int(live.size),
        "live_mean_return": float(live.mean()) if live.size else float("nan"),
        "offline_mean_return": float(off.mean()) if off.size else float("nan"),
        "live_goal_pct": 100 * float(np.mean(live > -T)) if live.size else float("nan"),
        "live_goal_episodes": int(np.sum(live > -T)),
        "offline_at_measured_goal_episodes": sum(ref_goal),
        "offline_goal_pct": 100 * float(np.mean(off > -T)) if off.size else float("nan"),
        "offline_at_measured_mean_return": float(np.mean(np.concatenate(
            [p[1][:len(p[0])] for p in pairs_m]))) if pairs_m else float("nan"),
        "ratio": point, "ratio_ci95": [lo, hi],
        "ratio_vs_offline_at_measured": point_m, "ratio_vs_offline_at_measured_ci95":
        [lo_m, hi_m], "sim_to_sim_ratio": point_s, "sim_to_sim_ratio_range": [lo_s, hi_s]}


def _write_deployments_csv(path: Path, deployments: list[Deployment]) -> None:
    """One row per live episode: its return and goal steps beside the offline returns."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "seed", "train_at", "rtf", "episode", "live_return",
                    "live_goal_steps", "offline_return", "offline_return_at_measured", "plant"])
        for d in deployments:
            for i, r in enumerate(d.live_returns):
                g = d.live_goal_steps[i] if i < len(d.live_goal_steps) else ""
                m = d.offline_measured_returns[i] if i < len(d.offline_measured_returns) else ""
                w.writerow([d.method, d.seed, d.train_at, d.rtf, i, r, g, d.offline_returns[i],
                            m, d.plant])


def write_session(out: Path, plan: Plan, measured: DelayDistribution,
                  deployments: list[Deployment], phases: dict[str, float]) -> dict:
    """summary.json, deployments.csv and the figure of a session; prints its table."""
    T, h = episode_steps_of(plan.params), control_period_of(plan.params)
    rows = [d.summary(T, h) for d in deployments]
    groups: dict[tuple[str, str], list[Deployment]] = {}
    for d in deployments:
        if not d.live_error:
            groups.setdefault((d.label, d.train_at), []).append(d)
    ratios = {f"{method} @ {train_at}": _group_ratios(ds, T)
              for (method, train_at), ds in groups.items()}
    warnings = delay_mismatch_warnings(out, deployments, h)
    summary = {"plan": {k: (str(v) if isinstance(v, Path) else v)
                        for k, v in asdict(plan).items()},
               "measured": measured.as_dict(), "phases_s": phases, "deployments": rows,
               "groups": ratios, "warnings": warnings}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    _write_deployments_csv(out / "deployments.csv", deployments)
    plot_session(out / "sim_to_live.png", measured, deployments)
    print_table(rows, ratios, phases, warnings)
    return summary


def _cell(value: float | None, fmt: str, width: int, unit: str = "") -> str:
    """``value`` formatted to ``width``; ``-`` where there is none (no live episodes)."""
    if value is None or not np.isfinite(value):
        return f"{'-':>{width}}"
    return f"{value:{fmt}}{unit}".rjust(width)


def _ratio_line(key: str, v: dict) -> str:
    """A group's goal time kept live, or in words why there is no ratio to give."""
    n = v["live_episodes"]
    head = f"  {key:28s} "
    if not n:
        return head + "no live episodes: no ratio"
    if not v["offline_at_measured_goal_episodes"]:
        live = v["live_goal_episodes"]
        where = ("live and offline at the measured delay" if not live else
                 f"offline at the measured delay (live: goal time in {live} of {n})")
        return head + f"never reached the goal: goal time 0 of {n} episodes, {where}; no ratio"
    lo, hi = v["ratio_vs_offline_at_measured_ci95"]
    slo, shi = v["sim_to_sim_ratio_range"]
    return (head + f"live {v['ratio_vs_offline_at_measured']:.2f} [{lo:.2f}, {hi:.2f}]"
            f"   sim-to-sim {v['sim_to_sim_ratio']:.2f} [{slo:.2f}, {shi:.2f}]"
            f"   ({v['policies']} polic{'y' if v['policies'] == 1 else 'ies'})")


def print_table(rows: list[dict], ratios: dict, phases: dict[str, float],
                warnings: list[str] = ()) -> None:
    print(f"\n{'method':15s} {'seed':>4} {'trained at':>12} {'live delay':>10} "
          f"{'vs trained':>10} {'episodes':>8} {'live return':>11} {'live goal %':>11} "
          f"{'offline return':>14} {'offline goal %':>14} {'offline@measured':>16}")
    for r in rows:
        at = f"{r['train_at'][:4]} {r['trained_median_ms']:.1f}ms"
        name = r["method"] + ("*" if r.get("plant", "model") != "model" else "")
        m = r["delay_mismatch_periods"]
        off = "" if m is None else "!" if abs(m) > ABSORBED_MISMATCH_PERIODS else " "
        print(f"{name:15s} {r['seed']:4d} {at:>12} {_cell(r['live_median_ms'], '.1f', 10, 'ms')} "
              f"{_cell(m, '+.2f', 9, 'h')}{off or ' '} {r['live_episodes']:8d} "
              f"{_cell(r['live_mean_return'], '.1f', 11)} {_cell(r['live_goal_pct'], '.0f', 11)} "
              f"{_cell(r['offline_mean_return'], '.1f', 14)} "
              f"{_cell(r['offline_goal_pct'], '.0f', 14)} "
              f"{_cell(r['offline_at_measured_mean_return'], '.1f', 16)}"
              + (f"  ({r['live_error']})" if r["live_error"] else ""))
    if any(r.get("plant", "model") != "model" for r in rows):
        print("* deployed on the real arm: MuJoCo with a payload, friction, damping, an 8 ms "
              "motor and noisy 12-bit encoders (its offline columns: the model)")
    print("(delays are medians; vs trained = live − trained-at delay in control periods h, ! "
          f"beyond the {ABSORBED_MISMATCH_PERIODS} h a policy was measured to absorb; offline = "
          "greedy on the simulated arm at the delay trained at, offline@measured at the "
          "measured distribution, both from the live episodes' start states)")
    print("goal steps kept live / offline greedy at the measured delay (mean of 6 delay draws; "
          "95 % bootstrap), beside single offline draws / that mean (sim-to-sim: median, "
          "range):")
    for k, v in ratios.items():
        print(_ratio_line(k, v))
    for w in warnings:
        print(f"warning: {w}")
    total = phases.get("total", 0.0) or 1.0
    print("wall: " + ", ".join(f"{k} {v:.0f} s ({100 * v / total:.0f} %)"
                               for k, v in phases.items() if k != "total")
          + f", total {phases.get('total', 0.0):.0f} s")


def plot_session(path: Path, measured: DelayDistribution, deployments: list[Deployment]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.2))
    for i, d in enumerate(deployments[:6]):
        if not d.live_returns:
            continue
        color = f"C{i}"
        ax1.plot(d.live_returns, "o-", ms=3, lw=0.8, color=color,
                 label=f"{d.label} live (mean {np.mean(d.live_returns):.0f})")
        off = d.offline_returns[:len(d.live_returns)]
        ax1.plot(off, "x", ms=4, color=color, alpha=0.6,
                 label=f"{d.method} offline, same starts (mean {np.mean(off):.0f})")
    ax1.set_xlabel("live episode (same start states for every policy)")
    ax1.set_ylabel("return (greedy)")
    ax1.set_title("Deployed policies: live vs offline")
    if ax1.get_legend_handles_labels()[0]:  # no live episodes: no legend (and no warning)
        ax1.legend(fontsize=7)
    bins = np.linspace(0, max([0.15] + [np.percentile(d.live_delays, 99.5) for d in deployments
                                        if d.live_delays]), 60) * 1e3
    if measured.empirical:
        ax2.hist(measured.samples * 1e3, bins=bins, density=True, alpha=0.45,
                 label=f"trained at: measured (median {measured.percentiles()[0] * 1e3:.1f} ms)")
    for i, d in enumerate(deployments[:6]):
        if d.live_delays:
            ax2.hist(np.array(d.live_delays) * 1e3, bins=bins, density=True, histtype="step",
                     color=f"C{i}", label=f"live, {d.label} (median "
                     f"{d.live_median_s * 1e3:.1f} ms)")
    ax2.set_xlabel("control delay per command (ms, sim time)")
    ax2.set_ylabel("density")
    ax2.set_title("Live delay vs the delay trained at")
    if ax2.get_legend_handles_labels()[0]:
        ax2.legend(fontsize=7)
    save_figure(fig, path, dpi=100)


def report_again(out: Path) -> dict:
    """Rebuild a finished session's report from its folder (``summary.json``,
    ``deployments.csv``, the checkpoints and the live runs' ``control_delay.csv``),
    re-running the offline evaluations (at the measured distribution, other delay draws)."""
    from delay_rl_ros.core.live.checkpoint import resume_learner
    from delay_rl_ros.core.live.learner_parameters import build_learner, load_learner_parameters
    from delay_rl_ros.experiments.delays import delays_from
    from delay_rl_ros.experiments.train import evaluate, sim_start_states

    old = json.loads((out / "summary.json").read_text())
    plan_d = dict(old["plan"])
    plan = Plan(out, tuple(plan_d["methods"]), plan_d["seeds"], tuple(plan_d["train_at"]),
                plan_d["delay"], plan_d["jitter"], plan_d["rtf"], plan_d["measure_seconds"],
                plan_d["train_episodes"], plan_d["live_episodes"], plan_d["eval_seed"],
                plan_d["workers"], plan_d["effective_action"],
                Path(plan_d["delay_from"]) if plan_d.get("delay_from") else None,
                plan_d.get("params", {}), plan_d.get("runs", 1), plan_d.get("first_seed", 0),
                tuple(plan_d.get("real_arm", ())))
    measured = delays_from(plan.delay_from or out / "measure" / "control_delay.csv")
    with open(out / "deployments.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    overrides = dict(plan.params) | ({"effective_action": plan.effective_action}
                                     if plan.effective_action else {})
    deployments = []
    for r in old["deployments"]:
        plant = r.get("plant", "model")
        key = (r["method"], str(r["seed"]), r["train_at"], plant)
        mine = [x for x in rows
                if (x["method"], x["seed"], x["train_at"], x.get("plant", "model")) == key]
        ckpt = out / "checkpoints" / f"{_slug(r['method'])}_{r['train_at']}_seed{r['seed']}.ckpt"
        d = Deployment(r["method"], r["seed"], r["train_at"], r["rtf"],
                       r["trained_median_ms"] / 1e3, str(ckpt), 0.0, 0.0,
                       [float(x["offline_return"]) for x in mine], plant=plant)
        d.live_returns = [float(x["live_return"]) for x in mine]
        d.live_goal_steps = [float(x["live_goal_steps"]) for x in mine if x["live_goal_steps"]]
        d.live_error = r.get("live_error", "")
        live_csv = live_folder(out, d) / "control_delay.csv"
        if live_csv.exists():
            with open(live_csv, newline="") as f:
                echoed = [float(x["delay_s"]) for x in csv.DictReader(f)
                          if x["source"] == "sim_echo"]
            d.live_delays, error = checked_delays(echoed)
            d.live_error = d.live_error or error
        p, _ = load_learner_parameters(None, overrides | {"algorithm": r["method"]})
        learner = build_learner(p)
        resume_learner(learner, ckpt)
        starts = sim_start_states(plan.eval_seed, plan.live_episodes)
        d.offline_measured_returns = list(map(float, evaluate(learner, measured, starts,
                                                              seed=plan.eval_seed)))
        if not d.offline_returns:
            d.offline_returns = d.offline_measured_returns
        d.offline_resampled = offline_resampled(ckpt, r["method"], measured, plan.eval_seed,
                                                plan.live_episodes, params=overrides)
        deployments.append(d)
    return write_session(out, plan, measured, deployments, old["phases_s"])
