"""The hybrid study of docs/RESULTS.md ("A hybrid learner"): pack runs, recompute the table.

    python docs/results/hybrid/hybrid_table.py pack OUT/fig7.csv OUT/fig7.json PROTOCOL
        -> docs/results/hybrid/hybrid_PROTOCOL.npz (each run's mean return per 100 episodes,
           its seed, steps and tile census; the CSV itself is not committed)
    python docs/results/hybrid/hybrid_table.py pack OUT/fig7.csv OUT/fig7.json hold --name probe_a
        -> docs/results/hybrid/hybrid_probe_a.npz (an exploratory probe: summarised, not tested)
    python docs/results/hybrid/hybrid_table.py table [--png FILE]
        -> the markdown tables of RESULTS.md and a JSON summary (hybrid_table.json), from the
           committed .npz files only (the first hybrid's study, 2026-12-18)
    python docs/results/hybrid/hybrid_table.py pack OUT/fig7.csv OUT/fig7.json hold --name 2_hold
    python docs/results/hybrid/hybrid_table.py table --study hybrid_2 [--png FILE]
        -> the same for the redesigned hybrid's study (2026-12-24): hybrid_2_{hold,absorbing}.npz,
           hybrid_2_table.json

Metrics (the design in RESULTS.md): AUC = a run's mean return over all its episodes; final =
its mean over the last 10 %; episodes to 0 = the first block end at which the trailing
500-episode mean of an arm's mean curve is >= 0 (100-episode resolution). Differences and
ratios of arm means with 95 % percentile bootstrap CIs (10,000 resamples of runs within each
arm, seed 0); Welch's t-test, Holm-corrected over every test of the protocols present.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

HERE = Path(__file__).resolve().parent
BLOCK = 100  # episodes per stored point
SMOOTH_BLOCKS = 5  # 500-episode window for "episodes to 0"
RESAMPLES = 10_000
HYB, DS, AUG = "dSARSA(0.92)+hyb", "dSARSA(0.92)", "SARSA(0.92)+aug"
ARMS = (HYB, DS, AUG)


def pack(csv_path: Path, json_path: Path, protocol: str, name: str | None = None) -> Path:
    meta = json.loads(json_path.read_text())
    returns: dict[tuple[str, int], dict[int, float]] = {}
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            returns.setdefault((row["method"], int(row["run"])), {})[int(row["episode"])] = \
                float(row["return"])
    out = {}
    for method in ARMS:
        runs = sorted(r for (m, r) in returns if m == method)
        if not runs:
            continue
        curves = []
        for r in runs:
            ep = returns[(method, r)]
            n = len(ep)
            if sorted(ep) != list(range(1, n + 1)) or n % BLOCK:
                raise SystemExit(f"{method} run {r}: episodes are not 1..{n} in whole blocks")
            curves.append(np.array([ep[e] for e in range(1, n + 1)]).reshape(-1, BLOCK)
                          .mean(axis=1))
        info = {j["run"]: j for j in meta["runs"] if j["method"] == method}
        key = method.replace("(", "_").replace(")", "").replace("+", "_").replace(".", "")
        out[f"{key}__blocks"] = np.array(curves)
        out[f"{key}__seed"] = np.array([info[r]["seed"] for r in runs], dtype=np.int64)
        out[f"{key}__steps"] = np.array([info[r]["agent_steps"] for r in runs], dtype=np.int64)
        out[f"{key}__collision_rate"] = np.array([info[r]["tiles"]["collision_rate"]
                                                  for r in runs])
        out[f"{key}__distinct_tiles"] = np.array([info[r]["tiles"]["distinct_tiles"]
                                                  for r in runs], dtype=np.int64)
    cfg = meta["config"]
    dest = HERE / f"hybrid_{name or protocol}.npz"
    np.savez_compressed(dest, protocol=protocol, block=BLOCK, date=meta["date"],
                        complete=bool(meta["complete"]), alpha=cfg["alphas"],
                        table_size=cfg["table_size"], base_seed=cfg["seed"], **out)
    return dest


def _key(method: str) -> str:
    return method.replace("(", "_").replace(")", "").replace("+", "_").replace(".", "")


def load(protocol: str, study: str = "hybrid") -> dict[str, np.ndarray] | None:
    return load_file(HERE / f"{study}_{protocol}.npz")


def load_file(path: Path) -> dict[str, np.ndarray] | None:
    if not path.exists():
        return None
    z = np.load(path)
    return {m: z[f"{_key(m)}__blocks"] for m in ARMS if f"{_key(m)}__blocks" in z}


def auc(blocks: np.ndarray) -> np.ndarray:
    return blocks.mean(axis=1)


def final(blocks: np.ndarray) -> np.ndarray:
    return blocks[:, -max(1, blocks.shape[1] // 10):].mean(axis=1)


def episodes_to_zero(blocks: np.ndarray) -> float:
    mean = blocks.mean(axis=0)
    smooth = np.convolve(mean, np.ones(SMOOTH_BLOCKS) / SMOOTH_BLOCKS, mode="valid")
    hit = np.flatnonzero(smooth >= 0)
    return float((hit[0] + SMOOTH_BLOCKS) * BLOCK) if hit.size else math.inf


def _resample(rng, blocks: np.ndarray) -> np.ndarray:
    return blocks[rng.integers(0, blocks.shape[0], blocks.shape[0])]


def bootstrap(a: np.ndarray, b: np.ndarray, statistic, seed: int = 0) -> np.ndarray:
    """``statistic(a*, b*)`` over resamples of runs (rows) within each arm."""
    rng = np.random.default_rng(seed)
    return np.array([statistic(_resample(rng, a), _resample(rng, b))
                     for _ in range(RESAMPLES)])


def ci(samples: np.ndarray) -> list[float]:
    finite = samples[np.isfinite(samples)]
    if finite.size < samples.size * 0.975:
        return [float(np.percentile(finite, 2.5)) if finite.size else math.nan, math.inf]
    return [float(np.percentile(samples, 2.5)), float(np.percentile(samples, 97.5))]


def holm(pvalues: list[float]) -> list[float]:
    pvalues = [1.0 if math.isnan(p) else p for p in pvalues]  # no variance: no evidence
    order = np.argsort(pvalues)
    m = len(pvalues)
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted.tolist()


def analyse(protocol: str, arms: dict[str, np.ndarray]) -> dict:
    res: dict = {"protocol": protocol, "runs": {m: int(b.shape[0]) for m, b in arms.items()},
                 "episodes": int(arms[HYB].shape[1] * BLOCK), "arms": {}, "tests": []}
    for m, b in arms.items():
        res["arms"][m] = {"auc_mean": float(auc(b).mean()), "auc_sd": float(auc(b).std(ddof=1)),
                          "final_mean": float(final(b).mean()),
                          "final_sd": float(final(b).std(ddof=1)),
                          "episodes_to_0": episodes_to_zero(b)}
    for metric, fn in (("auc", auc), ("final", final)):
        for other in (DS, AUG):
            a, b = fn(arms[HYB]), fn(arms[other])
            boot = bootstrap(arms[HYB], arms[other],
                             lambda x, y, fn=fn: fn(x).mean() - fn(y).mean())
            t = stats.ttest_ind(a, b, equal_var=False)
            res["tests"].append({"metric": metric, "vs": other,
                                 "difference": float(a.mean() - b.mean()), "ci95": ci(boot),
                                 "t": float(t.statistic), "p": float(t.pvalue)})
    ratio_t0 = bootstrap(arms[HYB], arms[DS],
                         lambda x, y: episodes_to_zero(x) / episodes_to_zero(y))
    res["episodes_to_0_ratio_vs_dsarsa"] = {
        "ratio": res["arms"][HYB]["episodes_to_0"] / res["arms"][DS]["episodes_to_0"],
        "ci95": ci(ratio_t0)}
    ratio_final = bootstrap(arms[HYB], arms[AUG], lambda x, y: final(x).mean() / final(y).mean())
    res["final_ratio_vs_augmented"] = {
        "ratio": res["arms"][HYB]["final_mean"] / res["arms"][AUG]["final_mean"],
        "ci95": ci(ratio_final)}
    return res


def _fmt(x: float, nd: int = 1) -> str:
    if math.isnan(x):
        return "n/a"
    return "never" if math.isinf(x) else f"{x:,.{nd}f}"


def markdown(results: list[dict]) -> str:
    lines = []
    for r in results:
        lines += [f"`{r['protocol']}`, {r['episodes']:,} episodes, runs per arm "
                  + ", ".join(f"{m} {n}" for m, n in r["runs"].items()) + ":", "",
                  "| arm | AUC (mean return, all episodes) | final (last 10 %) | episodes to 0 |",
                  "|---|---|---|---|"]
        for m, a in r["arms"].items():
            lines.append(f"| {m} | {a['auc_mean']:.1f} ± {a['auc_sd']:.1f} | "
                         f"{a['final_mean']:.1f} ± {a['final_sd']:.1f} | "
                         f"{_fmt(a['episodes_to_0'], 0)} |")
        lines += ["", "| hybrid − | metric | difference [95 % bootstrap CI] | Welch t | p | "
                  "p (Holm) |", "|---|---|---|---|---|---|"]
        for t in r["tests"]:
            lo, hi = t["ci95"]
            lines.append(f"| {t['vs']} | {t['metric']} | {t['difference']:+.1f} "
                         f"[{lo:+.1f}, {hi:+.1f}] | {t['t']:.2f} | {t['p']:.2g} | "
                         f"{t['p_holm']:.2g} |")
        e, f = r["episodes_to_0_ratio_vs_dsarsa"], r["final_ratio_vs_augmented"]
        lines += ["", f"Episodes to 0, hybrid / dSARSA(λ): {_fmt(e['ratio'], 2)} "
                  f"[{_fmt(e['ci95'][0], 2)}, {_fmt(e['ci95'][1], 2)}] (goal ≤ 1.2). "
                  f"Final, hybrid / augmented: {f['ratio']:.2f} "
                  f"[{f['ci95'][0]:.2f}, {f['ci95'][1]:.2f}]"
                  + (" (goal under `hold`: ≥ 0.95)." if r["protocol"] == "hold" else "."), ""]
    return "\n".join(lines)


def figure(results: list[tuple[str, dict]], path: Path, table_size: int = 2**22) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(6.5 * len(results), 4.2), squeeze=False)
    for ax, (protocol, arms) in zip(axes[0], results, strict=True):
        for m, b in arms.items():
            x = (np.arange(b.shape[1]) + 1) * BLOCK
            mean = b.mean(axis=0)
            half = 1.96 * b.std(axis=0, ddof=1) / math.sqrt(b.shape[0])
            k = np.ones(SMOOTH_BLOCKS) / SMOOTH_BLOCKS
            sm = np.convolve(mean, k, mode="valid")
            sh = np.convolve(half, k, mode="valid")
            xs = x[SMOOTH_BLOCKS - 1:]
            ax.plot(xs, sm, label=f"{m} ({b.shape[0]} runs)")
            ax.fill_between(xs, sm - sh, sm + sh, alpha=0.2)
        ax.axhline(0, color="grey", lw=0.5)
        ax.set_title(f"τ_d = 0.74, goal {protocol}, 2^{int(math.log2(table_size))} weights "
                     "(500-episode mean, 95 % band)", fontsize=9)
        ax.set_xlabel("episode")
        ax.set_ylabel("return")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    pk = sub.add_parser("pack")
    pk.add_argument("csv", type=Path)
    pk.add_argument("json", type=Path)
    pk.add_argument("protocol", choices=("hold", "absorbing"))
    pk.add_argument("--name", help="output stem instead of the protocol (probes)")
    tb = sub.add_parser("table")
    tb.add_argument("--png", type=Path)
    tb.add_argument("--study", default="hybrid",
                    help="file stem: hybrid (the first design, default) or hybrid_2 (the redesign)")
    args = p.parse_args()
    if args.cmd == "pack":
        print(pack(args.csv, args.json, args.protocol, args.name))
        return
    present = [(proto, arms) for proto in ("hold", "absorbing")
               if (arms := load(proto, args.study)) is not None and all(m in arms for m in ARMS)]
    results = [analyse(proto, arms) for proto, arms in present]
    tests = [t for r in results for t in r["tests"]]
    for t, adj in zip(tests, holm([t["p"] for t in tests]), strict=True):
        t["p_holm"] = adj
    probes = []
    for path in sorted(HERE.glob("hybrid_probe_*.npz") if args.study == "hybrid" else []):
        z = np.load(path)
        for m, b in load_file(path).items():
            probes.append({"probe": path.stem, "protocol": str(z["protocol"]), "method": m,
                           "alpha": z["alpha"].tolist(), "table_size": int(z["table_size"]),
                           "runs": int(b.shape[0]), "auc": auc(b).tolist(),
                           "final": final(b).tolist(), "episodes_to_0": episodes_to_zero(b)})
    print(markdown(results))
    if probes:
        print("| probe | method | α | table | runs | AUC | final | episodes to 0 |")
        print("|---|---|---|---|---|---|---|---|")
        for pr in probes:
            a, f = np.array(pr["auc"]), np.array(pr["final"])
            print(f"| {pr['probe']} ({pr['protocol']}) | {pr['method']} | {pr['alpha']} | "
                  f"2^{int(math.log2(pr['table_size']))} | {pr['runs']} | "
                  f"{a.mean():.1f} ± {a.std(ddof=1):.1f} | {f.mean():.1f} ± {f.std(ddof=1):.1f} | "
                  f"{_fmt(pr['episodes_to_0'], 0)} |")
    (HERE / f"{args.study}_table.json").write_text(
        json.dumps({"comparisons": results, "probes": probes}, indent=1) + "\n")
    if args.png:
        figure(present, args.png, int(np.load(HERE / f"{args.study}_{present[0][0]}.npz")
                                      ["table_size"]))


if __name__ == "__main__":
    main()
