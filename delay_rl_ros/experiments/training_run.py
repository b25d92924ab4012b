"""One offline training run of the live learner's Q function on the simulated arm
(``train_run``): its specification (``TrainSpec``), the learner ``build_learner`` makes from
it, chunks of ``CHUNK_EPISODES`` episodes on the jitted arm (``run_arm``) or a plant engine
(``PlantRunner``), the greedy evaluation from fixed start states (``evaluate``), and the
checkpoint it deploys as (``checkpoint_of``).

Apart from ``experiments.train`` (several runs on a backend, progress, stop requests, the best
run kept) because one run is all a worker, the projection and the sim-to-real studies need;
``experiments.train`` re-exports these names.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from delay_rl_ros.core.arm.arm_description import ArmDescription
from delay_rl_ros.core.arm.plant import random_start_state
from delay_rl_ros.core.live.checkpoint import arm_metadata, checkpoint_state
from delay_rl_ros.core.live.learner_parameters import LearnerParameters, build_learner
from delay_rl_ros.core.live.live_learner import LiveLearner
from delay_rl_ros.core.runs.arm import run_arm
from delay_rl_ros.experiments.delays import DelayDistribution

CHUNK_EPISODES = 250
#: eq. (14): a step in the goal region earns +100, any other −1
GOAL_REWARD, STEP_PENALTY = 100.0, -1.0


def sim_start_states(seed: int, n: int) -> np.ndarray:
    """The start states ``sim_node`` with ``seed`` gives its first ``n`` episodes (its initial
    state, then one per ``~/reset``), so an offline evaluation sees the live episodes' starts."""
    rng = np.random.default_rng(seed)
    return np.array([random_start_state(rng) for _ in range(n)])


def goal_steps(returns: np.ndarray, episode_steps: int) -> np.ndarray:
    """Steps in the goal region per episode, from its eq. (14) return."""
    return np.rint((np.asarray(returns) - STEP_PENALTY * episode_steps)
                   / (GOAL_REWARD - STEP_PENALTY)).astype(int)


@dataclass
class TrainSpec:
    """One training job: learner parameters, the delay, episodes and the evaluation."""

    params: dict[str, Any]
    delays: DelayDistribution
    episodes: int
    seed: int = 0
    eval_episodes: int = 100
    eval_seed: int = 0
    plant: str = "analytic"
    """``analytic`` (the jitted paper's arm) or ``mujoco`` (``model``, ``joints``)."""
    model: str = ""
    joints: tuple[str, ...] = ()
    description: ArmDescription | None = None
    """The arm (None: the learner parameters' own, ``LearnerParameters.arm``: the paper's arm
    shape, or their ``arm_description``'s); its joint names, torque grid and goal region
    override the learner parameters."""
    randomize: bool = False
    """Domain randomization: every episode draws the knobs from the description's ranges."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {self.episodes}")
        if self.eval_episodes < 1:
            raise ValueError(f"--eval-episodes must be >= 1, got {self.eval_episodes}")
        if self.plant not in ("analytic", "mujoco"):
            raise ValueError(f"--plant must be analytic or mujoco, got {self.plant!r}")
        joints = self.arm(self.learner_params()).n_joints
        if self.plant == "analytic" and joints != 2:
            raise ValueError(f"the analytic plant is the paper's two-joint arm, the learner has "
                             f"{joints} joints: train on a model of them (--plant mujoco "
                             "--model FILE)")

    def learner_params(self) -> dict[str, Any]:
        """The learner parameters with the description's joints, grid and goal region."""
        if self.description is None:
            return dict(self.params)
        return dict(self.params) | self.description.learner_overrides()

    def typed_parameters(self, params: dict[str, Any] | None = None) -> LearnerParameters:
        """The learner's parameters (``params``, default ``learner_params()``), typed, with the
        description's tiles (``LearnerParameters.for_arm``) when there is one."""
        params = self.learner_params() if params is None else params
        if self.description is None:
            return LearnerParameters.from_dict(params)
        return LearnerParameters.for_arm(params, self.description)

    def arm(self, params: dict[str, Any] | None = None) -> ArmDescription:
        """The arm trained on (``params``: the learner parameters used)."""
        if self.description is not None:
            return self.description
        return LearnerParameters.from_dict(params or self.params).arm()  # its arm_description

    @property
    def jitted(self) -> bool:
        """Today's fast path (``run_arm``): the analytic plant, nominal, the paper's goal
        pose (0) and starts; anything else steps a plant engine (``run_plant_arm``)."""
        arm = self.arm(self.learner_params())
        return (self.plant == "analytic" and not self.randomize
                and not any(arm.goal_pose) and all(arm.continuous)
                and arm.start_low == (-math.pi,) * 2 and arm.start_high == (math.pi,) * 2)

    def run_seed(self, run: int) -> int:
        return int(np.random.SeedSequence(self.seed, spawn_key=(run,)).generate_state(1)[0])


@dataclass
class RunResult:
    """One trained run: its returns, the greedy evaluation, the weights (for the best)."""

    run: int
    seed: int
    episodes: int
    train_seconds: float
    returns: np.ndarray
    eval_returns: np.ndarray
    episode_steps: int
    interrupted: bool = False
    weights: np.ndarray | None = field(default=None, repr=False)
    absorbing: bool = False  # the goal protocol (end_on_goal): reaching the goal ends it

    @property
    def steps_per_second(self) -> float:
        return self.episodes * self.episode_steps / self.train_seconds \
            if self.train_seconds > 0 else 0.0

    @property
    def eval_mean(self) -> float:
        return float(np.mean(self.eval_returns))

    @property
    def eval_goal_fraction(self) -> float:
        if self.absorbing:  # 100 − k on reaching it at step k, −T otherwise
            return float(np.mean(self.eval_returns > STEP_PENALTY * self.episode_steps))
        return float(np.mean(goal_steps(self.eval_returns, self.episode_steps) > 0))

    @property
    def final_mean(self) -> float:
        """Mean learning return over the last 10 % of episodes (ε-greedy, learning)."""
        if self.returns.size == 0:
            return math.nan
        return float(np.mean(self.returns[-max(1, self.returns.size // 10):]))

    def as_dict(self) -> dict:
        return {"run": self.run, "seed": self.seed, "episodes": self.episodes,
                "interrupted": self.interrupted, "train_seconds": round(self.train_seconds, 3),
                "steps_per_second": round(self.steps_per_second),
                "final_learning_return": self.final_mean,
                "greedy_eval_return": self.eval_mean,
                "greedy_eval_goal_fraction": self.eval_goal_fraction}


def _arm_kwargs(learner: LiveLearner, delays: DelayDistribution) -> dict:
    """run_arm's arguments for this learner at this delay (one place for train and eval)."""
    cfg, agent = learner.config, learner.agent
    return dict(
        delay_steps=delays.nominal / cfg.h, jitter=delays.jitter,
        effective="measured" if cfg.effective_action == "measured" else "constant",
        episode_seconds=cfg.episode_steps * cfg.h, alpha=agent.alpha, gamma=agent.gamma,
        epsilon=agent.epsilon, h=cfg.h, q=agent.q, goal=(cfg.goal_angle, cfg.goal_velocity),
        delay_samples=delays.samples if delays.empirical else None,
        aug_m=cfg.augment_steps, goal_protocol="absorbing" if cfg.end_on_goal else "hold",
        params=cfg.identify.arm)  # the arm model the checkpoint records (identify_arm)


def check_layout(learner: LiveLearner, arm: ArmDescription) -> None:
    """The learner's Q (what training updates and learner_node deploys) must fit the
    description: the same tile widths, wraps and torque grid (a learner built with
    ``TrainSpec.typed_parameters`` has them by construction)."""
    q, want = learner.agent.q, arm.q_function(table_size=64)
    q = getattr(q, "memoryless", q)  # the hybrid: its memoryless coding
    n = arm.n_joints
    same = (q.coder.inv_widths.size >= 2 * n
            and np.allclose(q.coder.inv_widths[:2 * n], want.coder.inv_widths[:2 * n],
                            rtol=1e-12)
            and np.array_equal(q.coder.periods[:2 * n], want.coder.periods[:2 * n])
            and np.array_equal(q.action_grid, want.action_grid))
    if not same:
        raise ValueError("the arm description's tile coding (widths "
                         f"{[round(w, 4) for w in arm.state_widths()]}, ranges "
                         f"{[[round(v, 3) for v in r] for r in arm.position_ranges]}) is not "
                         "the learner's: learner_node could not deploy the checkpoint")


class PlantRunner:
    """``run_arm`` or ``run_plant_arm`` for a spec, with the engine made once per process."""

    def __init__(self, spec: TrainSpec, learner: LiveLearner) -> None:
        self.spec, self.learner = spec, learner
        self.arm = spec.arm(spec.learner_params())
        self.jitted = spec.jitted
        self.engine = None if self.jitted else self._engine()

    def _engine(self):
        from delay_rl_ros.core.runs.plant_arm import plant_engine

        s = self.spec
        joints = s.joints or (self.arm.joints if s.plant == "mujoco" else ())
        return plant_engine(s.plant, s.model, self.arm, s.randomize, tuple(joints),
                            self._arm_model())

    @property
    def model_path(self):
        """The model file the plant was built from (None: the analytic arm)."""
        return getattr(self.engine, "model_path", None)

    def _arm_model(self):
        """The analytic arm's numbers (``identify_arm``, what the jitted run integrates)."""
        return self.learner.config.identify.arm if self.spec.plant == "analytic" else None

    def _make(self, knobs):
        from delay_rl_ros.core.plants import make_engine

        return make_engine(self.spec.plant, self.spec.model, tuple(self.spec.joints), knobs,
                           self._arm_model(), hold=self.arm.hold)

    def __call__(self, learn: bool = True, **kwargs) -> np.ndarray:
        from delay_rl_ros.core.runs.plant_arm import run_plant_arm

        kw = _arm_kwargs(self.learner, self.spec.delays) | kwargs
        method = self.learner.agent.method
        if self.jitted:
            returns, _, _ = run_arm(method, learn=learn, **kw)
        else:
            kw.pop("goal")  # the description's region, around its goal pose
            kw.pop("params")  # the engine's arm (``_arm_model``)
            returns, _, _ = run_plant_arm(
                method, self.engine, description=self.arm, learn=learn,
                randomize=self.spec.randomize and learn, make_engine=self._make, **kw)
        return returns

    def eval_starts(self) -> np.ndarray:
        """sim_node's starts for ``eval_seed`` (the paper's start distribution), else the
        description's, drawn from ``eval_seed``."""
        s, arm = self.spec, self.arm
        if arm.start_low == (-math.pi,) * arm.n_joints and \
                arm.start_high == (math.pi,) * arm.n_joints and arm.n_joints == 2:
            return sim_start_states(s.eval_seed, s.eval_episodes)
        return arm.start_states(s.eval_episodes, np.random.default_rng(s.eval_seed))


def evaluate(learner: LiveLearner, delays: DelayDistribution, start_states: np.ndarray,
             seed: int = 0, runner: PlantRunner | None = None) -> np.ndarray:
    """Greedy returns (ε = 0, no learning) of the learner's Q from ``start_states`` (on the
    runner's nominal plant; None: the jitted paper's arm)."""
    if runner is not None:
        return runner(learn=False, n_episodes=len(start_states), start_states=start_states,
                      seed=seed)
    returns, _, _ = run_arm(learner.agent.method, n_episodes=len(start_states),
                            start_states=start_states, seed=seed, learn=False,
                            **_arm_kwargs(learner, delays))
    return returns


def train_run(spec: TrainSpec, run: int = 0,
              progress: Callable[[int, float], None] | None = None,
              stop: Callable[[], bool] = lambda: False) -> tuple[RunResult, LiveLearner]:
    """Train run ``run`` of ``spec`` chunk by chunk; ``progress(episodes, mean_return)`` after
    each; ``stop()`` True ends it early. Returns the result and the trained learner."""
    seed = spec.run_seed(run)
    learner = build_learner(spec.typed_parameters(spec.learner_params()
                                                  | {"seed": seed % 2**31}))
    runner = PlantRunner(spec, learner)
    if spec.description is not None:
        check_layout(learner, runner.arm)
    learner.arm = arm_metadata(runner.arm, spec.plant, runner.model_path, spec.randomize)
    rng = np.random.default_rng(seed)
    returns: list[np.ndarray] = []
    done, seconds = 0, 0.0
    while done < spec.episodes and not stop():
        n = min(CHUNK_EPISODES, spec.episodes - done)
        t0 = time.perf_counter()
        r = runner(n_episodes=n, seed=int(rng.integers(2**31)))
        seconds += time.perf_counter() - t0
        returns.append(r)
        done += n
        if progress is not None:
            progress(n, float(r.mean()))
    ev = evaluate(learner, spec.delays, runner.eval_starts(), seed=spec.eval_seed,
                  runner=None if runner.jitted else runner)
    learner.episode = done
    learner.agent.updates = done * learner.config.episode_steps
    result = RunResult(run, seed, done, seconds, np.concatenate(returns) if returns else
                       np.zeros(0), ev, learner.config.episode_steps,
                       interrupted=done < spec.episodes,
                       absorbing=bool(learner.config.end_on_goal))
    return result, learner


def checkpoint_of(learner: LiveLearner, spec: TrainSpec, result: RunResult) -> dict:
    """What ``learner_node`` writes (agent state, episode, ``trained_for``) plus how it was
    trained."""
    return checkpoint_state(learner) | {
        "trained_offline": {"delay": spec.delays.as_dict(), "run": result.as_dict(),
                            "effective_action": learner.config.effective_action,
                            "eval_seed": spec.eval_seed, "eval_episodes": spec.eval_episodes,
                            "params": {k: v for k, v in spec.learner_params().items()
                                       if k not in ("checkpoint",)},
                            "plant": {"plant": spec.plant, "model": spec.model,
                                      "joints": list(spec.joints),
                                      "randomize": spec.randomize},
                            "arm_description": (learner.arm or {}).get(
                                "arm_description",
                                spec.arm(spec.learner_params()).as_dict())}}
