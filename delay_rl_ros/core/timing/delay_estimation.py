"""Control-delay estimation from timestamps (docs/DESIGN.md §2).

Per command the control delay is ``T_d = e − t``: effect instant at the plant minus the stamp of
the observation the command was computed from. With an actuation echo ``e`` is measured; without
one (a real arm) it is estimated as ``t + (receipt − t) + compute + actuation_latency``.

The running estimate is the median of a sliding window of samples: robust to the occasional late
message (a median ignores up to half the window of outliers) and it follows a changed delay
within half a window. Both clocks (plant and learner) must be the same or synchronised.
"""

from __future__ import annotations

import math
import statistics
from collections import deque

#: Samples in the running median (the learner's ``delay_window``): ~1 s at h = 0.05 s.
DEFAULT_DELAY_WINDOW = 21
#: A command not echoed within this many seconds of its stamp is lost (``echo_timeout``) [s].
DEFAULT_ECHO_TIMEOUT = 0.5


class DelayEstimator:
    """Sliding-window median of control-delay samples (seconds)."""

    def __init__(self, window: int = DEFAULT_DELAY_WINDOW) -> None:
        if window < 1:
            raise ValueError(f"delay_window must be >= 1, got {window}")
        self._samples: deque[float] = deque(maxlen=int(window))
        self._median = math.nan  # cached: read once per observation, changed once per sample
        self.count = 0

    def add(self, delay_s: float) -> None:
        if not math.isfinite(delay_s) or delay_s < 0:
            raise ValueError(f"delay sample must be finite and >= 0, got {delay_s}")
        self._samples.append(float(delay_s))
        self._median = statistics.median(self._samples)
        self.count += 1

    @property
    def ready(self) -> bool:
        return bool(self._samples)

    @property
    def estimate(self) -> float:
        """Median of the window; NaN before the first sample."""
        return self._median


def estimated_delay(stamp: float, receipt: float, compute_s: float,
                    actuation_latency: float) -> float:
    """T_d without an echo: transport (receipt − stamp) + compute + actuation latency."""
    return max(0.0, receipt - stamp) + max(0.0, compute_s) + max(0.0, actuation_latency)
