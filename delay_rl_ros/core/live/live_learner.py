"""The learner of the live stack, ROS-free: observations and echoes in, commands and updates out.

Long because it is one class on purpose. The pending-update queue, the action timeline, the delay
sources and the gap/interrupt handling all read and change the same step state; the pieces that
stand alone are modules of their own (effective_action, delay_estimation, delay_identification,
agents, td).

Timing (docs/DESIGN.md §2): observation k is stamped ``t_k`` (plant clock); the command computed
from it carries the same stamp; it takes effect at ``e_k``. Step k covers ``[t_k, t_{k+1})``; its
effective action ``â_k`` is the time-weighted mean of the commands active at the plant during it
(``ActionTimeline``). Step k's update (eq. 8) needs ``â_{k+1}``, so it waits in a small queue
until observation k+2 has arrived and every command stamped before ``t_{k+2}`` is accounted for
(echoed, or given up after ``echo_timeout``). Selection and sending of the next command come
first; updates run after, off the observation→command path.

Delay sources (``delay_source``: echo, estimate, fixed, identify) and the placement of a command
on the timeline (``effective_action``: measured, median) are the objects of
``core.live.delay_sources``, which says what each one does; identification feeds every joint state,
at whatever rate, to ``measurement``, and an identified effect instant is used exactly as an
echo (a command whose effect cannot be identified is placed at ``t`` + the running estimate).

Gaps: when observation k+1 comes more than ``gap_tolerance`` periods after observation k (the
source died, the link was cut, messages were lost), the plant ran meanwhile on commands the
learner does not know (the simulator's watchdog zeroes the torque after ``command_timeout``):
``observe`` ends the episode as *interrupted* first — the steps before the gap are updated as
at a time limit, the last one bootstrapping, and no update spans the gap — and observation k+1
begins a new episode. ``interrupt`` does the same on request (a clock that jumped back).

The same ``TDAgent.learn`` serves this live learner, the offline runs' logic and learning from a
bag (``replay``: the recorded command replaces the agent's selection).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from delay_rl_ros.core.arm.arm_description import ArmDescription
from delay_rl_ros.core.envs.two_link_arm import (
    DEFAULT_EPISODE_SECONDS,
    DEFAULT_H,
    GOAL_ANGLE,
    GOAL_VELOCITY,
    PAPER_DELAY_STEPS,
    arm_goal_step,
)
from delay_rl_ros.core.identification.delay_identification import Identification, IdentifierConfig
from delay_rl_ros.core.learning.agents import AugmentedState, TDAgent
from delay_rl_ros.core.live.delay_sources import DELAY_SOURCES as SOURCE_CLASSES
from delay_rl_ros.core.live.delay_sources import EFFECTIVE_ACTIONS, make_delay_source, placement
from delay_rl_ros.core.timing.delay_estimation import (
    DEFAULT_DELAY_WINDOW,
    DEFAULT_ECHO_TIMEOUT,
    DelayEstimator,
)
from delay_rl_ros.core.timing.effective_action import ActionTimeline, split_delay

DELAY_SOURCES = tuple(SOURCE_CLASSES)


def to_ns(t: float) -> int:
    return int(round(t * 1e9))


@dataclass
class LearnerConfig:
    """Timing and episode settings of the live learner (the node's ROS parameters)."""

    h: float = DEFAULT_H  # [s]
    delay_source: str = "echo"
    fixed_delay_steps: float = PAPER_DELAY_STEPS
    actuation_latency: float = 0.0
    echo_timeout: float = DEFAULT_ECHO_TIMEOUT  # [s]
    delay_window: int = DEFAULT_DELAY_WINDOW
    effective_action: str = "measured"
    episode_steps: int = round(DEFAULT_EPISODE_SECONDS / DEFAULT_H)
    end_on_goal: bool = False
    train: bool = True
    augment_steps: int = 1
    goal_angle: float = GOAL_ANGLE
    goal_velocity: float = GOAL_VELOCITY
    goal_pose: tuple[float, ...] = ()  # the goal region's centre per joint; empty: the pose 0
    identify: IdentifierConfig = field(default_factory=IdentifierConfig)
    gap_tolerance: float = 5.0  # periods between observations beyond which the episode ends

    def __post_init__(self) -> None:
        if not (math.isfinite(self.h) and self.h > 0):
            raise ValueError(f"control_period must be > 0, got {self.h}")
        if self.delay_source not in SOURCE_CLASSES:
            raise ValueError(f"delay_source must be one of {', '.join(SOURCE_CLASSES)}, "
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
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in self.goal_pose):
            raise ValueError(f"goal_pose must be finite angles, got {list(self.goal_pose)}")
        if self.augment_steps < 0:
            raise ValueError(f"augment_steps must be >= 0, got {self.augment_steps}")
        if not (math.isfinite(self.gap_tolerance) and self.gap_tolerance > 1):
            raise ValueError(f"gap_tolerance must be > 1 (periods), got {self.gap_tolerance}")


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
    stamp_ns: int = 0  # the exact stamp (float seconds of ~1.8e9 s resolve only ~0.24 µs)


@dataclass(frozen=True)
class Decision:
    """What the node must do after an observation."""

    stamp: float
    action_index: int
    torque: np.ndarray
    episode_over: bool
    episode_return: float
    interrupted: tuple[Step, ...] | None = None  # the gap before it ended an episode: its updates


class LiveLearner:
    """Turns a stream of stamped observations and echoes into commands and dSARSA/... updates."""

    def __init__(self, agent: TDAgent, config: LearnerConfig | None = None,
                 arm: ArmDescription | None = None) -> None:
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
        self.source = make_delay_source(self.config.delay_source, self)
        self.identifier = self.source.identifier
        self.timeline = ActionTimeline(zero)
        self._sent: dict[int, float] = {}  # command stamp (ns) -> send time, awaiting echo
        self.steps: deque[Step] = deque()
        self.episode = 0
        self.k = 0
        self.episode_return = 0.0
        self.update_count = 0
        self.lost_commands = 0
        self.interrupted_episodes = 0
        self.unmatched_echoes = 0  # of no command awaiting its echo (late, or not ours)
        self.last_updates: deque[Step] = deque(maxlen=64)
        self.arm: dict | None = None  # the arm it was trained on (checkpoint.arm_metadata)
        self.trained_offline: dict | None = None  # how its checkpoint was trained (train arm)
        # the goal test: eq. (14) around the pose 0 (``arm_goal_step``) on the paper's two
        # wrapped joints, else around ``goal_pose`` as the arm description tests it (the
        # training runs' test; limited joints unwrapped)
        cfg = self.config
        n = self.grid.shape[1]
        if arm is None:  # n wrapped joints (the goal test reads only wraps, pose and region)
            arm = ArmDescription() if n == 2 else ArmDescription.from_learner_parameters({
                "joint_names": [f"joint{i + 1}" for i in range(n)],
                "torque_limits": [1.0] * n, "torque_steps": 2,
                "goal_angle": cfg.goal_angle, "goal_velocity": cfg.goal_velocity})
        if arm.n_joints != n:
            raise ValueError(f"the arm description has {arm.n_joints} joints, the torque grid "
                             f"{n}")
        pose = tuple(float(v) for v in cfg.goal_pose) or (0.0,) * n
        paper = n == 2 and all(arm.continuous)
        self.goal_arm = (None if paper and not cfg.goal_pose
                         else arm.with_changes(goal_pose=pose, goal_angle=cfg.goal_angle,
                                               goal_velocity=cfg.goal_velocity))
        self.state_size = 2 * n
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
        self.episode_goal_steps = 0  # observations in the eq. (14) goal region this episode
        self.goal_reached = False  # the episode ended in an absorbing goal (end_on_goal)

    def apply_live_parameters(self, changes: dict) -> None:
        """Run-time α, ε, train (checked first: ``learner_parameters.LIVE_LEARNER_PARAMETERS``),
        from the next step on."""
        self.agent.set_rates(alpha=changes.get("alpha"), epsilon=changes.get("epsilon"))
        if "train" in changes:
            self.config.train = bool(changes["train"])

    @property
    def queue_depth(self) -> int:
        return max(0, len(self.steps) - 1)

    @property
    def delay_estimate(self) -> float:
        return self.source.estimate()

    # ------------------------------------------------------------------ inputs
    def ends_episode(self, x: np.ndarray) -> bool:
        """Whether observation ``x`` now ends the episode (time limit, or the absorbing goal)."""
        cfg = self.config
        return bool(self.k >= cfg.episode_steps or (
            cfg.end_on_goal and self.steps and self.goal_step(x, True)[1]))

    def goal_step(self, x: np.ndarray, absorbing: bool) -> tuple[float, bool]:
        """(reward, terminal) of a step ending in the joint state ``x`` (eq. 14 around the
        goal pose)."""
        if self.goal_arm is None:
            return arm_goal_step(x, absorbing, self.config.goal_angle, self.config.goal_velocity)
        return self.goal_arm.goal_step(x, absorbing)

    def observe(self, stamp: float, joint_state, action_index: int | None = None,
                stamp_ns: int | None = None) -> Decision:
        """Observation k (measured at ``stamp``) → the command to send (``Decision``).

        ``action_index`` replaces the agent's selection (learning from a recorded run). When
        the episode is over (``Decision.episode_over``) the node sends nothing and calls
        ``finish_episode``.
        """
        x = np.asarray(joint_state, dtype=np.float64).ravel()
        if x.size != self.state_size or not np.all(np.isfinite(x)):
            raise ValueError(f"joint state must be {self.state_size} finite numbers, got "
                             f"{x.tolist()}")
        if self.steps and stamp <= self.steps[-1].stamp:
            raise ValueError(f"observation stamp {stamp:.6f} is not after the previous one "
                             f"({self.steps[-1].stamp:.6f})")
        interrupted = None
        if self.steps and stamp - self.steps[-1].stamp > self.config.gap_tolerance * self.config.h:
            interrupted = tuple(self.interrupt())
        goal = False  # end_on_goal: the absorbing protocol (two_link_arm.GOAL_PROTOCOLS)
        if self.steps:
            r, goal = self.goal_step(x, self.config.end_on_goal)
            self.steps[-1].reward = float(r)
            self.episode_return += float(r)
            self.episode_goal_steps += r > 0
        state = self.augment.state(x) if self.augment is not None else x
        if self.agent.method.hybrid and self.source.estimate_ready():
            # the hybrid's scores predict each grid action's effective action at the delay
            # now estimated (before an estimate: the configured fixed delay)
            self.agent.q.delay_steps = self.delay_estimate / self.config.h
        self.goal_reached = bool(goal)
        over = bool(self.k >= self.config.episode_steps or goal)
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
        self.steps.append(Step(self.k, float(stamp), state, int(action_index), torque, explored,
                               stamp_ns=to_ns(stamp) if stamp_ns is None else int(stamp_ns)))
        if self.augment is not None:
            self.augment.push(torque)
        self.k += 1
        return Decision(float(stamp), int(action_index), torque, over, self.episode_return,
                        interrupted)

    def limit_last_action(self, torque: np.ndarray) -> None:
        """The last observation's command was limited (a torque slew limit): the torque sent,
        not the one selected, is what acts (the effective action, the augmented state)."""
        step = self.steps[-1]
        step.action = np.asarray(torque, dtype=np.float64).copy()
        if self.augment is not None and self.augment.m:
            self.augment._past[-1] = step.action.copy()

    def command_sent(self, stamp: float, receipt: float, sent: float) -> None:
        """The command of observation ``stamp`` left the learner at ``sent`` (learner clock):
        its ``DelaySource`` makes its effect instant known (now, or by an echo later)."""
        self.source.command_sent(stamp, receipt, sent)

    def await_effect(self, stamp: float, sent: float) -> None:
        """The command's effect instant comes later (an echo, an identification)."""
        self._sent[to_ns(stamp)] = sent

    def place(self, stamp: float, measured: float) -> None:
        """Put the command stamped ``stamp`` on the timeline (``effective_action``)."""
        self.timeline.record(self._effect_time(stamp, measured), self.command_of(stamp),
                             to_ns(stamp))

    @staticmethod
    def stamp_key(stamp: float) -> int:
        return to_ns(stamp)

    def echo(self, command_stamp: float, effect_time: float) -> bool:
        """The plant applied the command stamped ``command_stamp`` at ``effect_time``.

        Returns False (and ignores it) for an echo of a command this episode did not send.
        """
        if not self.source.accepts_echoes():
            return False
        return self._effect_known(command_stamp, effect_time)

    def _effect_known(self, command_stamp: float, effect_time: float | None,
                      sample_unsent: bool = False) -> bool:
        """Record a command's effect instant (None: unknown, placed at the running estimate).
        ``sample_unsent``: a delay identified for a command of an earlier episode still counts
        as a delay sample (an echo of one does not: learn-from-bag rebuilds the echo path)."""
        key = to_ns(command_stamp)
        if key not in self._sent and not (sample_unsent and effect_time is not None):
            self.unmatched_echoes += 1
            return False
        if effect_time is not None:
            self.delay.add(max(0.0, effect_time - command_stamp))
        if key not in self._sent:
            return False
        if effect_time is None:
            if not self.delay.ready:
                return False  # nothing to place it by yet: given up after echo_timeout
            effect_time = command_stamp + self.delay.estimate
        del self._sent[key]
        if not self.config.train:  # no updates: the step may be gone already (``process``)
            return True
        self.place(command_stamp, effect_time)
        return True

    def measurement(self, stamp: float, joint_state, velocity=None,
                    effort=None) -> list[Identification]:
        """A joint state at any rate (``identify``): positions (and a *measured* velocity and
        effort, where the hardware reports them: not a velocity estimated from the positions)
        to the identifier; the commands it resolved are placed as echoes would place them, and
        returned."""
        if self.identifier is None:
            return []
        self.identifier.add_state(stamp, float(joint_state[0]), float(joint_state[1]),
                                  velocity, effort)
        results = self.identifier.poll()
        for res in results:
            self._effect_known(res.stamp, res.effect_time, sample_unsent=True)
        return results

    def _effect_time(self, stamp: float, measured: float) -> float:
        """Where the timeline places a command: its own effect time, or stamp + median delay."""
        return placement(self.config.effective_action, stamp, measured, self.delay.estimate)

    def command_of(self, stamp: float) -> np.ndarray:
        """The torque sent for the observation stamped ``stamp`` (a queued step's)."""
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
                             next_exploratory=s1.explored, selected=(s0.action, s1.action))
            self.steps.popleft()
            self.update_count += 1
            self.last_updates.append(s0)
            done.append(s0)
        if self.steps:
            self.timeline.prune(self.steps[0].stamp)
        return done

    def finish_episode(self, now: float, terminal: bool | None = None) -> list[Step]:
        """Flush the queue at the end of an episode, then reset traces and the timeline.

        The last steps' successors never act on the plant, so their effective action comes from
        the delay estimate (eq. 9 generalised) instead of echoes; a time limit bootstraps, a goal
        ``terminal`` does not. ``terminal`` None: the learner's own rule, i.e. terminal when the
        last observation ended the episode in the goal under ``end_on_goal`` (absorbing goal).
        """
        if terminal is None:
            terminal = self.goal_reached
        done = self.process(now)
        done += self._flush(terminal)
        self.episode += 1
        self.begin_episode()
        return done

    def interrupt(self) -> list[Step]:
        """End the episode at a gap in the input: the steps before it are updated as at a time
        limit (the last state only bootstraps), nothing spans it; the episode counter stays
        (``interrupted_episodes`` counts these). Returns the steps updated."""
        done = self._flush(terminal=False)
        self.interrupted_episodes += 1
        self.begin_episode()
        return done

    def _flush(self, terminal: bool) -> list[Step]:
        """Update every queued step that has a successor, echoes or not (episode end)."""
        done: list[Step] = []
        if self.config.train and len(self.steps) >= 2:
            self._sent.clear()
            tau = (self.delay_estimate / self.config.h if self.source.estimate_ready()
                   else 0.0)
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
                                 terminal=terminal and last, next_exploratory=s1.explored,
                                 selected=(s0.action, s1.action))
                self.steps.popleft()
                self.update_count += 1
                self.last_updates.append(s0)
                done.append(s0)
        return done
