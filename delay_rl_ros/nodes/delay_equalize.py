"""The delay node's equalizer mode (``equalize: fixed | quantile``, ``core.timing.equalizer``).

Each stamped message leaves at its header stamp + D; a ``zero_torque`` command brings what is
held forward to its own time; with ``output_format: float64_multi_array`` a JointState's effort
goes out as std_msgs/Float64MultiArray. ``EqualizerMode`` is a mixin of
``delay_rl_ros.nodes.delay_node.DelayNode``, not a node of its own: it uses that node's queue,
condition variable and release paths (``_queue``, ``_cv``, ``_timer_mode``, ``_arm``,
``_release_due``, ``_warn_overflow``), and holds the part of the class a plain relay does not use.
"""

from __future__ import annotations

import math
from typing import Any

from delay_rl_ros.analysis.cdr import CdrError, decode_joint_state, header_stamp_ns
from delay_rl_ros.core.timing.equalizer import Equalizer, EqualizerConfig

#: the learner's zero-torque commands (``frame_id``): never held by the equalizer
ZERO_TORQUE_FRAME = "zero_torque"
OUTPUT_FORMATS = ("same", "float64_multi_array")


class EqualizerMode:
    """The equalizer's part of ``DelayNode`` (see the module docstring)."""

    def _init_equalizer(self, p: dict[str, Any]) -> None:
        """The equalizer and the output format from the node's parameters, checked."""
        self._equalizer = Equalizer(EqualizerConfig(
            mode=p["equalize"], target=p["equalize_target"], quantile=p["equalize_quantile"],
            window=p["equalize_window"], rate=p["equalize_rate"],
            min_target=p["equalize_min_target"], max_target=p["equalize_max_target"],
            warmup=p["equalize_warmup"]))
        if p["output_format"] not in OUTPUT_FORMATS:
            raise ValueError(f"parameter 'output_format' must be one of "
                             f"{', '.join(OUTPUT_FORMATS)}, got {p['output_format']!r}")
        self._to_float64_array = p["output_format"] == "float64_multi_array"
        if self._to_float64_array and not self._equalizer.enabled:
            raise ValueError("parameter 'output_format': float64_multi_array converts the "
                             "equalizer's JointState commands; set equalize too")
        if self._equalizer.enabled and p["use_wall_clock"]:
            raise ValueError("parameter 'equalize' needs the clock the stamps are on (the node "
                             "clock): set use_wall_clock false")
        if self._equalizer.enabled and self._equalizer.config.mode == "fixed":
            low = max(0.0, p["delay"] - p["jitter"])
            if p["equalize_target"] < low:
                raise ValueError(f"parameter 'equalize_target' ({p['equalize_target']:g} s) is "
                                 f"below the injected minimum delay {low:g} s (delay − jitter): "
                                 "every command would come late")
        self._unstamped = 0
        self._flushes = 0
        self._below_logged = False

    def _on_equalized(self, data: bytes, info: dict) -> None:
        """Equalizer: hold the message until its stamp + D (after the injected delay)."""
        try:
            if self._to_float64_array or self._type_name == "sensor_msgs/msg/JointState":
                js = decode_joint_state(data)
                stamp, frame = js.stamp_ns, js.frame_id
            else:
                js, stamp, frame = None, header_stamp_ns(data), ""
        except CdrError as exc:
            with self._cv:
                self._queue.counters.received += 1
            self._unstamped += 1
            self._malformed.drop(f"the equalizer needs a stamped message: {exc}")
            return
        out = data
        if self._to_float64_array:
            from rclpy.serialization import serialize_message

            out = serialize_message(self._float64_array(data=list(js.effort)))
        with self._cv:
            now = self._sched_clock.now().nanoseconds
            receipt = self._receipt_ns(now, info)
            if frame == ZERO_TORQUE_FRAME:  # never held: what is held goes out with it
                release = self._queue.push(out, receipt, adjust=self._flush_until)
            else:
                release = self._queue.push(
                    out, receipt, adjust=lambda ready: self._equalizer.schedule(stamp, ready))
            below = self._equalizer.below_minimum()
            if not self._timer_mode:
                self._cv.notify()
        self._warn_overflow()
        if below and not self._below_logged:
            self._below_logged = True
            low = self._equalizer.measured_minimum_ns() * 1e-9
            self.get_logger().error(
                f"equalize target {self._equalizer.target * 1e3:.3f} ms is below the measured "
                f"minimum delay {low * 1e3:.3f} ms: every command comes late (raise "
                "equalize_target or use equalize: quantile)")
        if self._timer_mode and release is not None:
            now = self._sched_clock.now().nanoseconds
            with self._cv:
                nxt = self._queue.next_release_ns()
            if nxt is not None and nxt <= now:
                self._release_due()
            else:
                self._arm(now)

    def _flush_until(self, ready_ns: int) -> int:
        """A zero-torque command: everything held leaves no later than it (in order)."""
        self._flushes += 1
        self._queue.cap_pending(ready_ns)
        self._equalizer.forget_order()
        return ready_ns

    def _equalizer_values(self) -> dict:
        eq = self._equalizer
        c = eq.counters
        low, q = eq.measured_minimum_ns(), eq.measured_quantile_ns()
        late = eq.lateness_summary()
        return {"equalize": eq.config.mode, "equalize_target": eq.target,
                "equalize_quantile": eq.config.quantile,
                "measured_min_delay": math.nan if low is None else low * 1e-9,
                "measured_quantile_delay": math.nan if q is None else q * 1e-9,
                "on_time": c.on_time, "late": c.late, "late_fraction": late["late_fraction"],
                "late_mean": late["late_mean"], "late_p99": late["late_p99"],
                "late_max": late["late_max"], "warmup": c.warmup,
                "future_stamps": c.future_stamps, "unstamped": self._unstamped,
                "zero_torque_flushes": self._flushes}
