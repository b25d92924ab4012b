"""The learner of the live stack, ROS-free: observations and echoes in, commands and updates out.

Timing (DESIGN.md §2): observation k is stamped ``t_k`` (plant clock); the command computed from
it carries the same stamp; it takes effect at ``e_k``. Step k covers ``[t_k, t_{k+1})``; its
effective action ``â_k`` is the time-weighted mean of the commands active at the plant during it
(``ActionTimeline``). Step k's update (eq. 8) needs ``â_{k+1}``, so it waits in a small queue
until observation k+2 has arrived and every command stamped before ``t_{k+2}`` is accounted for
(echoed, or given up after ``echo_timeout``). Selection and sending of the next command come
first; updates run after, off the observation→command path.

Delay sources:
* ``echo``: effect instants from the plant's actuation echo (the simulator, or a hardware adapter);
* ``estimate``: no echo (a real arm); ``e = t + (receipt − t) + compute + actuation_latency``;
* ``fixed``: a pinned relative delay τ: ``e = t + τ·h``.

Effective action (``effective_action``): ``measured`` weights each command by the time it
really acted (its own ``e``: the exact ``â_k`` under jitter); ``median`` places every command at
``t + d̃`` with ``d̃`` the running median delay, which is eq. (9) with the nominal
``τ = d̃ / h``: the pair updated no longer carries the jitter. Offline under ±10 ms jitter the
nominal variant learned better (docs/RESULTS.md, "Jittered delay"); with a constant delay the
two agree.

The same ``TDAgent.learn`` serves this live learner, the offline runs' logic and learning from a
bag (``replay``: the recorded command replaces the agent's selection).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from delay_rl_ros.core.agents import AugmentedState, TDAgent
from delay_rl_ros.core.delay_estimation import DelayEstimator, estimated_delay
from delay_rl_ros.core.effective_action import ActionTimeline, split_delay
from delay_rl_ros.core.envs.two_link_arm import (
    GOAL_ANGLE,
    GOAL_VELOCITY,
    arm_in_region,
    arm_region_reward,
)

DELAY_SOURCES = ("echo", "estimate", "fixed")
EFFECTIVE_ACTIONS = ("measured", "median")


def to_ns(t: float) -> int:
    return int(round(t * 1e9))


@dataclass
class LearnerConfig:
    """Timing and episode settings of the live learner (the node's ROS parameters)."""

    h: float = 0.05
    delay_source: str = "echo"
    fixed_delay_steps: float = 0.74
    actuation_latency: float = 0.0
    echo_timeout: float = 0.5
    delay_window: int = 21
    effective_action: str = "measured"
    episode_steps: int = 60
    end_on_goal: bool = False
    train: bool = True
    augment_steps: int = 1
    goal_angle: float = GOAL_ANGLE
    goal_velocity: float = GOAL_VELOCITY

    def __post_init__(self) -> None:
        if not (math.isfinite(self.h) and self.h > 0):
            raise ValueError(f"control_period must be > 0, got {self.h}")
        if self.delay_source not in DELAY_SOURCES:
            raise ValueError(f"delay_source must be one of {', '.join(DELAY_SOURCES)}, "
                             f"got {self.delay_source!r}")
        if self.effective_action not in EFFECTIVE_ACTIONS:
            raise ValueError(f"effective_action must be one of {', '.join(EFFECTIVE_ACTIONS)}, "
                             f"got {self.effective_action!r}")
        split_delay(self.fixed_delay_steps)  # raises naming the delay
        if not (math.isfinite(self.actuation_latency) and self.actuation_latency >= 0):
            raise ValueError(f"actuation_latency must be >= 0, got {self.actuation_latency}")
        if not self.echo_timeout > 0:
            raise ValueError(f"echo_timeout must be > 0, got {self.echo_timeout}")
        if self.episode_steps < 1:
            raise ValueError(f"episode_steps must be >= 1, got {self.episode_steps}")
        if not self.goal_angle > 0:
            raise ValueError(f"goal_angle must be > 0, got {self.goal_angle}")
        if not self.goal_velocity > 0:
            raise ValueError(f"goal_velocity must be > 0, got {self.goal_velocity}")
        if self.augment_steps < 0:
            raise ValueError(f"augment_steps must be >= 0, got {self.augment_steps}")


@dataclass
class Step:
    """One control step as the learner saw it."""

    k: int
    stamp: float
    state: np.ndarray  # the learner's state (augmented when the method is)
    action_index: int
    action: np.ndarray
    explored: bool
    reward: float = math.nan  # r_{k+1}, known when observation k+1 arrives
    effective: np.ndarray | None = None
    weights: tuple = field(default_factory=tuple)  # (command_ids, fractions) of â_k


@dataclass(frozen=True)
class Decision:
    """What the node must do after an observation."""

    stamp: float
    action_index: int
    torque: np.ndarray
    episode_over: bool
    episode_return: float


class LiveLearner:
    """Turns a stream of stamped observations and echoes into commands and dSARSA/... updates."""

    def __init__(self, agent: TDAgent, config: LearnerConfig | None = None) -> None:
        self.agent = agent
        self.config = config or LearnerConfig()
        grid = agent.q.action_grid if hasattr(agent.q, "action_grid") else None
        if grid is None:
            raise ValueError("the live learner needs a Q function over a torque grid")
        self.grid = np.asarray(grid)
        zero = np.zeros(self.grid.shape[1])
        self.augment = (AugmentedState(self.config.augment_steps, zero)
                        if agent.method.augmented else None)
        self.delay = DelayEstimator(self.config.delay_window)
        self.timeline = ActionTimeline(zero)
        self._sent: dict[int, float] = {}  # command stamp (ns) -> send time, awaiting echo
        self.steps: deque[Step] = deque()
        self.episode = 0
        self.k = 0
        self.episode_return = 0.0
        self.update_count = 0
        self.lost_commands = 0
        self.last_updates: deque[Step] = deque(maxlen=64)
        self.begin_episode()

    # ------------------------------------------------------------------ episode bookkeeping
    def begin_episode(self) -> None:
        self.agent.end_episode()
        self.steps.clear()
        self._sent.clear()
        self.timeline = ActionTimeline(np.zeros(self.grid.shape[1]))
        if self.augment is not None:
            self.augment.reset()
        self.k = 0
        self.episode_return = 0.0

    @property
    def queue_depth(self) -> int:
        return max(0, len(self.steps) - 1)

    @property
    def delay_estimate(self) -> float:
        if self.config.delay_source == "fixed":
            return self.config.fixed_delay_steps * self.config.h
        return self.delay.estimate

    # ------------------------------------------------------------------ inputs
    def observe(self, stamp: float, joint_state, action_index: int | None = None) -> Decision:
        """Observation k (measured at ``stamp``) → the command to send (``Decision``).

        ``action_index`` replaces the agent's selection (learning from a recorded run). When
        the episode is over (``Decision.episode_over``) the node sends nothing and calls
        ``finish_episode``.
        """
        x = np.asarray(joint_state, dtype=np.float64).ravel()
        if x.size != 4 or not np.all(np.isfinite(x)):
            raise ValueError(f"joint state must be 4 finite numbers, got {x.tolist()}")
        if self.steps and stamp <= self.steps[-1].stamp:
            raise ValueError(f"observation stamp {stamp:.6f} is not after the previous one "
                             f"({self.steps[-1].stamp:.6f})")
        if self.steps:
            r = float(arm_region_reward(x, self.config.goal_angle, self.config.goal_velocity))
            self.steps[-1].reward = r
            self.episode_return += r
        state = self.augment.state(x) if self.augment is not None else x
        over = bool(self.k >= self.config.episode_steps
                    or (self.config.end_on_goal and self.k > 0
                        and arm_in_region(x, self.config.goal_angle, self.config.goal_velocity)))
        if over:
            # s_T only bootstraps the last update and its action is never sent: take the greedy
            # action, first on ties, so that a recording (which has no command for s_T) rebuilds
            # exactly the same update (learn-from-bag).
            action_index, explored = int(np.argmax(self.agent.q.grid_values(state))), False
        elif action_index is None:
            if self.config.train:
                action_index, explored = self.agent.select_action(state)
            else:
                action_index, explored = self.agent.greedy_action(state), False
        else:
            values = self.agent.q.grid_values(state)
            explored = bool(values[action_index] != values.max())
        torque = self.grid[int(action_index)].copy()
        self.steps.append(Step(self.k, float(stamp), state, int(action_index), torque, explored))
        if self.augment is not None:
            self.augment.push(torque)
        self.k += 1
        return Decision(float(stamp), int(action_index), torque, over, self.episode_return)

    def command_sent(self, stamp: float, receipt: float, sent: float) -> None:
        """The command of observation ``stamp`` left the learner at ``sent`` (learner clock)."""
        src = self.config.delay_source
        if src == "echo":
            self._sent[to_ns(stamp)] = sent
            return
        if src == "fixed":
            effect = stamp + self.config.fixed_delay_steps * self.config.h
        else:
            d = estimated_delay(stamp, receipt, sent - receipt, self.config.actuation_latency)
            self.delay.add(d)
            effect = self._effect_time(stamp, stamp + d)
        self.timeline.record(effect, self._command_of(stamp), to_ns(stamp))

    def echo(self, command_stamp: float, effect_time: float) -> bool:
        """The plant applied the command stamped ``command_stamp`` at ``effect_time``.

        Returns False (and ignores it) for an echo of a command this episode did not send.
        """
        if self.config.delay_source != "echo":
            return False
        key = to_ns(command_stamp)
        if self._sent.pop(key, None) is None:
            return False
        self.delay.add(max(0.0, effect_time - command_stamp))
        self.timeline.record(self._effect_time(command_stamp, effect_time),
                             self._command_of(command_stamp), key)
        return True

    def _effect_time(self, stamp: float, measured: float) -> float:
        """Where the timeline places a command: its own effect time, or stamp + median delay."""
        if self.config.effective_action == "median":
            return stamp + self.delay.estimate
        return measured

    def _command_of(self, stamp: float) -> np.ndarray:
        key = to_ns(stamp)
        for s in reversed(self.steps):
            if to_ns(s.stamp) == key:
                return s.action
        raise ValueError(f"no command was computed for stamp {stamp:.6f}")

    # ------------------------------------------------------------------ learning
    def _accounted_before(self, t: float, now: float) -> bool:
        """Every command stamped before ``t`` has a known effect time (or was given up)."""
        limit = to_ns(t)
        for key, sent in list(self._sent.items()):
            if key < limit:
                if now - sent > self.config.echo_timeout:
                    del self._sent[key]
                    self.lost_commands += 1
                else:
                    return False
        return True

    def _effective(self, step: Step, t_end: float) -> np.ndarray:
        w = self.timeline.step_weights(step.stamp, t_end)
        step.weights = (w.command_ids, w.weights)
        return w.mean_action

    def _update_action(self, step: Step, t_end: float) -> np.ndarray:
        if self.agent.method.delay_aware:
            if step.effective is None:
                step.effective = self._effective(step, t_end)
            return step.effective
        return step.action

    def process(self, now: float) -> list[Step]:
        """Run every update whose timeline is complete; returns the steps updated."""
        done: list[Step] = []
        if not self.config.train:
            while len(self.steps) > 2:
                self.steps.popleft()
            return done
        while len(self.steps) >= 3 and self._accounted_before(self.steps[2].stamp, now):
            s0, s1, s2 = self.steps[0], self.steps[1], self.steps[2]
            a0 = self._update_action(s0, s1.stamp)
            a1 = self._update_action(s1, s2.stamp)
            self.agent.learn(s0.state, a0, s0.reward, s1.state, a1,
                             next_exploratory=s1.explored)
            self.steps.popleft()
            self.update_count += 1
            self.last_updates.append(s0)
            done.append(s0)
        if self.steps:
            self.timeline.prune(self.steps[0].stamp)
        return done

    def finish_episode(self, now: float, terminal: bool = False) -> list[Step]:
        """Flush the queue at the end of an episode, then reset traces and the timeline.

        The last steps' successors never act on the plant, so their effective action comes from
        the delay estimate (eq. 9 generalised) instead of echoes; a time limit bootstraps, a goal
        ``terminal`` does not.
        """
        done = self.process(now)
        if self.config.train and len(self.steps) >= 2:
            self._sent.clear()
            tau = self.delay_estimate / self.config.h if self.delay.ready or \
                self.config.delay_source == "fixed" else 0.0
            for s in self.steps:  # commands the plant never echoed: assume the estimated delay
                key = to_ns(s.stamp)
                if not self.timeline.has(key):
                    self.timeline.record(s.stamp + tau * self.config.h, s.action, key)
            while len(self.steps) >= 2:
                s0, s1 = self.steps[0], self.steps[1]
                a0 = self._update_action(s0, s1.stamp)
                last = len(self.steps) == 2
                a1 = self._update_action(s1, s1.stamp + self.config.h)
                self.agent.learn(s0.state, a0, s0.reward, s1.state, a1,
                                 terminal=terminal and last, next_exploratory=s1.explored)
                self.steps.popleft()
                self.update_count += 1
                self.last_updates.append(s0)
                done.append(s0)
        self.episode += 1
        self.begin_episode()
        return done
