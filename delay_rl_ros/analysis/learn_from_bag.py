"""Learning from a recorded run: rebuild the live learner's steps from a bag, same updates.

ROS-free. The experience is fed to the SAME ``live_learner.LiveLearner``
(and so the same ``TDAgent.learn``) the ``learner_node`` runs, call for call as the node makes
them (:func:`feed`):

* every ``joint_states`` message with a recorded command of the same stamp (the learner's
  ``command``, on ``/command_undelayed`` in the stack's graph), in stamp order:
  ``observe(stamp, x, action_index=<grid index of the recorded torque>)``, ``command_sent(stamp,
  receipt, sent)``, ``process(sent)``;
* an episode's final observation s_T, for which the node sends nothing: ``observe(stamp, x)``
  and ``finish_episode(receipt)``. It is the last state received before the recorded
  ``learner/episode_return`` (the node publishes it right after), or, in a bag without returns,
  where the learner's own rule (``episode_duration``, ``end_on_goal``) ends the episode. (A bag
  of a node that also commanded s_T is fed as that node did: ``command_sent`` then
  ``finish_episode(sent)``.) Other states without a command are the ones the learner ignored
  (waiting for a reset, invalid) or never got, and are skipped;
* every actuation echo: ``echo(time_ref, header.stamp)``.

Event order. The node handles echoes and states in the order its executor takes them; the bag
cannot say exactly. ``stamp`` (default) merges them on plant times (an echo at
``max(e, t_cmd)``, a state first on a tie); ``log`` on the recorder's receive times; both keep an
echo after its command's state. Mid-episode the order changes no update (a step waits until
every command stamped before ``t_{k+2}`` has its effect time). It does matter for an episode's
last observation (an echo handled after it is ignored; the queue is flushed with the estimated
delay) and for the last observation of the bag (how many steps are still pending). There, when
echoes lie within ``AMBIGUITY_S`` of that observation and the bag holds the effective actions
the live learner published (``learner/effective_action``), each placement is tried on a scratch
copy of the learner and the one that reproduces what the live learner published is fed.

Times the bag does not hold exactly: the learner's receipt and send instants are taken as the
recorder's receive times of the state and of the command (with ``delay_source`` echo they only
feed the ``echo_timeout`` bookkeeping; with ``estimate`` they are the estimate, so learning is
then approximate). A bag without echoes (``delay_source`` echo) is learned with
``delay_source`` fixed at the median of the recorded ``learner/control_delay``. The pending
queue at the end of the bag stays pending, as in the live learner at shutdown, so the
checkpoint equals the live learner's. Recorded episode ends are followed also when data is
missing (a recorder that started late), so every later episode lines up.

The learner parameters are the ``learner_node``'s (``core.live.learner_parameters``; a
``--params-file`` of the node is read as such), and the node's own ``build_learner`` builds it.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from delay_rl_ros.analysis import RunStreams, RunTopics, read_run
from delay_rl_ros.analysis.cdr import CdrError, decode_int64_array
from delay_rl_ros.analysis.experience import (
    build_experience,
)
from delay_rl_ros.analysis.feeding import feed
from delay_rl_ros.analysis.run import require_messages
from delay_rl_ros.bag import open_bag
from delay_rl_ros.core.live import journal
from delay_rl_ros.core.live.checkpoint import checkpoint_state, resume_learner, save_checkpoint
from delay_rl_ros.core.live.learner_loop import LearnerLoop
from delay_rl_ros.core.live.learner_parameters import (
    build_learner,
    build_loop,
)
from delay_rl_ros.core.live.live_learner import LiveLearner
from delay_rl_ros.core.live.replay import replay


@dataclass
class LearnReport:
    """What learning from a bag did (printed by the CLI, JSON with ``--json``)."""

    bag: str = ""
    #: "journal": the recorded learner/journal replayed through the learner loop (exact);
    #: "re-derived": no journal in the bag, the live timing decisions re-derived from it
    replay: str = "re-derived"
    journal_calls: int = 0
    journal_missing_states: int = 0
    algorithm: str = ""
    delay_source: str = ""
    fixed_delay_steps: float | None = None
    event_order: str = "stamp"
    steps: int = 0
    updates: int = 0
    updates_total: int = 0
    episodes: int = 0
    episodes_recorded: int | None = None
    episode_end_mismatches: int = 0
    echoes: int = 0
    echoes_used: int = 0
    lost_commands: int = 0
    pending_steps: int = 0
    joint_states: int = 0
    joint_states_without_command: int = 0
    finals_without_command: int = 0
    commands: int = 0
    commands_without_state: int = 0
    duplicate_stamps: int = 0
    invalid_states: int = 0
    orders_settled: int = 0
    orders_unsettled: int = 0
    effective_compared: int = 0
    effective_matched: int = 0
    effective_max_abs_diff: float | None = None
    delay_compared: int = 0
    delay_max_abs_diff: float | None = None
    read_seconds: float = 0.0
    learn_seconds: float = 0.0
    steps_per_second: float = 0.0
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)

    def lines(self) -> list[str]:
        """Human-readable summary."""
        how = ("the recorded learner journal, replayed call for call (exact)"
               if self.replay == "journal" else
               "re-derived from the recorder's receive times (no learner/journal in the bag: "
               "approximate where timing decided)")
        out = [f"bag: {self.bag}", f"replay: {how}"
               + (f"; {self.journal_calls} calls, {self.journal_missing_states} states "
                  "missing" if self.replay == "journal" else ""),
               f"learner: {self.algorithm}, delay source {self.delay_source}"
               + (f" (τ = {self.fixed_delay_steps:.4f} steps)"
                  if self.fixed_delay_steps is not None else "")
               + f", event order {self.event_order}",
               f"steps fed: {self.steps} ({self.joint_states} joint states, {self.commands} "
               f"commands; {self.finals_without_command} final states without command fed, "
               f"{self.joint_states_without_command} other states without command skipped, "
               f"{self.commands_without_state} commands without state)",
               f"echoes: {self.echoes} ({self.echoes_used} used), lost commands "
               f"{self.lost_commands}; ambiguous echo orders settled by the recorded "
               f"effective actions: {self.orders_settled} (unsettled {self.orders_unsettled})",
               f"updates: {self.updates} (agent total {self.updates_total}), episodes "
               f"{self.episodes}"
               + (f" (recorded {self.episodes_recorded}, {self.episode_end_mismatches} "
                  "ends moved to the recorded ones)" if self.episodes_recorded is not None
                  else "")
               + f", pending at the end {self.pending_steps}"]
        if self.effective_compared:
            out.append(f"effective actions equal to the live learner's: {self.effective_matched}"
                       f"/{self.effective_compared} (max |diff| "
                       f"{self.effective_max_abs_diff:.3g} Nm)")
        if self.delay_compared:
            out.append(f"control-delay estimates vs the live learner's: {self.delay_compared} "
                       f"compared, max |diff| {self.delay_max_abs_diff * 1e3:.4f} ms")
        out.append(f"time: read {self.read_seconds:.2f} s, learn {self.learn_seconds:.2f} s "
                   f"({self.steps_per_second:,.0f} steps/s)")
        return out


def _compare_outputs(run: RunStreams, outputs: dict, report: LearnReport) -> None:
    """How the rebuilt learner's outputs compare with what the live learner published."""
    eff = outputs["effective"]
    if len(run.eff_stamp) and eff:
        keys = np.round(run.eff_stamp / 1000.0).astype(np.int64).tolist()
        diffs = []
        for k, v in zip(keys, run.eff_value, strict=True):
            mine = eff.get(k)
            if mine is not None:
                diffs.append(float(np.max(np.abs(mine - v))))
        if diffs:
            d = np.array(diffs)
            report.effective_compared = len(d)
            report.effective_matched = int((d <= 1e-9).sum())
            report.effective_max_abs_diff = float(d.max())
    mine = outputs["delays"]
    fed_log = np.array(outputs["fed_log"], np.int64)
    in_order = [mine[s] for s in outputs["fed_stamp"] if s in mine]
    if len(run.delay_value) and len(in_order) == len(run.delay_value):
        # one estimate per handled state, as the node publishes them: pair them in order (log
        # times under sim time have the /clock's resolution and tie across states)
        diffs = np.abs(np.array(in_order) - run.delay_value)
        report.delay_compared = len(diffs)
        report.delay_max_abs_diff = float(diffs.max())
    elif len(run.delay_value) and mine and fed_log.size:
        # the node publishes the estimate right after handling a state: pair each recorded
        # estimate with the last state the rebuilt learner used that was received before it
        order = np.argsort(fed_log, kind="stable")
        fed_stamp = np.array(outputs["fed_stamp"], np.int64)[order]
        last = np.searchsorted(fed_log[order], run.delay_log, side="right") - 1
        diffs = [abs(mine[s] - v) for s, v, ok in zip(
            fed_stamp[np.maximum(last, 0)].tolist(), run.delay_value.tolist(),
            (last >= 0).tolist(), strict=True) if ok and s in mine]
        if diffs:
            report.delay_compared = len(diffs)
            report.delay_max_abs_diff = float(max(diffs))


def _fixed_delay_without_echoes(run: RunStreams, params: dict[str, Any],
                                report: LearnReport) -> None:
    """delay_source echo on a bag without echoes: a fixed τ from the recorded delay estimates
    (``params`` changed, a warning in ``report``), or a ValueError if there are none."""
    if params["delay_source"] == "echo" and not run.has_echoes:
        if not len(run.delay_value):
            raise ValueError(f"the bag has no echoes on {run.topics.echo} and no "
                             f"{run.topics.control_delay} to take a fixed delay from: set "
                             "delay_source to fixed (with fixed_delay_steps) or estimate")
        tau = float(np.median(run.delay_value)) / params["control_period"]
        params["delay_source"] = "fixed"
        params["fixed_delay_steps"] = tau
        report.warnings.append(f"no echoes on {run.topics.echo}: fixed delay τ = {tau:.4f} "
                               f"steps (median of {run.topics.control_delay})")


def _fill_report(report: LearnReport, run: RunStreams, learner: LiveLearner, exp,
                 counters: dict, updates0: int, episodes0: int, dt: float) -> None:
    """What the feed did, in ``report``: steps, updates, episodes, echoes, orders, timing and
    the warnings about data the bag lacks."""
    report.algorithm = learner.agent.method.name
    report.delay_source = learner.config.delay_source
    if learner.config.delay_source == "fixed":
        report.fixed_delay_steps = learner.config.fixed_delay_steps
    report.steps = int(exp.step_has_command.sum()) + counters["finals_without_command"]
    report.finals_without_command = counters["finals_without_command"]
    report.joint_states_without_command = counters["skipped"]
    report.updates = learner.agent.updates - updates0
    report.updates_total = learner.agent.updates
    report.episodes = learner.episode - episodes0
    if exp.episodes_recorded:
        report.episodes_recorded = len(run.return_log)
    report.episode_end_mismatches = counters["episode_end_mismatches"]
    report.echoes = len(exp.echo_ref)
    report.echoes_used = counters["echoes_used"]
    report.lost_commands = learner.lost_commands
    report.orders_settled = counters["orders_settled"]
    report.orders_unsettled = counters["orders_unsettled"]
    report.pending_steps = len(learner.steps)
    for name in ("joint_states", "commands", "commands_without_state", "duplicate_stamps",
                 "invalid_states"):
        setattr(report, name, getattr(exp, name))
    report.learn_seconds = dt
    report.steps_per_second = report.steps / dt if dt > 0 else 0.0
    if exp.commands_without_state:
        report.warnings.append(f"{exp.commands_without_state} commands have no recorded joint "
                               "state: the live learner saw observations this bag lacks, so "
                               "the result cannot equal its learning exactly")
    if counters["episode_end_mismatches"]:
        report.warnings.append(f"{counters['episode_end_mismatches']} episode ends differ "
                               "from the learner's own count (data missing at the start?); "
                               "followed the recorded ends")


def learn_from_run(run: RunStreams, params: dict[str, Any], *, resume: str | Path | None = None,
                   order: str = "stamp", align_episodes: bool = True,
                   trust_pickle: bool | None = None) -> tuple[LiveLearner, LearnReport]:
    """Learn from the streams of a run; returns the learner and a report."""
    params = dict(params)
    report = LearnReport(event_order=order)
    if not params["train"]:
        raise ValueError("learner parameter 'train' is false: there is nothing to learn")
    journal_msgs = run.extra.get(run.topics.journal) or []
    if journal_msgs:  # the live learner's own record of its calls: replayed as it is
        loop = build_loop(params, None)  # the node's construction
        if resume is not None:
            resume_learner(loop.learner, resume)
        return _learn_from_journal(run, loop, journal_msgs, report)
    report.warnings.append(f"no {run.topics.journal} in the bag (an older or foreign bag): "
                           "the live learner's timing decisions are re-derived from the "
                           "recorder's receive times, so the result may differ from it")
    _fixed_delay_without_echoes(run, params, report)
    learner = build_learner(params)
    if resume is not None:
        resume_learner(learner, resume, trust_pickle)
    updates0 = learner.agent.updates
    episodes0 = learner.episode
    exp = build_experience(run, learner.grid, order, align_episodes)
    t0 = time.perf_counter()
    counters, outputs = feed(learner, exp)
    dt = time.perf_counter() - t0
    _fill_report(report, run, learner, exp, counters, updates0, episodes0, dt)
    _compare_outputs(run, outputs, report)
    return learner, report


def _state_lookup(run: RunStreams):
    """Recorded joint state by stamp (the first message per stamp), as the loop reads it."""
    names = list(run.joint_names)
    rows: dict[int, int] = {}
    for i, stamp in enumerate(run.js_stamp.tolist()):
        rows.setdefault(stamp, i)
    x, effort = run.js_x, run.js_effort

    def state_of(stamp_ns: int):
        i = rows.get(stamp_ns)
        if i is None:
            return None
        row = x[i].tolist()
        return names, row[:len(names)], row[len(names):], effort[i].tolist()
    return state_of


def _learn_from_journal(run: RunStreams, loop: LearnerLoop, messages: list,
                        report: LearnReport) -> tuple[LiveLearner, LearnReport]:
    """Replay the recorded journal through the learner loop (exact by construction)."""
    learner = loop.learner
    datas = []
    for m in messages:
        try:
            datas.append(decode_int64_array(m.data))
        except CdrError:
            datas.append(np.zeros(0, np.int64))  # counted as malformed by join_messages
    entries, gaps = journal.join_messages(datas)
    report.warnings.extend(gaps.warnings)
    updates0, episodes0 = learner.agent.updates, learner.episode
    t0 = time.perf_counter()
    res = replay(loop, entries, _state_lookup(run))
    dt = time.perf_counter() - t0
    report.replay = "journal"
    report.journal_calls = res.calls
    report.journal_missing_states = res.missing_states
    if res.missing_commanded:
        report.warnings.append(f"{res.missing_commanded} states the live learner answered are "
                               "missing from the bag: the result cannot equal its learning")
    report.algorithm = learner.agent.method.name
    report.delay_source = learner.config.delay_source
    if learner.config.delay_source == "fixed":
        report.fixed_delay_steps = learner.config.fixed_delay_steps
    report.steps = res.commands
    report.updates = learner.agent.updates - updates0
    report.updates_total = learner.agent.updates
    report.episodes = learner.episode - episodes0
    if run.topics.episode_return in run.present:
        report.episodes_recorded = len(run.return_log)
        report.episode_end_mismatches = abs(report.episodes_recorded - report.episodes)
    report.echoes = len(run.echo_ref)
    report.echoes_used = int(np.isin(run.echo_ref, entries[entries[:, 0] == journal.ECHO, 1])
                             .sum()) if len(run.echo_ref) else 0
    report.lost_commands = learner.lost_commands
    report.pending_steps = len(learner.steps)
    report.joint_states = len(run.js_stamp)
    report.commands = len(run.cmd_stamp)
    cmd = set(run.cmd_stamp.tolist())
    report.commands_without_state = len(cmd - set(run.js_stamp.tolist()))
    report.joint_states_without_command = report.joint_states - len(
        cmd & set(run.js_stamp.tolist()))
    report.learn_seconds = dt
    report.steps_per_second = report.steps / dt if dt > 0 else 0.0
    _compare_outputs(run, {"effective": {round(k / 1000): v for k, v in res.effective.items()},
                           "delays": {}, "fed_log": [], "fed_stamp": []}, report)
    if len(run.delay_value) and res.delays:
        n = min(len(res.delays), len(run.delay_value))
        diffs = np.abs(np.array(res.delays[:n]) - run.delay_value[:n])
        report.delay_compared = n
        report.delay_max_abs_diff = float(diffs.max())
    return learner, report


def learn_from_bag(bag: str | Path, params: dict[str, Any], out: str | Path | None = None, *,
                   resume: str | Path | None = None, topics: RunTopics | None = None,
                   order: str = "stamp", align_episodes: bool = True,
                   trust_pickle: bool | None = None) -> tuple[LiveLearner, LearnReport]:
    """Read ``bag`` (any bag ``open_bag`` reads), learn, write the checkpoint to ``out``."""
    t0 = time.perf_counter()
    with open_bag(bag) as reader:
        require_messages(reader)
        run = read_run(reader, topics, params["joint_names"],
                       keep=[(topics or RunTopics()).journal])
        bag_warnings = list(reader.warnings)
    read_s = time.perf_counter() - t0
    if run.topics.joint_states not in run.present:
        raise ValueError(f"{bag}: no {run.topics.joint_states} in the bag (see --joint-states-"
                         "topic)")
    if run.topics.command not in run.present:
        raise ValueError(f"{bag}: no {run.topics.command} in the bag: the learner's commands "
                         "are needed (see --command-topic)")
    learner, report = learn_from_run(run, params, resume=resume, order=order,
                                     align_episodes=align_episodes, trust_pickle=trust_pickle)
    report.bag = str(bag)
    report.read_seconds = read_s
    report.warnings[:0] = bag_warnings
    if report.steps == 0:
        raise ValueError(f"{bag}: no joint state has a command with the same stamp: nothing "
                         "to learn from")
    if out is not None:
        save_checkpoint(Path(out), checkpoint_state(learner) | {"learned_from": str(bag)})
    return learner, report
