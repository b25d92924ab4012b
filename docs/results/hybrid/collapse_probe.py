"""Why the hybrid learns and unlearns (issue 30, item 2): a probe that records, per block of
episodes, what the learner's Q does while it learns.

A probe run is one learning run of ``core.runs.arm.run_arm`` cut into blocks of ``--block``
episodes: each block is one ``run_arm`` call that continues the same Q (weights; traces are
cleared at every episode start anyway, so only the random streams differ from one uncut run:
block ``b`` draws its start states and exploration from seed ``1000·seed + b``). Each block's
every step is traced (``trace_steps``), and its tiles are counted (``count_tiles``). Before the
block the probe copies the weights (``w0``, the Q the block starts with); after it, it measures
on ``--sample`` of the block's episodes (every step but the last of each):

* ``ret``: the block's mean return (all its episodes);
* ``w_l2``, ``w_max``: the weights' Euclidean norm and largest magnitude after the block;
* ``td_abs``, ``td_mean``: mean |δ| and mean δ of ``w0`` on the sampled transitions,
  ``δ = r + γ·Q(i', a') − Q(i, a)`` with the update's coding (the measured â; eq. 8's error of
  the Q the block starts with, not the per-update errors the run made);
* ``q_mean``: mean Q(i, a) of the sampled pairs (``w0``);
* ``spread_m``, ``spread_r``: the hybrid's two codings' share of the policy's scores: per
  sampled state the range (max − min over the 25 grid actions) of the memoryless half's scores
  and of the augmented half's, averaged (0 for a non-hybrid; the ``previous`` coding's
  memoryless half is the same for every action: 0);
* ``m_decides``: the share of sampled states whose greedy action (the sum's argmax) is not the
  augmented half's own argmax: the memoryless half changed the decision;
* ``churn``: the share of sampled states whose greedy action after the block differs from
  before it (how much the policy moved in one block);
* ``pred_wrong``: the share of sampled steps whose *predicted* effective action (the one the
  hybrid's scores read, eq. 9 at the nominal τ) falls in other tiles than the *measured* one
  its update writes (the hybrid with the â coding only; else 0);
* ``new_tiles``: tiles the block's updates touched that no earlier block had (both codings'
  for the hybrid), ``tiles``: distinct tiles touched so far.

Usage (what docs/RESULTS.md ran, ``nice -n 19``):

    python docs/results/hybrid/collapse_probe.py run --runs 1 --sample 12 \
        --out docs/results/hybrid/collapse_probe.npz
    python docs/results/hybrid/collapse_probe.py run --runs 1 --sample 12 --seed 302 \
        --cells 'dSARSA(0.92)+hyb@0.24' 'dSARSA(0.92)@0.24' 'dSARSA(0.92)@0.5' \
        'SARSA(0.92)+aug@0.24' --out docs/results/hybrid/collapse_probe_302.npz
    python docs/results/hybrid/collapse_probe.py table docs/results/hybrid/collapse_probe*.npz \
        --png docs/results/hybrid/collapse_probe.png --json docs/results/hybrid/collapse_probe.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from delay_rl_ros.core.envs.two_link_arm import DEFAULT_H, torque_grid
from delay_rl_ros.core.learning.agents import Method
from delay_rl_ros.core.learning.q_functions import HybridTileQ
from delay_rl_ros.core.runs.arm import paper_arm_q, run_arm
from delay_rl_ros.core.timing.effective_action import split_delay

GAMMA = 0.98
STEPS = 60  # 3 s episodes at h = 0.05 s
METRICS = ("ret", "w_l2", "w_max", "td_abs", "td_mean", "q_mean", "spread_m", "spread_r",
           "m_decides", "churn", "pred_wrong", "new_tiles", "tiles")
#: (method, τ_d) cells the committed probe ran, with its runs per cell
DEFAULT_CELLS = ("dSARSA(0.92)+hyb@0.24", "dSARSA(0.92)+hyb-prev@0.24",
                 "dSARSA(0.92)+hyb@0.74", "dSARSA(0.92)@0.24", "dSARSA(0.92)@0.5",
                 "SARSA(0.92)+aug@0.24", "SARSA(0.92)+aug@0.5")


def measured_effective(prev: np.ndarray, a: np.ndarray, k: int, d: float, h: float) -> np.ndarray:
    """â_k as ``arm_run``'s ``measured`` mode computes it for a constant delay ``d`` < h (the
    same floating-point operations in the same order): ``a_{k−1}`` acts on ``[t_k, t_k + d)``,
    ``a_k`` on ``[t_k + d, t_{k+1})``."""
    t0 = 0.0 if k == 0 else k * h
    t1 = t0 + h
    eff = np.zeros(2)
    start = t0
    end = max(start, t0 + d)
    if end > start:
        eff += prev * (end - start) / h
        start = end
    eff += a * (t1 - start) / h
    return eff


class Scorer:
    """The learner's scores and pair values at its coding, for any weights in ``q``."""

    def __init__(self, method: Method, q, delay: float) -> None:
        self.m, self.q = method, q
        self.hybrid = isinstance(q, HybridTileQ)
        n = math.floor(delay / DEFAULT_H + 1e-9)  # arm_run's nominal split of its delay
        f = delay / DEFAULT_H - n
        self.f_nom = 0.0 if f < 1e-9 else f

    def scores(self, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sum, augmented half) of the policy's scores at ``i`` (a non-hybrid: Q twice)."""
        if self.hybrid:
            return self.q.grid_values(i), self.q.augmented.grid_values(i)
        v = self.q.grid_values(i)
        return v, v

    def pair(self, i, a, eff) -> float:
        """Q of the pair the update codes (the measured â where the coding uses â)."""
        if self.hybrid:
            return self.q.value(i, a, effective=eff)
        if self.m.delay_aware:
            return self.q.value(i, eff)
        return self.q.value(i, a)

    def predicted_wrong(self, i, a, eff) -> bool:
        """Do the predicted effective action (the hybrid's scores, eq. 9 at ``arm_run``'s nominal
        fraction, the same operations) and the measured one fall in different tiles? (Only the
        hybrid with the â coding predicts one.)"""
        if self.hybrid and not self.m.previous:
            mem = self.q.memoryless
            pred = self.f_nom * i[4:6] + (1.0 - self.f_nom) * a
            return not np.array_equal(mem.features(i[:4], pred), mem.features(i[:4], eff))
        return False


def probe_run(method: str, tau: float, seed: int, episodes: int, block: int, sample: int,
              table_size: int) -> dict[str, np.ndarray]:
    m = Method.parse(method)
    aug_m = max(1, math.ceil(tau - 1e-12)) if m.hybrid else (
        math.ceil(tau - 1e-12) if m.augmented else 0)
    q = paper_arm_q(aug_m, table_size=table_size, hybrid=m.hybrid, delay_steps=tau,
                    previous=m.previous)
    n, f = split_delay(tau)
    d = (n + f) * DEFAULT_H  # the delay run_arm gives arm_run
    sc = Scorer(m, q, d)
    grid = torque_grid()
    rng = np.random.default_rng(seed)
    seen = np.zeros(0, dtype=np.int64)
    n_blocks = episodes // block
    out = {k: np.zeros(n_blocks) for k in METRICS}
    for b in range(n_blocks):
        w0 = q.weights.copy()
        info: dict = {}
        returns, _, _ = run_arm(m, delay_steps=tau, n_episodes=block, seed=1000 * seed + b,
                                q=q, table_size=table_size, goal_protocol="hold",
                                count_tiles=True, trace_steps=block * STEPS, info=info)
        w1 = q.weights.copy()
        ids = info["tile_ids"]
        new = np.setdiff1d(ids, seen, assume_unique=True)
        seen = np.union1d(seen, new)
        out["ret"][b] = returns.mean()
        out["w_l2"][b] = float(np.linalg.norm(w1))
        out["w_max"][b] = float(np.abs(w1).max())
        out["new_tiles"][b] = new.size
        out["tiles"][b] = seen.size
        trace, starts = info["trace"], info["start_states"]
        eps = rng.choice(block, size=min(sample, block), replace=False)
        q.weights[:] = w0
        rows = []
        for ep in eps:
            tr = trace[trace[:, 0] == ep]
            x = starts[ep].copy()
            prev = np.zeros(2)
            pairs = []
            for k in range(tr.shape[0]):
                a = grid[int(tr[k, 2])]
                i = np.concatenate([x, prev]) if aug_m else x.copy()
                eff = measured_effective(prev, a, k, d, DEFAULT_H)
                pairs.append((i, a, eff, tr[k, 7]))
                x, prev = tr[k, 3:7].copy(), a
            for k, (i, a, eff, r) in enumerate(pairs):
                total, aug = sc.scores(i)
                mem = total - aug
                qk = sc.pair(i, a, eff)
                delta = math.nan
                if k + 1 < len(pairs):
                    i1, a1, eff1, _ = pairs[k + 1]
                    delta = r + GAMMA * sc.pair(i1, a1, eff1) - qk
                rows.append((i, delta, qk, np.ptp(mem) if sc.hybrid else 0.0,
                             np.ptp(aug) if sc.hybrid else 0.0,
                             int(np.argmax(total)) != int(np.argmax(aug)),
                             int(np.argmax(total)), sc.predicted_wrong(i, a, eff)))
        deltas = np.array([r[1] for r in rows])
        deltas = deltas[np.isfinite(deltas)]
        out["td_abs"][b] = np.abs(deltas).mean()
        out["td_mean"][b] = deltas.mean()
        out["q_mean"][b] = np.mean([r[2] for r in rows])
        out["spread_m"][b] = np.mean([r[3] for r in rows])
        out["spread_r"][b] = np.mean([r[4] for r in rows])
        out["m_decides"][b] = np.mean([r[5] for r in rows])
        out["pred_wrong"][b] = np.mean([r[7] for r in rows])
        q.weights[:] = w1
        out["churn"][b] = np.mean([int(np.argmax(sc.scores(r[0])[0])) != r[6] for r in rows])
    return out


def cmd_run(args) -> int:
    cells = [c.split("@") for c in args.cells]
    runs = {k: [] for k in METRICS}
    meta = {"method": [], "tau": [], "seed": [], "seconds": []}
    for method, tau in cells:
        for r in range(args.runs):
            seed = args.seed + r
            t = time.perf_counter()
            res = probe_run(method, float(tau), seed, args.episodes, args.block, args.sample,
                            args.table_size)
            dt = time.perf_counter() - t
            for k in METRICS:
                runs[k].append(res[k])
            meta["method"].append(method)
            meta["tau"].append(float(tau))
            meta["seed"].append(seed)
            meta["seconds"].append(dt)
            print(f"{method} τ_d={tau} seed {seed}: {dt:.0f} s, block returns "
                  + " ".join(f"{v:.0f}" for v in res["ret"]), flush=True)
    np.savez_compressed(args.out, **{k: np.array(v) for k, v in runs.items()},
                        method=np.array(meta["method"]), tau=np.array(meta["tau"]),
                        seed=np.array(meta["seed"]), seconds=np.array(meta["seconds"]),
                        settings=json.dumps({"episodes": args.episodes, "block": args.block,
                                             "sample": args.sample,
                                             "table_size": args.table_size, "alpha": 0.4,
                                             "gamma": GAMMA, "epsilon": 0.05,
                                             "goal": "hold"}))
    print(f"wrote {args.out}")
    return 0


def collapse_blocks(ret: np.ndarray, high: float = 100.0, low: float = -40.0) -> np.ndarray:
    """Blocks below ``low`` after an earlier block above ``high`` (the issue's 'unlearned')."""
    above = np.maximum.accumulate(ret > high)
    return np.concatenate([[False], above[:-1]]) & (ret < low)


def load(paths) -> dict[str, np.ndarray]:
    """One or more probe files, their runs pooled (the settings of the first)."""
    parts = [np.load(p) for p in paths]
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0].files if k != "settings"}
    out["settings"] = parts[0]["settings"]
    return out


def summarize(paths) -> dict:
    """Per cell: the metrics' means over the blocks of its runs: all blocks, the blocks from a
    run's first block above 100 on ('since_learned', with their maximum), blocks above 100
    ('learned'), 'collapsed' ones (below −40 after a block above 100) and the last block."""
    d = load(paths)
    out = {"settings": json.loads(str(d["settings"])), "cells": []}
    keys = sorted({(str(m), float(t)) for m, t in zip(d["method"], d["tau"], strict=True)},
                  key=lambda c: (c[1], c[0]))
    for method, tau in keys:
        sel = (d["method"] == method) & (d["tau"] == tau)
        ret = d["ret"][sel]
        col = np.array([collapse_blocks(r) for r in ret])
        good = ret > 100
        cell = {"method": method, "tau": tau, "runs": int(sel.sum()),
                "seeds": d["seed"][sel].tolist(), "blocks": int(ret.size),
                "collapsed_blocks": int(col.sum()), "learned_blocks": int(good.sum()),
                "final_block_returns": ret[:, -1].round(1).tolist(), "metrics": {}}
        since = np.maximum.accumulate(good, axis=1)  # from a run's first block above 100 on
        cell["blocks_since_learned"] = int(since.sum())
        for k in METRICS:
            v = d[k][sel]
            cell["metrics"][k] = {
                "all": float(np.mean(v)),
                "since_learned": float(np.mean(v[since])) if since.any() else None,
                "max_since_learned": float(np.max(v[since])) if since.any() else None,
                "learned": float(np.mean(v[good])) if good.any() else None,
                "collapsed": float(np.mean(v[col])) if col.any() else None,
                "last": float(np.mean(v[:, -1]))}
        out["cells"].append(cell)
    return out


def cmd_table(args) -> int:
    s = summarize(args.npz)
    show = ("ret", "td_abs", "td_mean", "q_mean", "spread_m", "spread_r", "m_decides",
            "churn", "pred_wrong", "w_max", "new_tiles")
    print("| cell | runs | blocks learned / collapsed | " + " | ".join(show) + " |")
    for c in s["cells"]:
        for part in ("all", "since_learned", "max_since_learned", "learned", "collapsed"):
            vals = [c["metrics"][k][part] for k in show]
            if all(v is None for v in vals):
                continue
            print(f"| {c['method']} τ_d {c['tau']:g} ({part}) | {c['runs']} | "
                  f"{c['learned_blocks']} / {c['collapsed_blocks']} | "
                  + " | ".join("–" if v is None else f"{v:.3g}" for v in vals) + " |")
    if args.json:
        Path(args.json).write_text(json.dumps(s, indent=1) + "\n")
    if args.png:
        _plot(args.npz, args.png)
    return 0


def _plot(npz, png: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = load(npz)
    block = json.loads(str(d["settings"]))["block"]
    panels = ("ret", "td_abs", "spread_m", "m_decides", "churn", "new_tiles")
    cells = sorted({(str(m), float(t)) for m, t in zip(d["method"], d["tau"], strict=True)},
                   key=lambda c: (c[1], c[0]))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.2 * len(panels)), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ci, (method, tau) in enumerate(cells):
        sel = np.flatnonzero((d["method"] == method) & (d["tau"] == tau))
        for j, idx in enumerate(sel):
            x = (np.arange(d["ret"].shape[1]) + 1) * block
            for ax, k in zip(axes, panels, strict=True):
                ax.plot(x, d[k][idx], color=colors[ci % len(colors)], lw=1,
                        ls="-" if j == 0 else "--",
                        label=f"{method} τ_d {tau:g}" if j == 0 else None)
    for ax, k in zip(axes, panels, strict=True):
        ax.set_ylabel(k)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    axes[-1].set_xlabel("episode (block end)")
    fig.suptitle("Per-block probe of the hybrids and the two learners (hold, 2^22)")
    fig.tight_layout()
    fig.savefig(png, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--cells", nargs="+", default=list(DEFAULT_CELLS),
                   help="method@τ_d cells (default: the committed probe's)")
    r.add_argument("--runs", type=int, default=2)
    r.add_argument("--seed", type=int, default=301)
    r.add_argument("--episodes", type=int, default=6000)
    r.add_argument("--block", type=int, default=250)
    r.add_argument("--sample", type=int, default=20, help="episodes measured per block")
    r.add_argument("--table-size", type=int, default=2**22)
    r.add_argument("--out", type=Path, required=True)
    t = sub.add_parser("table")
    t.add_argument("npz", type=Path, nargs="+", help="probe files (runs pooled)")
    t.add_argument("--png")
    t.add_argument("--json")
    args = ap.parse_args(argv)
    return cmd_run(args) if args.cmd == "run" else cmd_table(args)


if __name__ == "__main__":
    sys.exit(main())
