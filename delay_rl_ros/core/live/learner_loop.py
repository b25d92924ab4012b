"""The learner's whole per-observation sequence, ROS-free: one loop for the node and the bags.

``learner_node`` feeds a ``LearnerLoop`` its messages (joint states, echoes), its timer ticks
and service results, and publishes what the loop puts in its ``Outbox``; ``learn-from-bag``
feeds a new loop the recorded journal (``core/live/journal.py``) and gets the same learner, bit for
bit, because it is the same code fed the same calls and clock readings.

One call, ``state``, is the observation→command path (docs/DESIGN.md §2):

1. the joint state is read in ``joint_names`` order and its stamp checked (``input_checks``;
   a restarted source resets the timing state);
2. the control sampler picks the states the learner acts on, one per control period h
   (``control_sampler``); a gap of whole periods interrupts the episode (no update across);
3. while a reset runs, or the arm is disarmed, states are only watched (limits), not learned;
4. ``identify``: every state goes to the delay identification;
5. on a control instant: ``LiveLearner.observe`` selects (ε-greedy at s_k, memoryless), the
   command is sent through ``send`` at once, then the clock is read for the send time, and
   the updates that became complete run after (``command_sent``, ``process``);
6. an observation that ends the episode sends nothing: the episode is flushed, zero torque is
   commanded and a reset requested.

Safety (docs/REAL_ARM.md): position limits and a speed limit are checked on every accepted
state; a violation commands zero torque and disarms the loop until ``arm(True)``. Zero torque
is also commanded at each episode's end, when the watchdog finds no state for
``state_timeout``, and on disarm or e-stop; the node adds shutdown and errors.

A few calls take a clock reading (``LoopIO``); the journal records each reading, and a replay
hands the recorded ones back (``recorded=``) instead of reading clocks (``core.live.replay``;
the loop's settings, outbox and clocks are ``core.live.loop_io``).

Long because it is one class on purpose: the sequence above, the safety checks, the watchdog,
the resets and the arming all read and change the same loop state (sampler, filter, journal,
outbox), and each step is a short method of it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from delay_rl_ros.core.live import journal
from delay_rl_ros.core.live.control_sampler import ControlSampler
from delay_rl_ros.core.live.input_checks import (
    RESTART,
    InputError,
    JointStateReader,
    StampGate,
    check_echo,
)
from delay_rl_ros.core.live.joint_state_filter import JointStateFilter
from delay_rl_ros.core.live.live_learner import LiveLearner, Step
from delay_rl_ros.core.live.loop_io import (  # noqa: F401 (their import path here too)
    NS,
    ZERO_TORQUE_FRAME,
    LoopConfig,
    LoopIO,
    Outbox,
    ns_to_seconds,
)


class LearnerLoop:
    """learner_node's logic as plain Python: calls in, outbox and journal out."""

    def __init__(self, learner: LiveLearner, config: LoopConfig | None = None,
                 io: LoopIO | None = None) -> None:
        self.learner = learner
        self.config = config or LoopConfig()
        self.io = io  # None: a replay (every clock reading comes with the call)
        h = learner.config.h
        cfg = self.config
        self.reader = JointStateReader(cfg.joint_names, estimate_velocity=cfg.estimate_velocity)
        # ros2_control's joint states as the learner uses them (wrapped, velocities filled in)
        self.filter = (JointStateFilter(cfg.continuous)
                       if cfg.estimate_velocity or any(cfg.continuous) else None)
        self.stamps = StampGate(h, learner.config.gap_tolerance, self.config.stamp_tolerance)
        self.sampler = ControlSampler(round(h * NS))
        self.out = Outbox()
        self.journal = journal.JournalWriter(enabled=io is not None)
        self.received = self.observations = 0
        self.reset_timeouts = self.clock_resets = self.limit_trips = 0
        self.waiting_reset = False
        self.armed = True
        self.disarm_reason = ""
        self._reset_deadline = math.inf
        self._clock_seen_ns = 0      # node clock after the last command sent
        self.last_state_wall: float | None = None
        self._silence_handled = False
        self.compute_times: list[float] = []
        self._last_torque = np.zeros(len(cfg.joint_names))  # what acts now (slew limit)

    # ------------------------------------------------------------------ clocks
    def _check_now_ns(self, stamp_ns: int) -> int:
        """The node clock for the stamp checks: the reading after the last command, read
        afresh only when ``stamp_ns`` looks ahead of it (no extra read on the command path)."""
        tol = round(self.config.stamp_tolerance * NS)
        if stamp_ns > self._clock_seen_ns + tol or self._clock_seen_ns <= 0:
            self._clock_seen_ns = self.io.node_clock_ns()
        return self._clock_seen_ns

    def _mark(self) -> None:
        self.journal.mark(self.learner.agent.updates, self.learner.episode)

    def counters(self) -> dict:
        """What the loop and its learner counted, for ``/diagnostics`` (names are the keys)."""
        learner = self.learner
        ct = np.array(self.compute_times) * 1e6 if self.compute_times else np.zeros(1)
        ident = learner.identifier
        return {
            "received": self.received, "observations": self.observations,
            "missed_observations": self.stamps.missed,
            "control_steps": self.sampler.control_steps,
            "missed_control_steps": self.sampler.missed_steps, "state_gaps": self.sampler.gaps,
            "updates": learner.agent.updates,  # continues from a checkpoint
            "episodes": learner.episode, "interrupted_episodes": learner.interrupted_episodes,
            "reset_timeouts": self.reset_timeouts, "clock_resets": self.clock_resets,
            "stamp_restarts": self.stamps.restarts, "unmatched_echoes": learner.unmatched_echoes,
            "lost_commands": learner.lost_commands, "queue_depth": learner.queue_depth,
            "control_delay_s": learner.delay_estimate,
            "tau_estimate": learner.delay_estimate / learner.config.h,
            "armed": self.armed, "limit_trips": self.limit_trips,
            **({"identified": ident.identified, "identify_rejected": ident.rejected,
                "identify_no_torque_change": ident.unchanged} if ident is not None else {}),
            "compute_time_us_p50": float(np.median(ct)),
            "compute_time_us_p99": float(np.percentile(ct, 99)),
            "alpha": learner.agent.alpha, "epsilon": learner.agent.epsilon,
            "train": learner.config.train,
        }

    # ------------------------------------------------------------------ joint states
    def state(self, stamp_ns: int, names: Sequence[str], position: Sequence[float],
              velocity: Sequence[float], effort: Sequence[float] = (),
              recorded: Sequence[int] | None = None) -> None:
        """One joint-state message (``recorded``: a journal STATE entry's fields a..e)."""
        t0 = self.io.perf() if recorded is None else 0.0
        self._mark()
        self.received += 1
        if recorded is None:
            now_ns = self._check_now_ns(stamp_ns)
            if self.waiting_reset and self.io.wall() > self._reset_deadline:
                self.reset_result(journal.RESET_GIVEN_UP)
        else:
            now_ns = int(recorded[1])
        # the entry goes first: what the state causes (a disarm) is journaled after it
        at = self.journal.add(journal.STATE, int(stamp_ns), now_ns, journal.NO_ACTION)
        self._state(stamp_ns, names, position, velocity, effort, now_ns, at, recorded, t0)

    def _state(self, stamp_ns, names, position, velocity, effort, now_ns, at, recorded,
               t0) -> None:
        """The steps 1-6 of the module docstring for one journaled state."""
        learner = self.learner
        stamp = ns_to_seconds(stamp_ns)
        accepted = self._accepted(stamp_ns, stamp, names, position, velocity, now_ns, recorded)
        if accepted is None:
            return
        x, raw, sample = accepted
        self._check_limits(x)
        if sample.missed_steps:
            self.out.warnings.append(f"no joint state for {sample.missed_steps} control "
                                     f"step(s) before t={stamp:.6f}: no update across the gap")
            if learner.steps:
                self._updated(learner.interrupt())
        if self.waiting_reset or not self.armed:
            return
        # identify: every state, whatever the rate, goes to the identifier — after the
        # command at a control instant (its fit of a torque step costs milliseconds)
        measured = (raw, effort) if learner.identifier is not None else None
        if not sample.control:
            if measured is not None:
                self._identify(stamp, *measured)
            return
        self._control_instant(stamp_ns, stamp, x, measured, at, recorded, t0)

    def _accepted(self, stamp_ns, stamp, names, position, velocity, now_ns, recorded):
        """The state read, its stamp checked and sampled, filtered: ``(x, raw, sample)``
        (``raw``: the positions as the hardware reports them, for the identifier), or None
        when it is dropped (the reason in ``out.drops``)."""
        out = self.out
        try:
            x = self.reader.read(names, position, velocity)
            verdict = self.stamps.check(stamp, ns_to_seconds(now_ns) if now_ns else None)
        except InputError as exc:
            out.drops.append(str(exc))
            return None
        if verdict == RESTART:
            self._restart_timing(f"joint_states stamps went back to {stamp:.3f}")
        sample = self.sampler.offer(stamp_ns)
        if sample.stale:
            out.drops.append("observation stamp not after the previous one")
            return None
        if recorded is None:
            self.last_state_wall = self.io.wall()
        raw = x
        if self.filter is not None:
            missing = not all(math.isfinite(v) for v in x[len(x) // 2:])
            x = self.filter.state(stamp, x)
            if missing and not self.filter.ready:
                out.drops.append("joint_states velocity not yet estimable (a first position)")
                self.sampler.unserved()  # the next state serves this control instant
                return None
        return x, raw, sample

    def _control_instant(self, stamp_ns, stamp, x, measured, at, recorded, t0) -> None:
        """Steps 5-6: select, send (or end the episode), then identify and update."""
        learner, out = self.learner, self.out
        override = int(recorded[2]) if recorded is not None and recorded[2] >= 0 else None
        try:
            decision = learner.observe(stamp, x, action_index=override, stamp_ns=stamp_ns)
        except ValueError as exc:  # the reason without its values: one counter key
            out.drops.append("joint_states refused by the learner")
            out.warnings.append(f"joint_states refused: {exc}")
            return
        if decision.interrupted is not None:
            self._updated(decision.interrupted)
            out.warnings.append(
                f"no joint_states for more than gap_tolerance ({learner.config.gap_tolerance:g}"
                f" periods) before {stamp:.3f}: episode interrupted, no update across the gap "
                f"({learner.interrupted_episodes} so far)")
        if decision.episode_over:  # s_T only bootstraps the last update: nothing is sent
            if measured is not None:
                self._identify(stamp, *measured)
            end_ns = self.io.node_clock_ns() if recorded is None else int(recorded[3])
            self.journal.fill(at, journal.EPISODE_END, end_ns)
            self._end_episode(ns_to_seconds(end_ns))
            return
        sent_ns, compute_ns = self._send(stamp_ns, decision, recorded, t0)
        self.journal.fill(at, decision.action_index, sent_ns, compute_ns)
        sent = ns_to_seconds(sent_ns)
        learner.command_sent(stamp, sent - compute_ns * 1e-9, sent)
        self.observations += 1
        if measured is not None:
            self._identify(stamp, *measured)
        self._updated(learner.process(sent))

    def _send(self, stamp_ns, decision, recorded, t0) -> tuple[int, int]:
        """Send the decision's command (slew-limited); returns the send time and compute time
        (ns), read from the clocks or, in a replay, from the record."""
        limited = self._slew_limited(decision.torque)
        if recorded is not None:
            return int(recorded[3]), int(recorded[4])
        if limited is None:
            self.io.send(stamp_ns, decision.action_index)
        else:
            self.io.send(stamp_ns, decision.action_index, limited)
        compute_ns = round((self.io.perf() - t0) * NS)
        sent_ns = self._clock_seen_ns = self.io.node_clock_ns()
        self.compute_times.append(compute_ns * 1e-9)
        if len(self.compute_times) > 1000:
            del self.compute_times[:500]
        return sent_ns, compute_ns

    def _slew_limited(self, torque: np.ndarray) -> np.ndarray | None:
        """``torque`` within ``max_torque_step`` of the last command (None: unchanged)."""
        step = self.config.max_torque_step
        if step > 0:
            limited = np.clip(torque, self._last_torque - step, self._last_torque + step)
            if not np.array_equal(limited, torque):
                self.learner.limit_last_action(limited)
                self._last_torque = limited
                return limited
        self._last_torque = torque
        return None

    def _identify(self, stamp: float, x, effort) -> None:
        """A state to the delay identification: positions as reported, the velocity only where
        the hardware measured it (not estimated), the effort where it is reported."""
        velocity = x[len(x) // 2:] if all(math.isfinite(v) for v in x[len(x) // 2:]) else None
        for res in self.learner.measurement(stamp, x, velocity, self.reader.pick(effort)):
            if res.effect_time is not None:
                self.out.identified.append((round(res.stamp * NS), round(res.effect_time * NS)))

    def _check_limits(self, x) -> None:
        """Position and speed limits on every accepted state: a violation disarms."""
        cfg = self.config
        if not self.armed or not (cfg.position_limits or cfg.max_speed):
            return
        n = len(cfg.joint_names)
        lim = cfg.position_limits
        for j in range(n):
            if lim and not lim[2 * j] <= x[j] <= lim[2 * j + 1]:
                self.limit_trips += 1
                return self._disarm("position_limit", f"joint {cfg.joint_names[j]} at "
                                    f"{x[j]:.3f} rad, outside [{lim[2 * j]:g}, "
                                    f"{lim[2 * j + 1]:g}]")
            if cfg.max_speed and abs(x[n + j]) > cfg.max_speed:
                self.limit_trips += 1
                return self._disarm("speed_limit", f"joint {cfg.joint_names[j]} at "
                                    f"{x[n + j]:.3f} rad/s, beyond max_speed {cfg.max_speed:g}")
        return None

    # ------------------------------------------------------------------ echoes
    def echo(self, command_stamp_ns: int, effect_ns: int,
             recorded: Sequence[int] | None = None) -> None:
        """An actuation echo: the command stamped ``command_stamp_ns`` acted at ``effect_ns``."""
        self._mark()
        now_ns = self._check_now_ns(effect_ns) if recorded is None else int(recorded[2])
        self.journal.add(journal.ECHO, int(command_stamp_ns), int(effect_ns), now_ns)
        ref, effect = ns_to_seconds(command_stamp_ns), ns_to_seconds(effect_ns)
        try:
            check_echo(ref, effect, ns_to_seconds(now_ns) if now_ns else None,
                       self.config.stamp_tolerance)
        except InputError as exc:
            self.out.drops.append(str(exc))
            return
        self.learner.echo(ref, effect)

    # ------------------------------------------------------------------ episodes and resets
    def _updated(self, steps: list[Step]) -> None:
        for s in steps:
            if s.effective is not None:
                self.out.effective.append((s.stamp_ns, s.effective))
        est = self.learner.delay_estimate
        if np.isfinite(est):
            self.out.delay = float(est)

    def _end_episode(self, now: float) -> None:
        learner, out = self.learner, self.out
        ret, goal = learner.episode_return, learner.episode_goal_steps
        self._updated(learner.finish_episode(now))
        out.episodes.append((learner.episode, float(ret), int(goal)))
        out.zero_torque = True  # the arm rests while the reset runs (or the next episode waits)
        self._last_torque = np.zeros_like(self._last_torque)
        if learner.identifier is not None:
            learner.identifier.reset()  # the reset zeroes the torque: a fresh history
        if self.filter is not None and self.config.reset:
            self.filter.reset()  # the plant jumps to a new start state
        if self.config.reset:
            self.waiting_reset, out.reset = True, True
            if self.io is not None:
                self._reset_deadline = self.io.wall() + self.config.reset_timeout

    def reset_result(self, outcome: int) -> None:
        """The reset call ended (``journal.RESET_*``); the next state may begin the episode."""
        self._mark()
        if not self.waiting_reset:
            return  # answered after it was given up
        self.journal.add(journal.RESET, outcome)
        self.waiting_reset, self._reset_deadline = False, math.inf
        if outcome == journal.RESET_GIVEN_UP:
            self.reset_timeouts += 1
            self.out.warnings.append(f"reset call got no answer within reset_timeout "
                                     f"({self.config.reset_timeout:g} s): new episode without "
                                     f"reset ({self.reset_timeouts} so far)")
        elif outcome == journal.RESET_UNAVAILABLE:
            self.out.drops.append("reset service not available; continuing without reset")
        elif outcome == journal.RESET_FAILED:
            self.out.drops.append("reset failed")

    # ------------------------------------------------------------------ time and safety
    def tick(self) -> None:
        """The watchdog (wall clock, live only): a silence ends the episode and zeroes the
        torque; a reset that outlived ``reset_timeout`` is given up."""
        wall = self.io.wall()
        silent = math.nan if self.last_state_wall is None else wall - self.last_state_wall
        if silent > self.config.state_timeout:
            if not self._silence_handled:
                self._silence_handled = True
                self._mark()
                self.journal.add(journal.SILENCE)
                self.silence()
                self.out.errors.append(
                    f"no joint_states for {silent:.1f} s (state_timeout "
                    f"{self.config.state_timeout:g} s): zero torque"
                    + ("" if self.config.rearm_after_silence else ", disarmed until ~/arm"))
        else:
            self._silence_handled = False
        if self.waiting_reset and wall > self._reset_deadline:
            self.reset_result(journal.RESET_GIVEN_UP)

    def silence(self) -> None:
        """No state for ``state_timeout``: end the episode now, not when states come back;
        zero torque, and (unless ``rearm_after_silence``) disarmed until re-armed."""
        if self.learner.steps:
            self._updated(self.learner.interrupt())
        self.out.zero_torque = True
        self._last_torque = np.zeros_like(self._last_torque)
        if not self.config.rearm_after_silence and self.armed:
            self.armed = False
            self.disarm_reason = f"silence: no joint_states for {self.config.state_timeout:g} s"

    def clock_jumped(self, delta_ns: int) -> None:
        """The node clock jumped back (a restarted simulator's /clock): a new time line."""
        self._mark()
        self.journal.add(journal.CLOCK_JUMP, int(delta_ns))
        self.clock_resets += 1
        self.stamps.reset()
        self._clock_seen_ns = 0
        self._restart_timing(f"the node clock jumped back {-delta_ns * 1e-9:.3f} s")

    def _restart_timing(self, why: str) -> None:
        if self.learner.steps:
            self._updated(self.learner.interrupt())
        self.sampler.reset()
        self.out.warnings.append(f"{why}: timing state reset, episode interrupted "
                                 f"({self.learner.interrupted_episodes} so far)")

    def set_parameters(self, changes: dict) -> None:
        """Run-time α, ε, train (checked by the node): from the next step on; journaled."""
        self._mark()
        for name, value in changes.items():
            self.journal.add(journal.PARAMETER, journal.PARAMETER_CODES[name],
                             journal.float_bits(float(value)))
        self.learner.apply_live_parameters(changes)

    def arm(self, armed: bool, reason: str = "service") -> None:
        """Arm (commands flow again from the next control instant, a new episode) or disarm
        (zero torque now; states are only watched) — the ``~/arm`` service and the e-stop."""
        if armed == self.armed:
            return
        if not armed:
            return self._disarm(reason, "disarmed by request")
        self._mark()
        self.journal.add(journal.ARM, 1, journal.DISARM_REASONS.index("service"))
        self.armed, self.disarm_reason = True, ""
        self.out.infos.append("armed: learning and commanding again")
        return None

    def _disarm(self, reason: str, detail: str) -> None:
        self._mark()
        self.journal.add(journal.ARM, 0, journal.DISARM_REASONS.index(reason))
        self.armed, self.disarm_reason = False, f"{reason}: {detail}"
        if self.learner.steps:
            self._updated(self.learner.interrupt())
        self.out.zero_torque = True
        self._last_torque = np.zeros_like(self._last_torque)
        self.out.errors.append(f"disarmed ({reason}): {detail}; zero torque until re-armed")
