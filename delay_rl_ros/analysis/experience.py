"""Learning from a bag, step 1: the experience — the recorded states matched with the learner's
commands and merged with the echoes in the order they are fed (``analysis.learn_from_bag``
explains the rules)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from delay_rl_ros.analysis import RunStreams, stamp_seconds

EVENT_ORDERS = ("stamp", "log")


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


@dataclass
class _Matched:
    """The observations (valid states, one per stamp, in stamp order) and their commands."""

    stamps: np.ndarray        # the observations' stamps
    rows: np.ndarray          # their rows in the run's joint states
    has_cmd: np.ndarray       # answered by a command with a torque
    cmd_rows: np.ndarray      # the command's row (-1: none)
    actions: np.ndarray       # the command's action index (-1: none)
    distinct_commands: int    # command stamps (first per stamp)
    duplicates: int           # repeated stamps, states and commands
    invalid: int              # states without a complete, finite state


def _match_commands(run: RunStreams, grid: np.ndarray) -> _Matched:
    """Pair each valid state with the first command of its stamp (torque → action index)."""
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
    return _Matched(stamps, rows, has_cmd, cmd_rows, actions, len(cmd_stamps), duplicates,
                    invalid)


def _event_order(run: RunStreams, stamps: np.ndarray, log: np.ndarray, order: str):
    """Observations and echoes merged on one key: (keys, kinds, index, permutation).

    ``kinds`` is 0 for an observation, 1 for an echo; ``index`` the row within its kind.
    """
    n, ne = len(stamps), len(run.echo_ref)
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
    return keys, kinds, index, perm


def _decisive(run: RunStreams, log: np.ndarray, fed: np.ndarray,
              final: np.ndarray) -> dict[int, int]:
    """The decisive observations (episode ends, the last one fed) → the next state's log time.

    What the live learner had published (effective actions) by then is what it decided.
    """
    decisive: dict[int, int] = {}
    if len(run.eff_stamp) and len(log):
        fed_rows = np.flatnonzero(fed)
        chosen = set(np.flatnonzero(final).tolist()) | (
            {int(fed_rows[-1])} if fed_rows.size else set())
        all_js_log = np.sort(run.js_log)
        for i in chosen:
            j = np.searchsorted(all_js_log, log[i], side="right")
            decisive[i] = int(all_js_log[j]) if j < all_js_log.size else np.iinfo(np.int64).max
    return decisive


def build_experience(run: RunStreams, grid: np.ndarray, order: str = "stamp",
                     align_episodes: bool = True) -> Experience:
    """Match states with commands by stamp and merge them with the echoes (module docstring)."""
    if order not in EVENT_ORDERS:
        raise ValueError(f"event order must be one of {', '.join(EVENT_ORDERS)}, got {order!r}")
    m = _match_commands(run, grid)
    stamps, rows, has_cmd = m.stamps, m.rows, m.has_cmd
    n = len(stamps)
    log = run.js_log[rows]
    receipt = stamp_seconds(log) if n else np.zeros(0)
    sent = receipt.copy()
    if has_cmd.any():
        sent[has_cmd] = stamp_seconds(run.cmd_log[m.cmd_rows[has_cmd]])
    recorded = align_episodes and run.topics.episode_return in run.present
    final = (final_states(log, has_cmd, run.return_log) if recorded and n
             else np.zeros(n, bool))
    ne = len(run.echo_ref)
    keys, kinds, index, perm = _event_order(run, stamps, log, order)
    matched = int(has_cmd.sum())
    decisive = _decisive(run, log, has_cmd | final, final)
    rec_us = np.round(run.eff_stamp / 1000.0).astype(np.int64)
    return Experience(
        event_key=keys[perm], decisive=decisive, recorded_us=rec_us, recorded_log=run.eff_log,
        recorded_value=run.eff_value,
        kinds=kinds[perm], index=index[perm], step_stamp_ns=stamps, step_x=run.js_x[rows],
        step_action=m.actions, step_has_command=has_cmd, step_receipt=receipt, step_sent=sent,
        step_log_ns=log, step_final=final,
        echo_ref=stamp_seconds(run.echo_ref) if ne else np.zeros(0),
        echo_effect=stamp_seconds(run.echo_effect) if ne else np.zeros(0),
        episodes_recorded=bool(recorded), joint_states=len(run.js_stamp),
        commands=len(run.cmd_stamp),
        commands_without_state=int(m.distinct_commands - matched),
        duplicate_stamps=int(m.duplicates), invalid_states=m.invalid)
