"""Learning from a recorded run: rebuild the live learner's steps from a bag, same updates.

ROS-free. The experience is fed to the SAME :class:`~delay_rl_ros.core.live_learner.LiveLearner`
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

The learner parameters are the ``learner_node``'s (``core.learner_parameters``; a
``--params-file`` of the node is read as such), and the node's own ``build_learner`` builds it.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from delay_rl_ros.analysis import (
    NS,
    RunStreams,
    RunTopics,
    read_run,
    running_median,
    stamp_seconds,
)
from delay_rl_ros.bag import open_bag
from delay_rl_ros.core.checkpoint import load_checkpoint, save_checkpoint
from delay_rl_ros.core.envs.two_link_arm import arm_in_region
from delay_rl_ros.core.learner_parameters import (
    LEARNER_DEFAULTS,
    build_learner,
)
from delay_rl_ros.core.live_learner import LiveLearner

EVENT_ORDERS = ("stamp", "log")


# ------------------------------------------------------------------------------------------------
# parameters and the learner
# ------------------------------------------------------------------------------------------------
def _coerce(name: str, value: Any) -> Any:
    default = LEARNER_DEFAULTS[name]
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(default, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif isinstance(default, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif isinstance(default, str):
        if isinstance(value, str):
            return value
    elif isinstance(default, list):
        if isinstance(value, (list, tuple)):
            return list(value)
    raise ValueError(f"learner parameter '{name}' must be like {default!r}, got {value!r}")


def parse_override(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` (or ``NAME:=VALUE``; VALUE in YAML) → (name, value)."""
    sep = ":=" if ":=" in text else "="
    name, eq, value = text.partition(sep)
    name = name.strip()
    if not eq or not name:
        raise ValueError(f"--param {text!r}: expected NAME=VALUE")
    if name not in LEARNER_DEFAULTS:
        raise ValueError(f"--param {name}: not a learner_node parameter "
                         f"(known: {', '.join(LEARNER_DEFAULTS)})")
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError:
        parsed = value
    return name, _coerce(name, parsed)


def load_learner_parameters(params_file: str | Path | None = None,
                            overrides: dict[str, Any] | None = None,
                            node_name: str = "learner_node") -> tuple[dict[str, Any], list[str]]:
    """The learner's parameters: defaults < params file (``/**`` then ``node_name``) < overrides.

    Returns (parameters, warnings); keys the node does not declare are ignored with a warning,
    as the node ignores them. A file that is not a ROS parameters YAML is a one-line ValueError.
    """
    params = dict(LEARNER_DEFAULTS)
    warnings: list[str] = []
    if params_file is not None:
        path = Path(params_file)
        try:
            data = yaml.safe_load(path.read_text())
        except OSError as exc:
            raise ValueError(f"--params-file {path}: {exc.strerror or exc}") from None
        except yaml.YAMLError as exc:
            raise ValueError(f"--params-file {path}: not valid YAML "
                             f"({str(exc).splitlines()[0]})") from None
        if not isinstance(data, dict):
            raise ValueError(f"--params-file {path}: expected '<node name>: ros__parameters: "
                             "{...}'")
        sections = [data.get("/**"), data.get(node_name), data.get(f"/{node_name}")]
        found = False
        for sec in sections:
            if not isinstance(sec, dict):
                continue
            values = sec.get("ros__parameters")
            if not isinstance(values, dict):
                continue
            found = True
            for name, value in values.items():
                if name in ("use_sim_time",):
                    continue
                if name not in LEARNER_DEFAULTS:
                    warnings.append(f"{path}: ignored '{name}' (not a learner_node parameter)")
                    continue
                params[name] = _coerce(name, value)
        if not found:
            raise ValueError(f"--params-file {path}: no '{node_name}:' or '/**:' section with "
                             "ros__parameters")
    for name, value in (overrides or {}).items():
        if name not in LEARNER_DEFAULTS:
            raise ValueError(f"learner parameter '{name}' does not exist")
        params[name] = _coerce(name, value)
    return params, warnings


def resume_learner(learner: LiveLearner, path: str | Path) -> None:
    """Start from a checkpoint, as the node does with its ``checkpoint`` parameter."""
    state = load_checkpoint(Path(path))
    learner.agent.load_state_dict(state)
    learner.episode = int(state.get("episode", 0))


def checkpoint_state(learner: LiveLearner) -> dict:
    """What the node writes to its checkpoint."""
    return learner.agent.state_dict() | {"episode": learner.episode}


# ------------------------------------------------------------------------------------------------
# the experience
# ------------------------------------------------------------------------------------------------
@dataclass
class Experience:
    """Observations and echoes to feed, in order (see the module docstring).

    Observations are every valid joint state (first one per stamp); ``step_has_command`` tells
    which have a recorded command (``step_action`` is then its grid index, else -1);
    ``step_final`` marks where the recorded ``learner/episode_return`` says the live learner
    ended an episode: the first of the unanswered states the recorder got before the return (a
    state the learner answered is no final one; see the loop below for ties and late returns).
    """

    kinds: np.ndarray          # 0 = observation, 1 = echo
    index: np.ndarray          # row in the step arrays / echo arrays
    step_stamp_ns: np.ndarray
    step_x: np.ndarray
    step_action: np.ndarray
    step_has_command: np.ndarray
    step_receipt: np.ndarray   # s: the recorder's receipt of the state (≈ the learner's)
    step_sent: np.ndarray      # s: the recorder's receipt of the command (≈ sent)
    step_log_ns: np.ndarray
    step_final: np.ndarray
    echo_ref: np.ndarray       # s
    echo_effect: np.ndarray    # s
    episodes_recorded: bool
    event_key: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    #: decisive observations (episode ends, the last one) → receive time of the next state:
    #: what the live learner had published by then settles ambiguous echo orders
    decisive: dict[int, int] = field(default_factory=dict)
    recorded_us: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    recorded_log: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    recorded_value: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    joint_states: int = 0
    commands: int = 0
    commands_without_state: int = 0
    duplicate_stamps: int = 0
    invalid_states: int = 0


def _action_indices(grid: np.ndarray, effort: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """Grid index of each recorded torque; ValueError naming the first off-grid command."""
    lookup = {tuple(row): i for i, row in enumerate(grid.tolist())}
    out = np.empty(len(effort), np.int64)
    for i, row in enumerate(effort.tolist()):
        j = lookup.get(tuple(row))
        if j is None:
            d = np.abs(grid - np.asarray(row)).max(axis=1)
            j = int(np.argmin(d)) if np.all(np.isfinite(row)) else -1
            if j < 0 or d[j] > 1e-9:
                raise ValueError(
                    f"the command stamped {stamp_seconds(int(stamps[i])):.6f} has torque {row}, "
                    f"which is not on the learner's torque grid (torque_limits/torque_steps): "
                    f"give the recorded run's learner parameters (--params-file)")
        out[i] = j
    return out


def final_states(log_ns: np.ndarray, has_command: np.ndarray,
                 return_log_ns: np.ndarray) -> np.ndarray:
    """Which states were an episode's final one, from the recorded episode returns.

    The final state is one the learner received before it published the return and did not
    answer: it answers nothing from its final state until the reset is done. So it is the
    first of the unanswered states that the recorder got before the return — a return
    published late comes after states received while the reset ran — and log times that tie
    with the return's (under sim time they have the /clock's resolution) may belong to the
    next episode's first, answered state. Without an unanswered state there (data missing),
    the last state before the return is taken.
    """
    final = np.zeros(len(log_ns), bool)
    if not len(return_log_ns) or not len(log_ns):
        return final
    by_log = np.argsort(log_ns, kind="stable")
    log_sorted, answered = log_ns[by_log], np.asarray(has_command, bool)[by_log]
    last = np.searchsorted(log_sorted, return_log_ns, side="right") - 1
    for j, ret_log in zip(last.tolist(), np.asarray(return_log_ns).tolist(), strict=True):
        if j < 0:
            continue
        k = j
        while k > 0 and answered[k] and log_sorted[k] == ret_log:
            k -= 1
        if not answered[k]:
            while k > 0 and not answered[k - 1] and not final[by_log[k - 1]]:
                k -= 1
            j = k
        final[by_log[j]] = True
    return final


def build_experience(run: RunStreams, grid: np.ndarray, order: str = "stamp",
                     align_episodes: bool = True) -> Experience:
    """Match states with commands by stamp and merge them with the echoes (module docstring)."""
    if order not in EVENT_ORDERS:
        raise ValueError(f"event order must be one of {', '.join(EVENT_ORDERS)}, got {order!r}")
    cmd_stamps, cmd_first = np.unique(run.cmd_stamp, return_index=True)  # first per stamp
    js_stamps, js_first = np.unique(run.js_stamp, return_index=True)
    duplicates = len(run.cmd_stamp) - len(cmd_stamps) + len(run.js_stamp) - len(js_stamps)
    valid = run.js_valid[js_first]
    invalid = int((~valid).sum())
    stamps, rows = js_stamps[valid], js_first[valid]      # the observations, in stamp order
    pos = np.searchsorted(cmd_stamps, stamps)
    pos_c = np.minimum(pos, max(0, len(cmd_stamps) - 1))
    has_cmd = (pos < len(cmd_stamps)) & (cmd_stamps[pos_c] == stamps) if len(cmd_stamps) \
        else np.zeros(len(stamps), bool)
    cmd_rows = np.where(has_cmd, cmd_first[pos_c] if len(cmd_stamps) else 0, -1)
    effort = run.cmd_effort[cmd_rows[has_cmd]]
    ok = np.all(np.isfinite(effort), axis=1)
    if not ok.all():  # a command without torque cannot be replayed: treat the state as unanswered
        idx = np.flatnonzero(has_cmd)[~ok]
        has_cmd[idx] = False
        cmd_rows[idx] = -1
        effort = effort[ok]
    actions = np.full(len(stamps), -1, np.int64)
    actions[has_cmd] = _action_indices(grid, effort, stamps[has_cmd])
    n = len(stamps)
    log = run.js_log[rows]
    receipt = stamp_seconds(log) if n else np.zeros(0)
    sent = receipt.copy()
    if has_cmd.any():
        sent[has_cmd] = stamp_seconds(run.cmd_log[cmd_rows[has_cmd]])
    recorded = align_episodes and run.topics.episode_return in run.present
    final = (final_states(log, has_cmd, run.return_log) if recorded and n
             else np.zeros(n, bool))
    ne = len(run.echo_ref)
    if order == "stamp":
        step_key = stamps
        # an echo never before its command's observation (plant clocks: e >= t anyway)
        echo_key = np.maximum(run.echo_effect, run.echo_ref)
    else:
        step_key = log
        by_stamp = dict(zip(stamps.tolist(), log.tolist(), strict=True))
        echo_key = run.echo_log.copy()
        for i, ref in enumerate(run.echo_ref.tolist()):
            t = by_stamp.get(ref)
            if t is not None and echo_key[i] <= t:
                echo_key[i] = t
    keys = np.concatenate([step_key, echo_key]).astype(np.int64)
    kinds = np.concatenate([np.zeros(n, np.int8), np.ones(ne, np.int8)])
    index = np.concatenate([np.arange(n), np.arange(ne)])
    perm = np.lexsort((index, kinds, keys))  # time, then observation before echo, then order
    matched = int(has_cmd.sum())
    # The decisive observations (episode ends, the last one) and what the live learner had
    # published (effective actions) by the time the next state arrived.
    decisive: dict[int, int] = {}
    rec_us = np.round(run.eff_stamp / 1000.0).astype(np.int64)
    if len(run.eff_stamp) and n:
        fed = np.flatnonzero(has_cmd | final)
        chosen = set(np.flatnonzero(final).tolist()) | ({int(fed[-1])} if fed.size else set())
        all_js_log = np.sort(run.js_log)
        for i in chosen:
            j = np.searchsorted(all_js_log, log[i], side="right")
            decisive[i] = int(all_js_log[j]) if j < all_js_log.size else np.iinfo(np.int64).max
    return Experience(
        event_key=keys[perm], decisive=decisive, recorded_us=rec_us, recorded_log=run.eff_log,
        recorded_value=run.eff_value,
        kinds=kinds[perm], index=index[perm], step_stamp_ns=stamps, step_x=run.js_x[rows],
        step_action=actions, step_has_command=has_cmd, step_receipt=receipt, step_sent=sent,
        step_log_ns=log, step_final=final,
        echo_ref=stamp_seconds(run.echo_ref) if ne else np.zeros(0),
        echo_effect=stamp_seconds(run.echo_effect) if ne else np.zeros(0),
        episodes_recorded=bool(recorded), joint_states=len(run.js_stamp),
        commands=len(run.cmd_stamp),
        commands_without_state=int(len(cmd_stamps) - matched),
        duplicate_stamps=int(duplicates), invalid_states=invalid)


# ------------------------------------------------------------------------------------------------
# feeding
# ------------------------------------------------------------------------------------------------
@dataclass
class LearnReport:
    """What learning from a bag did (printed by the CLI, JSON with ``--json``)."""

    bag: str = ""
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
        out = [f"bag: {self.bag}",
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


def _would_end(learner: LiveLearner, x: np.ndarray) -> bool:
    """Whether ``observe(x)`` now ends the episode (the rule of ``LiveLearner.observe``)."""
    cfg = learner.config
    return bool(learner.k >= cfg.episode_steps
                or (cfg.end_on_goal and learner.k > 0
                    and arm_in_region(x, cfg.goal_angle, cfg.goal_velocity)))


#: Echoes this close (s, on the event clock) to an episode's last observation or the bag's last
#: one may have reached the live learner on either side of it.
AMBIGUITY_S = 0.01


class _Feeder:
    """Feeds one experience to a learner; can run a stretch on a scratch copy first."""

    def __init__(self, learner: LiveLearner, exp: Experience) -> None:
        self.learner = learner
        self.exp = exp
        self.effective: dict[int, np.ndarray] = {}
        self.fed: list[int] = []        # observation rows fed, in order
        self.n_samples: list[int] = []  # delay samples added before each fed observation
        self.estimates: list[float] = []  # (sources other than echo) estimate after each one
        self.c = {"echoes_used": 0, "episode_end_mismatches": 0, "skipped": 0,
                  "finals_without_command": 0, "orders_settled": 0, "orders_unsettled": 0}
        self.stamps = (stamp_seconds(exp.step_stamp_ns) if len(exp.step_stamp_ns)
                       else np.zeros(0)).tolist()
        self.receipt = exp.step_receipt.tolist()
        self.sent = exp.step_sent.tolist()
        self.action = exp.step_action.tolist()
        self.has = exp.step_has_command.tolist()
        self.final = exp.step_final.tolist()
        self.ref = exp.echo_ref.tolist()
        self.eff = exp.echo_effect.tolist()
        self.x = exp.step_x
        self.recorded_ends = exp.episodes_recorded
        self.delay_aware = learner.agent.method.delay_aware
        # The node publishes the delay estimate after every observation. With echoes it is the
        # median of the last delay_window samples the learner accepted: the samples are kept
        # here and the estimates computed at the end in one go (``delays``).
        self.mirror = learner.config.delay_source == "echo"
        self.samples: list[float] = []
        self.produced: dict[int, np.ndarray] | None = None  # collects â during a trial

    # -- one event -------------------------------------------------------------------------------
    def echo(self, i: int) -> None:
        if self.learner.echo(self.ref[i], self.eff[i]):
            self.c["echoes_used"] += 1
            self.samples.append(max(0.0, self.eff[i] - self.ref[i]))

    def _published(self, steps, i: int) -> None:
        if self.delay_aware and steps:
            eff = self.effective
            for st in steps:
                if st.effective is not None:
                    key = round(st.stamp * 1e6)
                    eff[key] = st.effective
                    if self.produced is not None:
                        self.produced[key] = st.effective
        self.fed.append(i)
        if self.mirror:
            self.n_samples.append(len(self.samples))
        else:
            self.estimates.append(self.learner.delay_estimate)

    def observation(self, i: int) -> None:
        learner = self.learner
        stamp = self.stamps[i]
        if self.has[i]:
            decision = learner.observe(stamp, self.x[i], action_index=self.action[i])
            sent = self.sent[i]
            learner.command_sent(stamp, self.receipt[i], sent)
            over = decision.episode_over
            if self.recorded_ends and self.final[i] != over:
                self.c["episode_end_mismatches"] += 1
                over = self.final[i] or over
            self._published(learner.finish_episode(sent) if over else learner.process(sent), i)
            return
        final = self.final[i] if self.recorded_ends else _would_end(learner, self.x[i])
        if not final:
            self.c["skipped"] += 1
            return
        decision = learner.observe(stamp, self.x[i])
        if not decision.episode_over:
            self.c["episode_end_mismatches"] += 1
        self.c["finals_without_command"] += 1
        self._published(learner.finish_episode(self.receipt[i]), i)

    def event(self, kind: int, i: int) -> None:
        if kind:
            self.echo(i)
        else:
            self.observation(i)

    def delays(self) -> dict[int, float]:
        """Observation stamp (ns) → the delay estimate the node published after it."""
        stamps = self.exp.step_stamp_ns[np.array(self.fed, np.int64)] if self.fed else []
        if self.mirror:
            est = running_median(np.array(self.samples), np.array(self.n_samples, np.int64),
                                 self.learner.config.delay_window)
        else:
            est = np.array(self.estimates)
        return {int(s): float(e) for s, e in zip(stamps, est, strict=True) if e == e}

    # -- settling an ambiguous order on a scratch copy -------------------------------------------
    def _scratch(self) -> _Feeder:
        """A copy that shares the (large) weights and traces but never changes them."""
        agent = self.learner.agent
        memo = {id(agent.q): agent.q, id(agent.traces): agent.traces}
        learner = copy.deepcopy(self.learner, memo)
        learner.agent.learn = lambda *a, **k: 0.0  # the copy's updates touch no weights
        learner.agent.end_episode = lambda: None
        other = copy.copy(self)
        other.learner = learner
        other.c = dict(self.c)
        other.effective, other.fed, other.n_samples, other.estimates = {}, [], [], []
        other.samples = list(self.samples[-learner.config.delay_window:])
        other.produced = {}
        return other

    def settle(self, group: list[tuple[int, int]], obs: int, default: int) -> list:
        """The order of ``group`` (echoes) around observation ``obs`` that reproduces what the
        live learner had published by the next state: the effective actions of the steps that
        are still pending now (which updates ran, with which â). ``default``: the number of
        echoes before ``obs`` in the plain order."""
        exp = self.exp
        plain = [*group[:default], (0, obs), *group[default:]]
        steps = self.learner.steps
        if obs not in exp.decisive or not steps:
            return plain
        pending_from = round(steps[0].stamp * 1e6)
        sel = (exp.recorded_us >= pending_from) & (exp.recorded_log < exp.decisive[obs])
        want = dict(zip(exp.recorded_us[sel].tolist(), exp.recorded_value[sel], strict=True))
        candidates = sorted(range(len(group) + 1), key=lambda v: (abs(v - default), -v))
        for v in candidates:
            order = [*group[:v], (0, obs), *group[v:]]
            trial = self._scratch()
            for kind, i in order:
                trial.event(kind, i)
            got = trial.produced
            if got.keys() == want.keys() and all(
                    np.allclose(got[k], want[k], rtol=0, atol=1e-9) for k in got):
                if v != default:
                    self.c["orders_settled"] += 1
                return order
        self.c["orders_unsettled"] += 1
        return plain


def feed(learner: LiveLearner, exp: Experience) -> tuple[dict, dict]:
    """Feed ``exp`` to ``learner`` call for call as learner_node does.

    A state with a command: ``observe(stamp, x, action_index)``, ``command_sent``, then
    ``process(sent)`` (or, if the learner says the episode is over — a node that also sent the
    final command — ``finish_episode(sent)``). A state without a command is the episode's final
    observation if the recording says so (``step_final``) or, without recorded returns, if the
    learner's own rule ends the episode there: ``observe(stamp, x)`` and
    ``finish_episode(receipt)`` as the node does (it sends nothing for s_T); otherwise it is a
    state the learner ignored, and skipped. Echoes: ``echo(time_ref, stamp)``.

    Ambiguous orders: where it changes the learning — echoes within ``AMBIGUITY_S`` of an
    episode's last observation or of the bag's last one — and the bag holds the effective
    actions the live learner published right after that observation, each placement of the
    observation among those echoes is tried on a scratch copy of the learner (sharing the
    weights, never changing them) and the one that reproduces the published effective actions
    is fed. Elsewhere the order cannot change any update.

    Returns (counters, outputs): outputs are what the node would have published — the effective
    action of every updated step (µs stamp → â) and the delay estimate after each observation
    (observation stamp ns → estimate) — and the receive times / stamps of the states used.
    """
    f = _Feeder(learner, exp)
    kinds = exp.kinds.tolist()
    index = exp.index.tolist()
    keys = exp.event_key.tolist()
    n = len(kinds)
    margin = round(AMBIGUITY_S * NS)
    decisive = exp.decisive if f.delay_aware else {}
    # positions of decisive observations and the ambiguous echoes around them
    plans: dict[int, tuple[int, int, int]] = {}  # first position → (obs position, end, default)
    for pos in range(n):
        if kinds[pos] or index[pos] not in decisive:
            continue
        a = pos
        while a > 0 and kinds[a - 1] and keys[pos] - keys[a - 1] < margin:
            a -= 1
        b = pos + 1
        while b < n and kinds[b] and keys[b] - keys[pos] < margin:
            b += 1
        if b - a > 1:
            plans[a] = (pos, b, pos - a)
    echo, observation = f.echo, f.observation
    pos = 0
    while pos < n:
        plan = plans.get(pos)
        if plan is None:
            if kinds[pos]:
                echo(index[pos])
            else:
                observation(index[pos])
            pos += 1
            continue
        obs_pos, end, default = plan
        group = [(kinds[q], index[q]) for q in range(pos, end) if q != obs_pos]
        for kind, i in f.settle(group, index[obs_pos], default):
            f.event(kind, i)
        pos = end
    fed = np.array(f.fed, np.int64)
    return (dict(f.c), {"effective": f.effective, "delays": f.delays(),
                        "fed_log": exp.step_log_ns[fed].tolist() if fed.size else [],
                        "fed_stamp": exp.step_stamp_ns[fed].tolist() if fed.size else []})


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


def learn_from_run(run: RunStreams, params: dict[str, Any], *, resume: str | Path | None = None,
                   order: str = "stamp", align_episodes: bool = True
                   ) -> tuple[LiveLearner, LearnReport]:
    """Learn from the streams of a run; returns the learner and a report."""
    params = dict(params)
    report = LearnReport(event_order=order)
    if not params["train"]:
        raise ValueError("learner parameter 'train' is false: there is nothing to learn")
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
    learner = build_learner(params)
    if resume is not None:
        resume_learner(learner, resume)
    updates0 = learner.agent.updates
    episodes0 = learner.episode
    exp = build_experience(run, learner.grid, order, align_episodes)
    t0 = time.perf_counter()
    counters, outputs = feed(learner, exp)
    dt = time.perf_counter() - t0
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
    _compare_outputs(run, outputs, report)
    return learner, report


def learn_from_bag(bag: str | Path, params: dict[str, Any], out: str | Path | None = None, *,
                   resume: str | Path | None = None, topics: RunTopics | None = None,
                   order: str = "stamp", align_episodes: bool = True
                   ) -> tuple[LiveLearner, LearnReport]:
    """Read ``bag`` (any bag ``open_bag`` reads), learn, write the checkpoint to ``out``."""
    t0 = time.perf_counter()
    with open_bag(bag) as reader:
        if reader.message_count == 0:
            raise ValueError(f"{reader.path}: the bag holds no messages"
                             + (" (it is cut off before the first one)" if reader.truncated
                                else ""))
        run = read_run(reader, topics, params["joint_names"])
        bag_warnings = list(reader.warnings)
    read_s = time.perf_counter() - t0
    if run.topics.joint_states not in run.present:
        raise ValueError(f"{bag}: no {run.topics.joint_states} in the bag (see --joint-states-"
                         "topic)")
    if run.topics.command not in run.present:
        raise ValueError(f"{bag}: no {run.topics.command} in the bag: the learner's commands "
                         "are needed (see --command-topic)")
    learner, report = learn_from_run(run, params, resume=resume, order=order,
                                     align_episodes=align_episodes)
    report.bag = str(bag)
    report.read_seconds = read_s
    report.warnings[:0] = bag_warnings
    if report.steps == 0:
        raise ValueError(f"{bag}: no joint state has a command with the same stamp: nothing "
                         "to learn from")
    if out is not None:
        save_checkpoint(Path(out), checkpoint_state(learner) | {"learned_from": str(bag)})
    return learner, report


__all__ = ["EVENT_ORDERS", "Experience", "LEARNER_DEFAULTS", "LearnReport", "build_experience",
           "build_learner", "checkpoint_state", "feed", "learn_from_bag", "learn_from_run",
           "load_learner_parameters", "parse_override", "resume_learner", "NS"]
