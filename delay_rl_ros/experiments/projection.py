"""A control for the hybrid (issue 20 §4): is the memoryless learners' gap under ``hold`` the
memoryless policy class, or how it learns?

A trained augmented-state policy SARSA(λ)+aug chooses ``a_k = argmax_a Q(s_k, a_{k−1}, a)``.
Its *memoryless projection* acts without the previous action:
``a_k = argmax_a Σ_b p(b) Q(s_k, b, a)`` over the 25 grid actions b, with ``p`` uniform
(``projected_uniform``) or the frequencies with which the augmented policy itself chose each
action while judged (``projected_visited``). If the projection keeps the augmented policy's
return, a memoryless policy can hold the arm that well and dSARSA(λ)'s lower final is how it
learns; if it falls to dSARSA(λ)'s level or below, the gap is what acting without a_{k−1} costs.

Every policy is judged greedy on ``DelayedTwoLinkArmEnv`` (τ_d = 0.74 h) from the same start
states, beside a dSARSA(λ) policy of the same training seed judged the same way.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from delay_rl_ros.core.envs.delayed_arm import DelayedTwoLinkArmEnv
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY, PAPER_DELAY_STEPS
from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS
from delay_rl_ros.experiments.delays import constant_delay
from delay_rl_ros.experiments.stats import holm, welch_ttest
from delay_rl_ros.experiments.train import TrainSpec, sim_start_states, train_run

POLICIES = ("dSARSA", "augmented", "projected_uniform", "projected_visited")
COMPARISONS = (("augmented", "projected_uniform"), ("augmented", "projected_visited"),
               ("projected_uniform", "dSARSA"), ("projected_visited", "dSARSA"))
"""The design's four Welch tests, Holm-corrected together."""
AUGMENTED = "SARSA(0.92)+aug"
MEMORYLESS = "dSARSA(0.92)"


@dataclass
class ProjectionPlan:
    """What the control runs (``delay-rl experiment projection --help``)."""

    out: Path
    policies: int = 10
    episodes: int = 20_000
    eval_episodes: int = 100
    goal: str = "hold"
    eval_seed: int = 1000
    workers: int = 2


def greedy_returns(q, choose, starts: np.ndarray, goal: str, seed: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Returns of ``choose(q, x, a_prev) -> grid index`` from each start, and how often each
    grid action was chosen."""
    env = DelayedTwoLinkArmEnv(delay_steps=PAPER_DELAY_STEPS, goal=goal, seed=seed)
    grid = q.action_grid
    counts = np.zeros(len(grid))
    out = np.empty(len(starts))
    for i, x0 in enumerate(starts):
        x, _ = env.reset(options={"state": x0})
        a_prev, total, done = np.zeros(grid.shape[1]), 0.0, False
        while not done:
            a = choose(q, x, a_prev)
            counts[a] += 1
            x, r, terminated, truncated, _ = env.step(grid[a])
            total += r
            a_prev = grid[a]
            done = terminated or truncated
        out[i] = total
    return out, counts


def _memoryless(q, x, _a_prev) -> int:
    return int(np.argmax(q.grid_values(x)))


def _augmented(q, x, a_prev) -> int:
    return int(np.argmax(q.grid_values(np.r_[x, a_prev])))


def _projected(weights: np.ndarray):
    def choose(q, x, _a_prev) -> int:
        values = np.array([q.grid_values(np.r_[x, b]) for b in q.action_grid])
        return int(np.argmax(weights @ values))
    return choose


def _job(args: tuple[ProjectionPlan, int]) -> dict:
    plan, seed = args
    params = dict(LEARNER_DEFAULTS) | {"end_on_goal": plan.goal == "absorbing"}
    starts = sim_start_states(plan.eval_seed, plan.eval_episodes)
    t0 = time.process_time()
    rows: dict[str, list[float]] = {}
    trained = {}
    for method in (MEMORYLESS, AUGMENTED):
        spec = TrainSpec(params | {"algorithm": method}, constant_delay(PAPER_DELAY),
                         plan.episodes, seed=seed)
        result, learner = train_run(spec)
        trained[method] = (learner.agent.q, result.eval_mean)
    q_m, q_a = trained[MEMORYLESS][0], trained[AUGMENTED][0]
    rows["dSARSA"], _ = greedy_returns(q_m, _memoryless, starts, plan.goal, seed)
    rows["augmented"], counts = greedy_returns(q_a, _augmented, starts, plan.goal, seed)
    n = len(q_a.action_grid)
    rows["projected_uniform"], _ = greedy_returns(q_a, _projected(np.full(n, 1.0 / n)), starts,
                                                  plan.goal, seed)
    rows["projected_visited"], _ = greedy_returns(q_a, _projected(counts / counts.sum()),
                                                  starts, plan.goal, seed)
    return {"seed": seed, "returns": {k: v.tolist() for k, v in rows.items()},
            "offline_eval": {m: e for m, (_q, e) in trained.items()},
            "visited": (counts / counts.sum()).tolist(), "cpu_seconds": time.process_time() - t0}


def run_projection(plan: ProjectionPlan, log=print) -> dict:
    """Train, judge, summarize; writes ``projection.json`` (every episode's return) in
    ``plan.out``."""
    plan.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(plan.workers) as pool:
        runs = []
        for r in pool.map(_job, [(plan, s) for s in range(plan.policies)]):
            runs.append(r)
            log(f"seed {r['seed']}: " + ", ".join(f"{k} {np.mean(v):.1f}"
                                                  for k, v in r["returns"].items()))
    summary = summarize(runs) | {
        "plan": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(plan).items()},
        "runs": runs, "wall_seconds": time.perf_counter() - t0}
    (plan.out / "projection.json").write_text(json.dumps(summary, indent=1))
    return summary


def summarize(runs: list[dict]) -> dict:
    """Per policy kind: the mean greedy return over policies (95 % CI); the design's Welch
    tests with Holm's correction."""
    means = {k: np.array([np.mean(r["returns"][k]) for r in runs]) for k in POLICIES}
    tests = {f"{a} vs {b}": asdict(welch_ttest(means[a], means[b])) for a, b in COMPARISONS}
    for t, p in zip(tests.values(), holm([t["p_value"] for t in tests.values()]), strict=True):
        t["p_holm"] = p
    return {"policies": {k: {"mean": float(v.mean()),
                             "ci95": float(1.96 * v.std(ddof=1) / np.sqrt(len(v))),
                             "per_policy": v.tolist()} for k, v in means.items()},
            "tests": tests}
