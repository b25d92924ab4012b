"""Where the live learner gets each command's effect instant, and where it places it.

ROS-free. One object per idea, chosen once by name (``delay_source``, ``effective_action``),
so the learner, the node and learn-from-bag share one vocabulary instead of string branches:

* ``EchoSource`` (``echo``): the plant's actuation echo gives each effect instant;
* ``EstimateSource`` (``estimate``): no echo (a real arm): ``e = t + (receipt − t) + compute +
  actuation_latency`` (``delay_estimation.estimated_delay``);
* ``FixedSource`` (``fixed``): a pinned relative delay τ: ``e = t + τ·h``;
* ``IdentifySource`` (``identify``): no echo, the effect instants identified from the joint
  states (``delay_identification``); an identified instant is used exactly as an echo.

and the placement of a command on the learner's timeline (``effective_action``):

* ``measured``: at its own effect instant — the exact time-weighted â_k under jitter;
* ``median``: at ``t + d̃``, with d̃ the median delay — eq. (9) generalised to τ = n + f with
  τ = d̃ / h. Live d̃ is the running median of the measured delays (``DelayEstimator``);
  offline (``run_arm``) it is the median of the delay distribution trained at, which the live
  running median estimates. One definition, two ways of knowing the median.
"""

from __future__ import annotations

from delay_rl_ros.core.identification.delay_identification import DelayIdentifier
from delay_rl_ros.core.timing.delay_estimation import estimated_delay

EFFECTIVE_ACTIONS = ("measured", "median")


class DelaySource:
    """The base: how a sent command's effect instant becomes known to ``learner``."""

    name = ""
    identifier: DelayIdentifier | None = None

    def __init__(self, learner) -> None:
        self.learner = learner  # a LiveLearner: its timeline, pending commands, estimator

    def command_sent(self, stamp: float, receipt: float, sent: float) -> None:
        """The command of observation ``stamp`` left at ``sent`` (received at ``receipt``)."""
        raise NotImplementedError

    def accepts_echoes(self) -> bool:
        return False

    def estimate(self) -> float:
        """The control delay (s) the learner reports and flushes an episode with."""
        return self.learner.delay.estimate

    def estimate_ready(self) -> bool:
        return self.learner.delay.ready


class EchoSource(DelaySource):
    name = "echo"

    def command_sent(self, stamp: float, receipt: float, sent: float) -> None:
        self.learner.await_effect(stamp, sent)

    def accepts_echoes(self) -> bool:
        return True


class IdentifySource(EchoSource):
    name = "identify"

    def __init__(self, learner) -> None:
        super().__init__(learner)
        self.identifier = DelayIdentifier(learner.config.identify)

    def command_sent(self, stamp: float, receipt: float, sent: float) -> None:
        self.learner.await_effect(stamp, sent)
        self.identifier.add_command(stamp, self.learner.command_of(stamp))

    def accepts_echoes(self) -> bool:
        return False  # its effect instants come from the joint states (``measurement``)


class EstimateSource(DelaySource):
    name = "estimate"

    def command_sent(self, stamp: float, receipt: float, sent: float) -> None:
        learner = self.learner
        d = estimated_delay(stamp, receipt, sent - receipt, learner.config.actuation_latency)
        learner.delay.add(d)
        learner.place(stamp, stamp + d)


class FixedSource(DelaySource):
    name = "fixed"

    def command_sent(self, stamp: float, receipt: float, sent: float) -> None:
        learner = self.learner
        learner.timeline.record(stamp + self.estimate(), learner.command_of(stamp),
                                learner.stamp_key(stamp))

    def estimate(self) -> float:
        cfg = self.learner.config
        return cfg.fixed_delay_steps * cfg.h

    def estimate_ready(self) -> bool:
        return True


DELAY_SOURCES: dict[str, type[DelaySource]] = {
    cls.name: cls for cls in (EchoSource, EstimateSource, FixedSource, IdentifySource)}


def make_delay_source(name: str, learner) -> DelaySource:
    """The source called ``name`` (one of ``DELAY_SOURCES``) for ``learner``."""
    try:
        return DELAY_SOURCES[name](learner)
    except KeyError:
        raise ValueError(f"delay_source must be one of {', '.join(DELAY_SOURCES)}, "
                         f"got {name!r}") from None


def placement(effective_action: str, stamp: float, measured: float, median_delay: float
              ) -> float:
    """Where the timeline places a command stamped ``stamp`` (module docstring)."""
    return stamp + median_delay if effective_action == "median" else measured
