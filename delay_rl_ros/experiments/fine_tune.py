"""Online fine-tuning from a checkpoint, simulated without ROS: ``learner_node``'s own loop
(``LearnerLoop`` built by ``build_loop`` and resumed by ``resume_learner``, as the node does
with ``checkpoint:=``) against a plant engine, on a simulated clock.

Per control period h: the plant's state at ``t_k`` reaches the learner at once, its command
takes effect ``delay`` (± ``jitter``) later and is echoed at that instant (the sim's echo);
an episode's end commands zero torque and resets the plant to a random start (angles uniform
in [−π, π), at rest, as ``sim_node``; or from an ``ArmDescription``'s start distribution, as
``sim_node`` with ``start_distribution: model``). The plant is any engine (``core.plants``: a MuJoCo
model with reality knobs is "the real arm"), the learner the node's, with ``train`` and
``epsilon`` as deployed. ``docs/TRAINING.md`` ("Fine-tuning on the arm") uses it for the
cost of starting fine-tuning from a greedy policy.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from delay_rl_ros.core.arm.arm_description import ArmDescription
from delay_rl_ros.core.arm.plant import EventDrivenPlant
from delay_rl_ros.core.envs.two_link_arm import PAPER_DELAY
from delay_rl_ros.core.live.checkpoint import (
    arm_metadata,
    arm_notes,
    checkpoint_state,
    resume_learner,
    save_checkpoint,
)
from delay_rl_ros.core.live.journal import RESET_DONE
from delay_rl_ros.core.live.learner_loop import NS, LoopIO
from delay_rl_ros.core.live.learner_parameters import build_loop, load_learner_parameters
from delay_rl_ros.core.plants.knobs import SensorKnobs, SensorModel


@dataclass
class FineTuneResult:
    """What a fine-tuning session did: per-episode returns and goal steps, the learner's
    update counter and weights before and after, and the wall time it took."""

    returns: np.ndarray
    goal_steps: np.ndarray
    end_seconds: np.ndarray
    """Plant time at each episode's end, s from the session's start (return against minutes)."""
    updates_before: int
    updates_after: int
    weights_before: np.ndarray
    weights_after: np.ndarray
    episode_before: int
    episode_after: int
    wall_seconds: float
    plant_seconds: float
    arm_notes: tuple[str, ...] = ()
    """How the arm the checkpoint was trained on differs from this one (``description``)."""

    def window_mean(self, first: bool, fraction: float = 0.2) -> float:
        """Mean return of the first (or last) ``fraction`` of the episodes."""
        n = max(1, int(len(self.returns) * fraction))
        part = self.returns[:n] if first else self.returns[-n:]
        return float(np.mean(part)) if part.size else math.nan


def fine_tune(params: dict[str, Any] | None, checkpoint: str | Path | None, seconds: float,
              engine, *, delay: float = PAPER_DELAY, jitter: float = 0.0, seed: int = 0,
              save_to: str | Path | None = None, sensors: SensorKnobs | None = None,
              max_episodes: int = 0, description: ArmDescription | None = None
              ) -> FineTuneResult:
    """Run the learner (``params``: learner_node parameters over the defaults, e.g.
    ``{"train": True, "epsilon": 0.02}``) resumed from ``checkpoint`` (None: fresh weights)
    for ``seconds`` of plant time on ``engine`` (a ``PlantEngine`` of the learner's joints), or
    until ``max_episodes`` episodes ended (0: no limit); ``sensors``: what the encoders report
    (noise, quantization; None: the true state), drawn from their own random stream so that
    every policy run with the same ``seed`` sees the same start states; ``save_to``: write the
    learner's checkpoint there at the end (as the node does at shutdown); ``description``: draw
    the starts from its start distribution (None: uniform angles) and compare it with the arm
    the checkpoint was trained on (``FineTuneResult.arm_notes``)."""
    p, _ = load_learner_parameters(overrides={"seed": seed} | dict(params or {}))
    run = _FineTuneSession(p, engine, delay, jitter, seed, description)
    learner = run.learner
    if checkpoint is not None:
        resume_learner(learner, checkpoint)
        learner.update_count = learner.agent.updates  # as learner_node does on resume
    notes = () if description is None else tuple(arm_notes(learner.arm, arm_metadata(
        description, engine.name, getattr(engine, "model_path", None))))
    weights_before = learner.agent.q.weights.copy()
    updates_before, episode_before = learner.agent.updates, learner.episode
    sensor = (SensorModel(sensors, np.random.default_rng(seed + 2), engine.continuous)
              if sensors is not None else None)
    wall0 = time.perf_counter()
    run.run(seconds, sensor, max_episodes)
    if save_to is not None:
        save_checkpoint(Path(save_to), checkpoint_state(learner))
    return FineTuneResult(np.array(run.returns), np.array(run.goals, dtype=int),
                          np.array(run.ends), updates_before,
                          learner.agent.updates, weights_before,
                          learner.agent.q.weights.copy(), episode_before, learner.episode,
                          time.perf_counter() - wall0, seconds, notes)


class _FineTuneSession:
    """The learner node's loop (``build_loop`` of parameters ``p``) and a plant on one
    simulated clock: an event queue of control ticks and command effects (each effect also
    the command's echo), the episodes' returns, goal steps and end times as they end."""

    def __init__(self, p, engine, delay: float, jitter: float, seed: int,
                 description: ArmDescription | None) -> None:
        self.clock = [1_000_000_000 * NS]
        self.sent: list[tuple[int, int]] = []
        clock = self.clock
        self.loop = build_loop(p, LoopIO(node_clock_ns=lambda: clock[0],
                                         send=lambda stamp, a: self.sent.append((stamp, a)),
                                         wall=lambda: clock[0] * 1e-9,
                                         perf=lambda: clock[0] * 1e-9))
        self.learner = self.loop.learner
        self.engine, self.delay, self.jitter = engine, delay, jitter
        self.description = description
        self.rng = np.random.default_rng(seed + 1)
        self.names = list(p["joint_names"])
        self.n = len(self.names)
        self.events: list = []
        self.count = 0
        self.returns: list[float] = []
        self.goals: list[int] = []
        self.ends: list[float] = []

    def start(self) -> np.ndarray:
        """An episode's start state: the description's distribution, or uniform angles at
        rest."""
        if self.description is not None:
            return self.description.start_states(1, self.rng)[0]
        return np.r_[self.rng.uniform(-math.pi, math.pi, self.n), np.zeros(self.n)]

    def push(self, t_ns: int, prio: int, kind: str, payload=None) -> None:
        self.count += 1
        heapq.heappush(self.events, (int(t_ns), prio, self.count, kind, payload))

    def publish(self) -> None:
        """What the loop sent: each command's effect scheduled ``delay`` (± ``jitter``) later,
        zero torque, the episodes that ended, a reset of the plant."""
        out, clock = self.loop.out, self.clock
        for stamp, action in self.sent:
            d = self.delay + (self.rng.uniform(-self.jitter, self.jitter) if self.jitter
                              else 0.0)
            self.push(max(clock[0], stamp + round(max(d, 0.0) * NS)), 1, "effect",
                      (stamp, self.learner.grid[action].copy()))
        self.sent.clear()
        if out.zero_torque:
            self.plant.command(clock[0], np.zeros(self.n))
        for _episode, ret, goal in out.episodes:
            self.returns.append(ret)
            self.goals.append(goal)
            self.ends.append((clock[0] - self.t0) / NS)
        if out.reset:
            self.plant.reset(clock[0], self.start())
            self.loop.reset_result(RESET_DONE)
        out.clear()

    def run(self, seconds: float, sensor: SensorModel | None, max_episodes: int) -> None:
        """Ticks every h until ``seconds`` of plant time (or ``max_episodes`` episodes)."""
        clock, loop, names, n = self.clock, self.loop, self.names, self.n
        h_ns = round(self.learner.config.h * NS)
        self.t0 = clock[0]
        end = self.t0 + round(seconds * NS)
        self.plant = EventDrivenPlant(self.engine, self.start(), self.t0, None)
        self.push(self.t0, 2, "tick")
        while self.events:
            t_ns, _prio, _c, kind, payload = heapq.heappop(self.events)
            clock[0] = max(clock[0], t_ns)
            if kind == "tick":
                if t_ns > end or (max_episodes and len(self.returns) >= max_episodes):
                    continue
                s = self.plant.advance_to(t_ns)
                if sensor is None:
                    loop.state(t_ns, names, s.x[:n].tolist(), s.x[n:].tolist())
                else:
                    loop.state(t_ns, names, *sensor.measure(s.x[:n], s.positions, s.x[n:]))
                self.push(t_ns + h_ns, 2, "tick")
            else:  # the command acts now, and its echo reaches the learner
                stamp, torque = payload
                self.plant.command(t_ns, torque)
                loop.echo(stamp, t_ns)
            self.publish()
