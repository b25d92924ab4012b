"""``analyze``: what happened in a recorded run — counts, rates, gaps, losses, delays, learning.

Long because it is one report read top to bottom: the definitions below, the numbers
(``summarize``) and the printed table render the same summary dict and are checked together by
``test/test_analyze.py``. Reading the bag is ``analysis.run``'s, the figures
``analysis.figures``'.

ROS-free. One pass over the bag (:func:`delay_rl_ros.analysis.read_run` with every topic), then
numpy. Writes ``DIR/summary.json`` and four figures, and returns the summary (the CLI prints it
as a table):

* ``control_delay.png`` — the control delay of every command from the actuation echoes
  (effect instant − command stamp) over time, and its histogram;
* ``tau_estimate.png`` — the learner's estimate τ̂ = ``learner/control_delay`` / h against the
  echoed truth (per command, and its running median over the learner's window);
* ``episode_returns.png`` — the return of every episode (``learner/episode_return``);
* ``joint_trajectories.png`` — φ1, φ2, φ̇1, φ̇2 and the applied torques over time.

Definitions (all in ``summary.json`` under ``definitions``):

* *gap* (any topic with ≥ 10 messages): an interval between consecutive receive times longer
  than 1.5 × the topic's median interval; for ``joint_states`` between consecutive (sorted)
  stamps, longer than 1.5 h, with the number of missing states ``round(gap / h) − 1``;
  *out of order*: a state received after one with a later stamp;
* *lost in recording* (``sequence_gaps``): publication sequence numbers missing between the
  first and the last the recorder got (a topic with repeated numbers — several publishers —
  is not counted: ``null``);
* *late joint state*: received more than ``late_after`` (default h/2) after its stamp;
* *late command*: the learner's command left (was received) more than h after the stamp of its
  observation, i.e. after the next state was measured;
* *late echo*: the command took effect more than ``echo_timeout`` (the learner's, default
  0.5 s) after its stamp — the learner counts it as lost; *missing echo*: a command never
  echoed;
* the learner's *estimate error*: ``learner/control_delay`` minus the median of the last
  ``delay_window`` echoed delays received before it.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from delay_rl_ros.analysis import (
    NS,
    CdrError,
    RunStreams,
    RunTopics,
    decode_float64,
    read_run,
    running_median,
)
from delay_rl_ros.analysis.figures import FIGURES, draw_figures, write_figures
from delay_rl_ros.analysis.run import require_messages
from delay_rl_ros.bag import open_bag
from delay_rl_ros.core.timing.delay_estimation import DEFAULT_DELAY_WINDOW, DEFAULT_ECHO_TIMEOUT

__all__ = ["DEFINITIONS", "FIGURES", "analyze_bag", "draw_figures", "format_summary", "summarize",
           "write_figures"]

#: the learner's steps in the goal region per episode (std_msgs/Float64)
GOAL_STEPS_TOPIC = "/learner/episode_goal_steps"


def _goal_steps(episodes: dict, msgs: list) -> None:
    """Episodes reaching the eq. (14) goal region, from the learner's goal-steps topic."""
    values = []
    for m in msgs:
        try:
            values.append(decode_float64(m.data))
        except CdrError:
            continue
    if values:
        g = np.array(values)
        episodes["goal_steps"] = {"topic": GOAL_STEPS_TOPIC, "count": int(g.size),
                                  "reached": int((g > 0).sum()),
                                  "reached_pct": float(100 * (g > 0).mean()),
                                  "mean": float(g.mean())}


DEFINITIONS = {
    "gap": "interval between consecutive receive times > 1.5 x the topic's median interval "
           "(joint_states: stamp interval > 1.5 h; missing = round(gap/h) - 1)",
    "sequence_gaps": "publication sequence numbers missing between the first and the last "
                     "received (null: several publishers or no sequence numbers)",
    "late_joint_state": "received more than late_after after its stamp",
    "late_command": "command received more than h after its observation's stamp",
    "late_echo": "effect instant more than echo_timeout after the command stamp (the learner "
                 "counts the command as lost)",
    "missing_echo": "a command of the learner that was never echoed",
    "estimate_error": "learner/control_delay minus the median of the last delay_window echoed "
                      "delays received before it",
}


def _stats(values: np.ndarray, scale: float = 1.0) -> dict[str, float] | None:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not v.size:
        return None
    v = v * scale
    return {"min": float(v.min()), "p50": float(np.median(v)), "mean": float(v.mean()),
            "p99": float(np.percentile(v, 99)), "max": float(v.max()), "std": float(v.std())}


def _sequence_gaps(seq: np.ndarray) -> int | None:
    """Publication sequence numbers missing between the first and the last received.

    Order does not matter (a late message arrives out of order); repeated numbers mean several
    publishers (each counts from 1) or a restart: then nothing can be said (None).
    """
    if seq.size < 2 or not np.any(seq):
        return None
    unique = np.unique(seq)
    if unique.size != seq.size:
        return None
    return int(unique[-1] - unique[0] + 1 - unique.size)


def _first_clocked_message(reader, run: RunStreams) -> tuple[int | None, int]:
    """The log time of the bag's first message with a clock, and how many were logged at 0.

    A recorder on ``use_sim_time`` logs what it receives before the first /clock at ROS time 0
    (the clock's value until it runs): taken as the bag's start, every axis "since bag start"
    showed absolute stamps (+1.8e9 s) and the duration was 57 years. The origin is the first
    message with a real time instead, as a viewer's timeline starts at the first message."""
    logs = [v for v in run.topic_log.values() if v.size]
    unclocked = sum(int(np.count_nonzero(v == 0)) for v in logs)
    if not unclocked:
        return reader.start_time_ns, 0
    clocked = [int(v[v > 0].min()) for v in logs if np.any(v > 0)]
    return (min(clocked) if clocked else reader.start_time_ns), unclocked


def _topic_rows(reader, run: RunStreams) -> list[dict]:
    rows = []
    for name, info in reader.topics.items():
        log = run.topic_log.get(name, np.zeros(0, np.int64))
        count = int(log.size)
        log = log[log > 0]  # rates and gaps between messages with a clock (see above)
        row: dict[str, Any] = {"name": name, "type": info.type, "count": count,
                               "rate_hz": None, "median_period_ms": None, "max_gap_ms": None,
                               "gaps": None,
                               "sequence_gaps": _sequence_gaps(run.topic_seq.get(
                                   name, np.zeros(0, np.int64)))}
        if log.size >= 2:
            span = (log[-1] - log[0]) / NS
            d = np.diff(log) / NS
            row["rate_hz"] = float((log.size - 1) / span) if span > 0 else None
            row["median_period_ms"] = float(np.median(d) * 1e3)
            row["max_gap_ms"] = float(d.max() * 1e3)
            if log.size >= 10 and np.median(d) > 0:
                row["gaps"] = int((d > 1.5 * np.median(d)).sum())
        rows.append(row)
    return rows


def _bag_section(reader, run: RunStreams) -> dict[str, Any]:
    """The bag's own facts: file, size, span, warnings and the per-topic rows."""
    start, unclocked = _first_clocked_message(reader, run)
    end = reader.end_time_ns
    summary: dict[str, Any] = {
        "bag": str(reader.path), "storage": reader.storage_identifier,
        "size_bytes": reader.size_bytes, "messages": reader.message_count,
        "start_ns": start, "end_ns": end,
        "duration_s": (end - start) / NS if start is not None and end is not None else 0.0,
        "indexed": reader.indexed,
        "truncated": reader.truncated, "warnings": list(reader.warnings),
        "definitions": DEFINITIONS, "topics": _topic_rows(reader, run),
    }
    if unclocked:
        summary["warnings"].append(
            f"{unclocked} messages have log time 0 (recorded with use_sim_time before the "
            "first /clock): times are counted from the first message with a clock")
    return summary


def _control_period(js_stamp: np.ndarray) -> float:
    """h as the median interval between distinct state stamps (0.05 s without two)."""
    d = np.diff(np.sort(js_stamp)) / NS
    d = d[d > 0]
    return float(np.median(d)) if d.size else 0.05


def _joint_states(run: RunStreams, h: float, late_after: float) -> dict[str, Any]:
    """Gaps, missing, duplicate, out-of-order, late and invalid states; their latency."""
    js_stamp = run.js_stamp
    js: dict[str, Any] = {"topic": run.topics.joint_states, "count": int(js_stamp.size)}
    if js_stamp.size:
        unique = np.unique(js_stamp)
        ds = np.diff(unique) / NS
        gaps = ds > 1.5 * h
        js["gaps"] = int(gaps.sum())
        js["missing"] = int(np.maximum(np.round(ds[gaps] / h) - 1, 0).sum())
        js["duplicate_stamps"] = int(js_stamp.size - unique.size)
        # received after a state with a later stamp (arrival order != measurement order)
        js["out_of_order"] = int((np.diff(js_stamp) < 0).sum())
        latency = (run.js_log - js_stamp) / NS
        js["latency_ms"] = _stats(latency, 1e3)
        js["late"] = int((latency > late_after).sum())
        js["invalid"] = int((~run.js_valid).sum())
    return js


def _commands(run: RunStreams, h: float) -> dict[str, Any]:
    """Commands matched to their states, the response time and the late ones."""
    js_stamp = run.js_stamp
    cmd: dict[str, Any] = {"topic": run.topics.command, "count": int(run.cmd_stamp.size)}
    if run.cmd_stamp.size or js_stamp.size:
        common, js_i, cmd_i = np.intersect1d(js_stamp, run.cmd_stamp, return_indices=True)
        cmd["matched"] = int(common.size)
        cmd["states_without_command"] = int(np.unique(js_stamp).size - common.size)
        cmd["commands_without_state"] = int(np.unique(run.cmd_stamp).size - common.size)
        if common.size:
            response = (run.cmd_log[cmd_i] - run.js_log[js_i]) / NS
            cmd["response_ms"] = _stats(response, 1e3)
        if run.cmd_stamp.size:
            since_stamp = (run.cmd_log - run.cmd_stamp) / NS
            cmd["late"] = int((since_stamp > h).sum())
    return cmd


def _echoes(run: RunStreams, delays: np.ndarray, h: float,
            echo_timeout: float) -> dict[str, Any]:
    """The echoed control delays (also as τ), late and missing echoes."""
    t = run.topics
    echo: dict[str, Any] = {"topic": t.echo, "count": int(run.echo_ref.size)}
    if run.echo_ref.size:
        known = np.isin(run.echo_ref, run.cmd_stamp) if run.cmd_stamp.size else \
            np.zeros(run.echo_ref.size, bool)
        echo["of_unknown_commands"] = int((~known).sum()) if run.cmd_stamp.size else None
        echo["delay_ms"] = _stats(delays, 1e3)
        echo["tau"] = _stats(delays / h)
        echo["late"] = int((delays > echo_timeout).sum())
    if run.cmd_stamp.size and t.echo in run.present:
        echo["missing"] = int((~np.isin(np.unique(run.cmd_stamp), run.echo_ref)).sum())
    return echo


def _learner_estimate(run: RunStreams, delays: np.ndarray,
                      delay_window: int) -> tuple[dict[str, Any], np.ndarray]:
    """The learner's delay estimate against the echoed truth; and that truth per estimate."""
    est: dict[str, Any] = {"topic": run.topics.control_delay, "count": int(run.delay_value.size)}
    truth = np.zeros(0)
    if run.delay_value.size:
        est["last_ms"] = float(run.delay_value[-1] * 1e3)
        est["estimate_ms"] = _stats(run.delay_value, 1e3)
        if run.echo_ref.size:
            order = np.argsort(run.echo_log, kind="stable")
            ends = np.searchsorted(run.echo_log[order], run.delay_log, side="right")
            truth = running_median(delays[order], ends, delay_window)
            err = run.delay_value - truth
            est["truth_last_ms"] = float(truth[-1] * 1e3) if np.isfinite(truth[-1]) else None
            est["abs_error_ms"] = _stats(np.abs(err), 1e3)
    return est, truth


def _episodes(run: RunStreams) -> dict[str, Any]:
    """Episode returns: their statistics and the first and last fifth's means."""
    ep: dict[str, Any] = {"topic": run.topics.episode_return, "count": int(run.return_value.size)}
    r = run.return_value
    if r.size:
        ep["return"] = _stats(r)
        n = max(1, r.size // 5)
        ep["first_20pct_mean"] = float(r[:n].mean())
        ep["last_20pct_mean"] = float(r[-n:].mean())
    return ep


def summarize(reader, run: RunStreams, *, control_period: float | None = None,
              echo_timeout: float = DEFAULT_ECHO_TIMEOUT, late_after: float | None = None,
              delay_window: int = DEFAULT_DELAY_WINDOW) -> dict:
    """The summary dict (see the module docstring for the definitions)."""
    summary = _bag_section(reader, run)
    t = run.topics
    h = _control_period(run.js_stamp) if control_period is None else control_period
    late_after = h / 2 if late_after is None else late_after
    summary["settings"] = {"control_period": h, "echo_timeout": echo_timeout,
                           "late_after": late_after, "delay_window": delay_window,
                           "topics": {k: getattr(t, k) for k in ("joint_states", "command",
                                                                 "echo", "control_delay",
                                                                 "episode_return",
                                                                 "effective_action")}}
    summary["joint_states"] = _joint_states(run, h, late_after)
    summary["commands"] = _commands(run, h)
    delays = (run.echo_effect - run.echo_ref) / NS
    summary["echoes"] = _echoes(run, delays, h, echo_timeout)
    summary["learner_estimate"], truth = _learner_estimate(run, delays, delay_window)
    summary["episodes"] = _episodes(run)
    summary["_truth"] = truth  # for the figures; removed before writing
    return summary


def _diagnostics(reader, msgs: list) -> dict[str, dict[str, str]]:
    """The last key/values of every DiagnosticStatus name."""
    last: dict[str, dict[str, str]] = {}
    for m in reversed(msgs):
        try:
            arr = reader.decode(m)
        except ValueError:
            continue
        for st in arr.status:
            if st.name not in last:
                last[st.name] = {kv.key: kv.value for kv in st.values}
    return dict(sorted(last.items()))


# ------------------------------------------------------------------------------------------------
# entry
# ------------------------------------------------------------------------------------------------
def recorded_joint_names(reader, topics: RunTopics | None = None) -> tuple[str, ...]:
    """The joints of the run: the names of its first named ``joint_states`` message (any
    number of joints), else the paper arm's ``joint1, joint2``."""
    topic = (topics or RunTopics()).resolved(reader.topics).joint_states
    for msg in reader.messages([topic]):
        try:
            names = tuple(reader.decode(msg).name)
        except Exception:  # noqa: BLE001 - a malformed state names nothing; read_run counts it
            continue
        if names:
            return names
    return ("joint1", "joint2")


def analyze_bag(bag: str | Path, out: str | Path, *, topics: RunTopics | None = None,
                joint_names=None, control_period: float | None = None,
                echo_timeout: float = DEFAULT_ECHO_TIMEOUT, late_after: float | None = None,
                delay_window: int = DEFAULT_DELAY_WINDOW, figures: bool = True) -> dict:
    """Analyse ``bag``; write ``out/summary.json`` (+ figures); return the summary.
    ``joint_names`` None: the recorded ones (``recorded_joint_names``)."""
    for name, v in (("echo_timeout", echo_timeout), ("control_period", control_period),
                    ("late_after", late_after)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be > 0, got {v}")
    if delay_window < 1:
        raise ValueError(f"delay_window must be >= 1, got {delay_window}")
    out = Path(out)
    t0 = time.perf_counter()
    with open_bag(bag) as reader:
        require_messages(reader)
        if joint_names is None:
            joint_names = recorded_joint_names(reader, topics)
        run = read_run(reader, topics, joint_names, every_topic=True,
                       keep=("/diagnostics", GOAL_STEPS_TOPIC))
        t1 = time.perf_counter()
        summary = summarize(reader, run, control_period=control_period,
                            echo_timeout=echo_timeout, late_after=late_after,
                            delay_window=delay_window)
        summary["diagnostics"] = _diagnostics(reader, run.extra.get("/diagnostics", []))
        _goal_steps(summary["episodes"], run.extra.get(GOAL_STEPS_TOPIC, []))
    t2 = time.perf_counter()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out {out}: {exc.strerror or exc}") from None
    paths = write_figures(run, summary, out) if figures else []
    t3 = time.perf_counter()
    summary.pop("_truth", None)
    summary["figures"] = [str(p) for p in paths]
    summary["timing_s"] = {"read": t1 - t0, "summarize": t2 - t1, "figures": t3 - t2}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return summary


def _fmt(v, unit: str = "", digits: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}{unit}"
    return f"{v}{unit}"


def _topic_table(s: dict) -> list[str]:
    """The bag's headline and one row per topic: count, rate, largest gap, gaps, lost."""
    lines = [f"bag {s['bag']}: {s['messages']} messages, {s['duration_s']:.1f} s, "
             f"{s['size_bytes'] / 1024:.0f} KiB, {s['storage']}"
             + ("" if s["indexed"] else " (no index)")
             + (" (truncated: read as far as valid)" if s["truncated"] else "")]
    head = f"{'topic':<30} {'type':<38} {'count':>7} {'rate Hz':>8} {'max gap ms':>10} " \
           f"{'gaps':>5} {'lost':>5}"
    lines += ["", head, "-" * len(head)]
    for r in s["topics"]:
        lines.append(f"{r['name']:<30} {r['type']:<38} {r['count']:>7} "
                     f"{_fmt(r['rate_hz'], '', 2):>8} {_fmt(r['max_gap_ms'], '', 1):>10} "
                     f"{_fmt(r['gaps']):>5} {_fmt(r['sequence_gaps']):>5}")
    return lines


def _stat(d: dict, key: str, unit: str = "ms", digits: int = 2) -> str:
    """p50 / p99 / max of one ``_stats`` entry, or "-"."""
    v = d.get(key)
    if not v:
        return "-"
    return (f"p50 {v['p50']:.{digits}f} / p99 {v['p99']:.{digits}f} / max "
            f"{v['max']:.{digits}f} {unit}")


def _stream_rows(s: dict) -> list[tuple[str, str]]:
    """(label, value) rows on the states, commands, echoes, estimate and episodes."""
    st = s["settings"]
    js, cmd, echo, est, ep = (s["joint_states"], s["commands"], s["echoes"],
                              s["learner_estimate"], s["episodes"])

    rows = [
        ("control period h", f"{st['control_period'] * 1e3:.2f} ms"),
        ("joint states", f"{js['count']} ({js.get('gaps', 0)} gaps, {js.get('missing', 0)} "
                         f"missing, {js.get('late', 0)} late > {st['late_after'] * 1e3:.1f} ms,"
                         f" {js.get('out_of_order', 0)} out of order, "
                         f"{js.get('duplicate_stamps', 0)} duplicate stamps)"),
        ("  latency stamp→recorder", _stat(js, "latency_ms")),
        ("commands", f"{cmd['count']} on {cmd['topic']} ({cmd.get('matched', 0)} matched, "
                     f"{cmd.get('states_without_command', 0)} states without command, "
                     f"{cmd.get('commands_without_state', 0)} commands without state, "
                     f"{cmd.get('late', 0)} late > h)"),
        ("  response state→command", _stat(cmd, "response_ms")),
        ("echoes", f"{echo['count']} ({echo.get('missing', '-')} commands not echoed, "
                   f"{echo.get('late', 0)} late > echo_timeout {st['echo_timeout']} s)"),
        ("  control delay", _stat(echo, "delay_ms")),
        ("  τ = T_d / h", _stat(echo, "tau", "", 3)),
        ("learner estimate", f"{est['count']} messages, last "
                             f"{_fmt(est.get('last_ms'), ' ms')} (echoed truth "
                             f"{_fmt(est.get('truth_last_ms'), ' ms')})"),
        ("  |estimate − truth|", _stat(est, "abs_error_ms", "ms", 3)),
        ("episodes", f"{ep['count']}" + (
            f" (return mean {ep['return']['mean']:.1f}, first 20 % "
            f"{ep['first_20pct_mean']:.1f}, last 20 % {ep['last_20pct_mean']:.1f})"
            if ep.get("return") else "")),
    ]
    if ep.get("goal_steps"):
        g = ep["goal_steps"]
        rows.append(("  reaching the goal", f"{g['reached']}/{g['count']} episodes "
                      f"({g['reached_pct']:.0f} %), mean steps in it {g['mean']:.1f}"))
    return rows


def format_summary(s: dict) -> str:
    """The summary as the table ``delay-rl analyze`` prints."""
    lines = _topic_table(s)
    lines.append("")
    lines += [f"{k:<26} {v}" for k, v in _stream_rows(s)]
    for name, values in s.get("diagnostics", {}).items():
        if "learner" in name:
            keys = ("received", "dropped_inputs", "lost_commands", "updates", "episodes")
            lines.append(f"{'learner diagnostics':<26} " + ", ".join(
                f"{k} {values[k]}" for k in keys if k in values) + f" ({name})")
    for w in s["warnings"]:
        lines.append(f"warning: {w}")
    if s.get("figures"):
        lines.append(f"figures: {', '.join(Path(p).name for p in s['figures'])} in "
                     f"{Path(s['figures'][0]).parent}")
    return "\n".join(lines)
