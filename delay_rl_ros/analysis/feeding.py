"""Learning from a bag WITHOUT a journal (older or foreign bags): re-derive the calls.

A bag recorded from ``learner_node`` holds ``learner/journal``, and ``learn-from-bag`` replays
it through the learner loop itself (``core.live.replay.replay``): exact by construction. For
a bag without it the live learner's timing decisions have to be re-derived from the recorder's
receive times: the experience is fed to a ``LiveLearner`` in the node's call order, settling
ambiguous echo orders on scratch copies of the learner (``analysis.learn_from_bag`` explains
the rules). The episode-end rule is the learner's own (``LiveLearner.ends_episode``)."""

from __future__ import annotations

import copy

import numpy as np

from delay_rl_ros.analysis import NS, running_median, stamp_seconds
from delay_rl_ros.analysis.experience import Experience
from delay_rl_ros.core.live.live_learner import LiveLearner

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
            done = learner.finish_episode(sent) if over else learner.process(sent)
            self._published([*(decision.interrupted or ()), *done], i)  # a gap: interrupted
            return
        final = self.final[i] if self.recorded_ends else learner.ends_episode(self.x[i])
        if not final:
            self.c["skipped"] += 1
            return
        decision = learner.observe(stamp, self.x[i])
        if not decision.episode_over:
            self.c["episode_end_mismatches"] += 1
        self.c["finals_without_command"] += 1
        self._published([*(decision.interrupted or ()),
                          *learner.finish_episode(self.receipt[i])], i)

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


def _ambiguous_groups(kinds: list, index: list, keys: list,
                      decisive) -> dict[int, tuple[int, int, int]]:
    """The decisive observations and the echoes within ``AMBIGUITY_S`` around them: first
    position → (observation position, end, the observation's place in the recorded order)."""
    n = len(kinds)
    margin = round(AMBIGUITY_S * NS)
    plans: dict[int, tuple[int, int, int]] = {}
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
    return plans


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
    plans = _ambiguous_groups(kinds, index, keys, exp.decisive if f.delay_aware else {})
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
