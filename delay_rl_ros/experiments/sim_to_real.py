"""The sim-to-real study (issue 22 §5): train on the model, deploy on an arm that differs.

"The real arm" is the MuJoCo paper arm with ``REAL_ARM``'s physics (payload, damping,
friction, rotor, an 8 ms motor) and ``REAL_ARM_SENSORS``' encoders (noise, 12-bit counts).
Per goal protocol and policy seed, five policies of one method are judged on it:

* ``nominal``: trained offline on the model (the jitted analytic arm);
* ``randomized``: trained on MuJoCo with the knobs drawn per episode (``train --randomize``);
* ``nominal+fine-tune`` and ``randomized+fine-tune``: those two after ``fine_tune_minutes`` of
  learning on the real arm (``train: true``, ε = ``epsilon``);
* ``plant-trained`` (the reference): trained on the real arm's physics itself (the knobs
  fixed at ``REAL_ARM``; sensors nominal, as offline training has no encoders).

Deployment and fine-tuning run learner_node's own loop (``experiments.fine_tune``: the
node's ``LearnerLoop`` with its echoes, resets and zero torque) against the plant on a
simulated clock, far faster than real time; the live DDS counterpart is the main job's
mismatched deployment (``sim_to_live``). Every judgement is ``eval_episodes`` greedy episodes
from the same start states (sim seed ``eval_seed``) for every policy.

Metric: an episode's *goal score* is ``R + 60`` (a policy that never reaches the goal scores
0; under ``hold`` it is 101 × the steps in the goal region, under ``absorbing`` 160 − the steps
taken to reach it); *kept* is an arm's mean goal score over its policies divided by the
plant-trained policies', with a 95 % bootstrap interval resampling both groups' policies.
"""

from __future__ import annotations

import csv
import dataclasses
import gzip
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from delay_rl_ros.core.arm.arm_description import ArmDescription
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY
from delay_rl_ros.core.live.checkpoint import save_checkpoint
from delay_rl_ros.core.live.learner_parameters import LEARNER_DEFAULTS
from delay_rl_ros.core.plants import PAPER_ARM_MODEL, REAL_ARM, REAL_ARM_SENSORS, make_engine
from delay_rl_ros.experiments.delays import constant_delay
from delay_rl_ros.experiments.fine_tune import fine_tune
from delay_rl_ros.experiments.stats import holm, t_cdf, t_ppf
from delay_rl_ros.experiments.train import TrainSpec, checkpoint_of, train_run

TRAINED = ("nominal", "randomized", "plant-trained")
"""Policies trained offline, each once per (protocol, seed)."""
FINE_TUNED = ("nominal", "randomized")
"""Policies that are also fine-tuned on the real arm."""
ARMS = ("nominal", "randomized", "nominal+fine-tune", "randomized+fine-tune")
REFERENCE = "plant-trained"
GOALS = ("hold", "absorbing")
FLOOR = 60.0
"""−(the return of an episode that never reaches the goal): 60 steps of −1."""
CSV_COLUMNS = ("goal", "arm", "policy", "phase", "episode", "end_s", "return", "goal_steps")


@dataclass
class StudyPlan:
    """What the study runs (the CLI's options, ``delay-rl sim-to-real --help``)."""

    out: Path
    policies: int = 10
    goals: tuple[str, ...] = GOALS
    episodes: int = 20_000
    fine_tune_minutes: float = 10.0
    eval_episodes: int = 100
    epsilon: float = 0.05
    method: str = "dSARSA(0.92)"
    delay: float = PAPER_DELAY
    workers: int = 2
    eval_seed: int = 1000
    model: str = PAPER_ARM_MODEL
    real_arm: dict = field(default_factory=lambda: dataclasses.asdict(REAL_ARM))
    sensors: dict = field(default_factory=lambda: dataclasses.asdict(REAL_ARM_SENSORS))

    def __post_init__(self) -> None:
        if self.policies < 2:
            raise ValueError(f"--policies must be >= 2 (the interval resamples policies), "
                             f"got {self.policies}")
        for g in self.goals:
            if g not in GOALS:
                raise ValueError(f"--goals: {g!r} is not one of {', '.join(GOALS)}")
        if not self.fine_tune_minutes > 0:
            raise ValueError(f"--fine-tune-minutes must be > 0, got {self.fine_tune_minutes}")
        if self.eval_episodes < 1 or self.episodes < 1:
            raise ValueError("--eval-episodes and --episodes must be >= 1")
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError(f"--epsilon must be in [0, 1], got {self.epsilon}")

    def params(self, goal: str) -> dict:
        return dict(LEARNER_DEFAULTS) | {"algorithm": self.method,
                                         "end_on_goal": goal == "absorbing"}

    def checkpoint(self, goal: str, kind: str, policy: int) -> Path:
        return self.out / "checkpoints" / f"{goal}_{kind}_{policy}.ckpt"

    def train_spec(self, goal: str, kind: str, policy: int) -> TrainSpec:
        base = dict(params=self.params(goal), delays=constant_delay(self.delay),
                    episodes=self.episodes, seed=policy)
        if kind == "nominal":
            return TrainSpec(**base)
        if kind == "randomized":
            return TrainSpec(**base, plant="mujoco", model=self.model, randomize=True)
        fixed = ArmDescription(randomize={k: (float(v), float(v))
                                          for k, v in self.real_arm.items()})
        return TrainSpec(**base, plant="mujoco", model=self.model, randomize=True,
                         description=fixed)


def _train_job(args: tuple[StudyPlan, str, str, int]) -> dict:
    plan, goal, kind, policy = args
    path = plan.checkpoint(goal, kind, policy)
    done = path.with_suffix(".json")
    if done.exists():  # a resumed study keeps what it trained
        return json.loads(done.read_text())
    spec = plan.train_spec(goal, kind, policy)
    t0 = time.process_time()
    result, learner = train_run(spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(path, checkpoint_of(learner, spec, result))
    info = {"goal": goal, "kind": kind, "policy": policy, "episodes": result.episodes,
            "cpu_seconds": time.process_time() - t0, "offline_eval": result.eval_mean}
    done.write_text(json.dumps(info))
    return info


def _real_arm(plan: StudyPlan):
    from delay_rl_ros.core.plants import PlantKnobs

    return make_engine("mujoco", plan.model, knobs=PlantKnobs(**plan.real_arm))


def _sensors(plan: StudyPlan):
    from delay_rl_ros.core.plants import SensorKnobs

    return SensorKnobs(**plan.sensors)


def _judge(plan: StudyPlan, goal: str, checkpoint: Path) -> tuple[np.ndarray, np.ndarray]:
    """Greedy returns and goal steps of ``eval_episodes`` episodes on the real arm."""
    seconds = plan.eval_episodes * 3.5 + 60.0  # an episode is at most 3 s plus its reset
    r = fine_tune(plan.params(goal) | {"train": False}, checkpoint, seconds, _real_arm(plan),
                  delay=plan.delay, seed=plan.eval_seed, sensors=_sensors(plan),
                  max_episodes=plan.eval_episodes)
    return r.returns, r.goal_steps


def _deploy_job(args: tuple[StudyPlan, str, int]) -> list[tuple]:
    """All of one (protocol, seed)'s judgements and fine-tunings, as CSV rows."""
    plan, goal, policy = args
    rows: list[tuple] = []

    def add(arm: str, phase: str, returns, goals, ends=None) -> None:
        for k, (ret, g) in enumerate(zip(returns, goals, strict=True)):
            end = "" if ends is None else f"{ends[k]:.3f}"
            rows.append((goal, arm, policy, phase, k, end, float(ret), int(g)))

    for kind in TRAINED:
        add(kind, "eval", *_judge(plan, goal, plan.checkpoint(goal, kind, policy)))
    for kind in FINE_TUNED:
        tuned = plan.checkpoint(goal, f"{kind}+fine-tune", policy)
        r = fine_tune(plan.params(goal) | {"train": True, "epsilon": plan.epsilon},
                      plan.checkpoint(goal, kind, policy), plan.fine_tune_minutes * 60.0,
                      _real_arm(plan), delay=plan.delay, seed=policy, sensors=_sensors(plan),
                      save_to=tuned)
        add(f"{kind}+fine-tune", "fine_tune", r.returns, r.goal_steps, r.end_seconds)
        add(f"{kind}+fine-tune", "eval", *_judge(plan, goal, tuned))
    return rows


def run_study(plan: StudyPlan, log=print) -> dict:
    """Train (resuming what exists), deploy, fine-tune, judge; write ``study.csv.gz`` (every
    episode), ``summary.json`` and ``sim_to_real.png`` in ``plan.out``."""
    plan.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = [(plan, g, k, p) for g in plan.goals for k in TRAINED for p in range(plan.policies)]
    jobs.sort(key=lambda j: j[2] == "nominal")  # the slow MuJoCo trainings first
    trained: list[dict] = []
    with ProcessPoolExecutor(plan.workers) as pool:
        for info in pool.map(_train_job, jobs):
            trained.append(info)
            log(f"trained {info['goal']} {info['kind']} {info['policy']}: offline greedy "
                f"{info['offline_eval']:.1f} ({info['cpu_seconds']:.0f} CPU s)")
        t_train = time.perf_counter() - t0
        rows: list[tuple] = []
        for part in pool.map(_deploy_job, [(plan, g, p) for g in plan.goals
                                           for p in range(plan.policies)]):
            rows.extend(part)
            log(f"deployed {part[0][0]} policy {part[0][2]}")
    with gzip.open(plan.out / "study.csv.gz", "wt", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        w.writerows(rows)
    summary = summarize(rows, plan.goals)
    summary |= {"plan": {k: (str(v) if isinstance(v, Path) else v)
                         for k, v in dataclasses.asdict(plan).items()},
                "trained": sorted(trained, key=lambda i: (i["goal"], i["kind"], i["policy"])),
                "wall_seconds": {"train": t_train, "all": time.perf_counter() - t0}}
    _write_json(plan.out / "summary.json", summary)
    plot_study(plan.out / "sim_to_real.png", rows, summary, plan.fine_tune_minutes)
    return summary


def _finite(v):
    """JSON has no NaN: an undefined number is null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(_finite(data), indent=1, allow_nan=False))


def report_again(out: Path) -> dict:
    """The summary and plot again from ``out/study.csv.gz`` (its plan from summary.json)."""
    old = json.loads((out / "summary.json").read_text())
    rows = read_rows(out / "study.csv.gz")
    summary = summarize(rows, tuple(old["plan"]["goals"]))
    summary = old | summary
    _write_json(out / "summary.json", summary)
    plot_study(out / "sim_to_real.png", rows, summary, old["plan"]["fine_tune_minutes"])
    return summary


def print_table(summary: dict) -> None:
    """One line per protocol and arm: policies, mean return, goal %, kept (95 % CI)."""
    print(f"{'goal':<10} {'arm':<22} {'n':>3} {'return':>8} {'goal %':>7}  kept [95 % CI]")
    for goal, part in summary["goals"].items():
        for arm, row in part["arms"].items():
            k = [math.nan if v is None else v for v in row["kept"]]
            print(f"{goal:<10} {arm:<22} {row['policies']:>3} {row['return_mean']:>8.1f} "
                  f"{100 * row['reach_fraction']:>6.1f}%  {k[0]:.2f} [{k[1]:.2f}, {k[2]:.2f}]")
        for kind, g in part["fine_tune_gain"].items():
            print(f"{goal:<10} fine-tuning {kind}: greedy goal score {g['mean']:+.1f} "
                  f"± {g['ci95']:.1f} (95 % CI), raised {g['raised']} of {g['policies']}, "
                  f"paired t p = {g['p']:.3g} (Holm {g.get('p_holm', math.nan):.3g})")


def read_rows(path: Path) -> list[tuple]:
    """``study.csv.gz``'s rows, typed as ``run_study`` wrote them."""
    with gzip.open(path, "rt", newline="") as f:
        r = csv.reader(f)
        if tuple(next(r)) != CSV_COLUMNS:
            raise ValueError(f"{path}: not a sim-to-real study file (columns differ)")
        return [(g, a, int(p), ph, int(k), e, float(ret), int(gs))
                for g, a, p, ph, k, e, ret, gs in r]


def _scores(rows: list[tuple], goal: str, arm: str) -> dict[int, np.ndarray]:
    """Per policy, the goal scores of its greedy judgement."""
    out: dict[int, list[float]] = {}
    for g, a, p, ph, _k, _e, ret, _gs in rows:
        if g == goal and a == arm and ph == "eval":
            out.setdefault(p, []).append(ret + FLOOR)
    return {p: np.asarray(v) for p, v in sorted(out.items())}


def kept_ratio(arm: dict[int, np.ndarray], ref: dict[int, np.ndarray], n_boot: int = 4000,
               seed: int = 0) -> tuple[float, float, float]:
    """Mean goal score of ``arm``'s policies over ``ref``'s, with a 95 % bootstrap interval
    (both groups' policies resampled independently: the reference is trained apart)."""
    a = np.array([v.mean() for v in arm.values()])
    b = np.array([v.mean() for v in ref.values()])
    if not len(a) or not len(b) or b.mean() <= 0:
        return (float("nan"),) * 3
    rng = np.random.default_rng(seed)
    ia = rng.integers(0, len(a), (n_boot, len(a)))
    ib = rng.integers(0, len(b), (n_boot, len(b)))
    den = b[ib].mean(axis=1)
    boots = a[ia].mean(axis=1)[den > 0] / den[den > 0]
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return float(a.mean() / b.mean()), float(lo), float(hi)


def summarize(rows: list[tuple], goals: tuple[str, ...]) -> dict:
    """Per protocol and arm: policies, mean return, goal %, goal score, kept (95 % CI); and
    the fine-tuning gain per policy (after − before, greedy), with its mean and 95 % CI."""
    out: dict = {"goals": {}}
    for goal in goals:
        ref = _scores(rows, goal, REFERENCE)
        table = {}
        for arm in (REFERENCE, *ARMS):
            sc = _scores(rows, goal, arm)
            if not sc:
                continue
            means = np.array([v.mean() for v in sc.values()])
            reach = np.mean([np.mean(v > 0) for v in sc.values()])
            table[arm] = {"policies": len(sc), "return_mean": float(means.mean() - FLOOR),
                          "goal_score_mean": float(means.mean()),
                          "goal_score_per_policy": [float(m) for m in means],
                          "reach_fraction": float(reach),
                          "kept": kept_ratio(sc, ref)}
        gains = {}
        for kind in FINE_TUNED:
            before, after = _scores(rows, goal, kind), _scores(rows, goal, f"{kind}+fine-tune")
            d = np.array([after[p].mean() - before[p].mean() for p in before if p in after])
            if len(d) > 1:
                sd = d.std(ddof=1)
                half = t_ppf(0.975, len(d) - 1) * sd / np.sqrt(len(d))
                t = d.mean() / (sd / np.sqrt(len(d))) if sd > 0 else math.nan
                p = 2.0 * (1.0 - t_cdf(abs(t), len(d) - 1)) if sd > 0 else math.nan
                gains[kind] = {"mean": float(d.mean()), "ci95": float(half), "p": float(p),
                               "raised": int(np.sum(d > 0)), "policies": len(d)}
        out["goals"][goal] = {"arms": table, "fine_tune_gain": gains}
    _holm([g for part in out["goals"].values() for g in part["fine_tune_gain"].values()])
    return out


def _holm(tests: list[dict]) -> None:
    """Holm's correction over the fine-tuning gains' paired t-tests (``p_holm``)."""
    finite = [t for t in tests if math.isfinite(t["p"])]
    for t, p in zip(finite, holm([t["p"] for t in finite]), strict=True):
        t["p_holm"] = p


def minute_curve(rows: list[tuple], goal: str, arm: str, minutes: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Mean return per live minute of fine-tuning (the mean over policies of each policy's
    mean in that minute)."""
    edges = np.arange(0.0, max(1, int(np.ceil(minutes - 1e-9))) + 1.0)
    per: dict[int, list[list[float]]] = {}
    for g, a, p, ph, _k, e, ret, _gs in rows:
        if g == goal and a == arm and ph == "fine_tune" and e != "":
            m = min(int(float(e) // 60.0), len(edges) - 2)
            per.setdefault(p, [[] for _ in edges[:-1]])[m].append(ret)
    if not per:
        return edges[1:], np.full(len(edges) - 1, np.nan)
    curves = np.array([[np.mean(b) if b else np.nan for b in bins] for bins in per.values()])
    return edges[1:], np.nanmean(curves, axis=0)


def plot_study(path: Path, rows: list[tuple], summary: dict, minutes: float) -> None:
    """Per protocol: return against live minutes while fine-tuning, with the greedy levels of
    every arm on the real arm as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    goals = list(summary["goals"])
    fig, axes = plt.subplots(1, len(goals), figsize=(6.0 * len(goals), 4.2), squeeze=False)
    colors = {"nominal": "C0", "randomized": "C1", REFERENCE: "C2"}
    for ax, goal in zip(axes[0], goals, strict=True):
        arms = summary["goals"][goal]["arms"]
        for kind in FINE_TUNED:
            x, y = minute_curve(rows, goal, f"{kind}+fine-tune", minutes)
            ax.plot(x, y, "-o", color=colors[kind], ms=3, label=f"{kind}: fine-tuning (ε > 0)")
            if f"{kind}+fine-tune" in arms:
                ax.axhline(arms[f"{kind}+fine-tune"]["return_mean"], color=colors[kind],
                           ls=":", label=f"{kind}+fine-tune, greedy after")
            if kind in arms:
                ax.axhline(arms[kind]["return_mean"], color=colors[kind], ls="--",
                           label=f"{kind}, greedy before")
        if REFERENCE in arms:
            ax.axhline(arms[REFERENCE]["return_mean"], color=colors[REFERENCE], ls="-",
                       lw=2, label="trained on the real arm, greedy")
        ax.set_title(f"goal protocol '{goal}' (mean over policies)", fontsize=10)
        ax.set_xlabel("minutes of fine-tuning on the real arm (plant time)")
        ax.set_ylabel("return per episode")
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
