"""Faults against the live stack (issue 9): crash and restart, fuzzed inputs (``delay-rl bench
faults``; short versions in ``test/test_crash_restart.py`` and ``test/test_fuzz.py``).

Crash and restart: the closed loop with the recorder runs; the learner, the sim, the delay node
and the recorder are SIGKILLed in turn, each restarted after ``down`` s. Per kill: whether the
loop resumed and how fast (first echo after the restart), the longest silence in the echoes, the
joint states the loop left unanswered, what the learner lost (updates since its last checkpoint,
the checkpoint's age at the kill) and what the recorder's bags miss of the states the probe saw.

Fuzzing (``fuzz_messages``): ``delay_rl_ros.bench.robustness.fuzz_messages`` publishes
random and adversarial messages at the running stack; see there.
"""

from __future__ import annotations

import math
import re
import struct
import tempfile
import time
from pathlib import Path

import numpy as np

from delay_rl_ros.bench.stack import Probe, Stack, _stamp
from delay_rl_ros.core.live.checkpoint import load_checkpoint

KILL_ORDER = ("learner_node", "sim_node", "cmd_delay", "recorder_node")


def _first_after(times: list[float], t: float) -> float | None:
    return next((x for x in times if x > t), None)


def _last_before(times: list[float], t: float) -> float | None:
    return next((x for x in reversed(times) if x <= t), None)


def _kill_and_restart(stack: Stack, probe: Probe, name: str, down: float,
                      resume_timeout: float) -> dict:
    result: dict = {"node": name}
    diag = probe.diag.get("learner_node", {})
    before = {k: float(diag.get(k, "nan")) for k in
              ("updates", "episodes", "interrupted_episodes", "clock_resets", "stamp_restarts")}
    if name == "learner_node":
        ckpt = load_checkpoint(stack.checkpoint)
        result["checkpoint_updates"] = int(ckpt["updates"])
        result["checkpoint_age_s"] = time.time() - stack.checkpoint.stat().st_mtime
        result["updates_before_kill"] = before["updates"]
    t_kill = result["t_kill"] = time.monotonic()
    stack.kill(name)
    probe.spin(down)
    t_restart = time.monotonic()
    stack.start(name)
    n_echo, n_cmd = len(probe.echoes), len(probe.commands)
    resumed = probe.spin_until(lambda: len(probe.echoes) >= n_echo + 5
                               and len(probe.commands) >= n_cmd + 5
                               and stack.dead() == [], resume_timeout)
    probe.spin(1.5)  # one more diagnostics period of every node
    first_echo = _first_after(probe.echoes, t_restart)
    end = first_echo if first_echo is not None else time.monotonic()
    window = [t for t in probe.echoes if t_kill - 1.0 <= t <= end]
    result |= {
        "resumed": bool(resumed), "dead_after_restart": stack.dead(),
        "restart_to_first_echo_s": None if first_echo is None else first_echo - t_restart,
        "longest_echo_silence_s": float(np.max(np.diff(window))) if len(window) > 1 else None,
        "lost": _lost(name, probe, stack, t_kill, t_restart),
        # the learner's /diagnostics level (0 OK, 1 WARN, 2 ERROR) from the kill to 1 s after
        # the loop resumed
        "learner_levels": sorted({lv for w, n, lv in probe.level_log
                                  if n == "learner_node" and t_kill <= w <= end + 1.0}),
    }
    diag = probe.diag.get("learner_node", {})
    after = {k: float(diag.get(k, "nan")) for k in before}
    result["learner_after"] = after
    result["process_start_to_first_log_s"] = stack.first_log_delay(name)
    result["learner_before"] = before
    if not resumed:  # what each side saw, for whoever reads the report of a failure
        result["after_restart"] = {"echoes": len(probe.echoes) - n_echo,
                                   "commands": len(probe.commands) - n_cmd,
                                   "states": sum(1 for w, _ in probe.states if w > t_restart)}
        result["log_tails"] = {n: stack.log(n)[-1200:] for n in stack.names}
    if name == "learner_node":
        m = re.search(r"resumed from .*?: (\d+) updates", stack.log(name))
        result["resumed_updates"] = int(m.group(1)) if m else None
        # the diagnostics before the kill are up to 1 s old: the checkpoint's age is the measure
        result["diag_updates_minus_checkpoint"] = before["updates"] - result["checkpoint_updates"]
    return result


def _lost(name: str, probe: Probe, stack: Stack, t_kill: float, t_restart: float) -> dict:
    """What the outage of ``name`` cost, counted on the wall clock by the probe."""
    if name == "learner_node":  # states the learner did not answer
        first = _first_after(probe.commands, t_restart)
        return {"unanswered_states": sum(1 for w, _ in probe.states
                                         if t_kill <= w < (first or math.inf))}
    if name == "sim_node":  # states never produced: wall silence / wall period − 1
        walls = [w for w, _ in probe.states]
        first, last = _first_after(walls, t_restart), _last_before(walls, t_kill)
        rate = sum(1 for w in walls if t_kill - 3.0 <= w <= t_kill) / 3.0  # states per wall s
        return {"states_not_produced": (None if first is None or last is None
                                        else max(0, round((first - last) * rate) - 1))}
    if name == "cmd_delay":  # commands the learner sent that never reached the sim
        first = _first_after(probe.echoes, t_restart)
        return {"commands_not_relayed": sum(1 for w in probe.commands
                                            if t_kill <= w < (first or math.inf))}
    return {}  # the recorder: from its bags at the end (``crash_restart``)


def bag_state_stamps(bags: list[Path]) -> set[int]:
    """Stamps (ns) of the joint states in the bags (a SIGKILLed recorder's bag too)."""
    from delay_rl_ros.bag import open_bag

    stamps: set[int] = set()
    for bag in bags:
        if not bag.exists():
            continue
        with open_bag(bag) as reader:
            for msg in reader.messages(topics=["/joint_states"]):
                try:
                    stamps.add(round(_stamp(msg.data) * 1e9))
                except (struct.error, IndexError):  # a fuzzer's random bytes
                    pass
    return stamps


def crash_restart(real_time_factor: float = 1.0, kills: tuple[str, ...] = KILL_ORDER,
                  run_before: float = 4.0, down: float = 1.0, checkpoint_period: float = 2.0,
                  resume_timeout: float = 30.0, out: Path | None = None) -> dict:
    """Kill each node of ``kills`` in turn during a run, restart it; what happened (dict)."""
    out = Path(out or tempfile.mkdtemp(prefix="crash_restart_"))
    stack = Stack(out, real_time_factor, checkpoint_period=checkpoint_period)
    probe = Probe(stack.domain_id)
    results: list[dict] = []
    error = None
    try:
        stack.start_all()
        if not probe.spin_until(lambda: len(probe.echoes) > 5 and "learner_node" in probe.diag,
                                60.0):
            raise RuntimeError("the loop did not close; logs in " + str(out / "logs"))
        for name in kills:
            probe.spin(run_before)  # at least one checkpoint period
            results.append(_kill_and_restart(stack, probe, name, down, resume_timeout))
        probe.spin(1.0)
        alive_at_end = [n for n in stack.names if n not in stack.dead()]
    except RuntimeError as exc:
        error, alive_at_end = str(exc), []
    finally:
        codes = stack.stop()
        probe.close()
    seen = {round(s * 1e9) for _, s in probe.states}
    recorded = bag_state_stamps(stack.bags)
    for k in results:  # the recorder's loss: committed before the kill or missed while down
        if k["node"] == "recorder_node":
            missing = [w for w, s in probe.states if round(s * 1e9) not in recorded]
            k["lost"] = {"states_lost_by_the_kill": sum(1 for w in missing if w < k["t_kill"]),
                         "states_missed_while_restarting": sum(1 for w in missing
                                                               if w >= k["t_kill"])}
    tracebacks = [p.name for p in (out / "logs").glob("*.log")
                  if "Traceback" in p.read_text(errors="replace")]
    return {"real_time_factor": real_time_factor, "down_s": down,
            "checkpoint_period_s": checkpoint_period, "kills": results, "error": error,
            "alive_at_end": alive_at_end, "exit_codes": codes, "logs_with_traceback": tracebacks,
            "states_seen_by_probe": len(seen), "states_recorded": len(recorded & seen),
            "states_not_recorded": len(seen - recorded), "bags": [str(b) for b in stack.bags],
            "out": str(out)}


def run(quick: bool = False) -> dict:
    """``delay-rl bench faults``: crash-restart at real-time factor 1 and 5, then fuzzing."""
    from delay_rl_ros.bench.robustness.fuzz_messages import fuzz

    report: dict = {}
    for rtf in (1.0, 5.0):
        r = crash_restart(rtf, run_before=3.0 if quick else 8.0, down=1.0 if quick else 3.0)
        resumes = [k["restart_to_first_echo_s"] for k in r["kills"]
                   if k["restart_to_first_echo_s"] is not None and k["node"] != "recorder_node"]
        r["resume_s_median"] = float(np.median(resumes)) if resumes else None
        report[f"crash_restart_rtf{rtf:g}"] = r
    report["fuzz"] = fuzz(seconds=20.0 if quick else 300.0)
    return report
