"""Every table and figure of docs/RESULTS.md from the committed per-run data (issue 20).

``delay-rl experiment recompute docs/results/runs --out DIR`` reads the manifest
(``docs/results/runs/manifest.json``: one entry per RESULTS table or figure, naming its per-run
files, ``run_data``) and, for each entry with data, computes what RESULTS prints:

* the summary (``summary.summarize``): final mean ± sd, 95 % CI, diverged runs, Welch's t-test
  between every pair of curves (arm figures with bands), plus Holm-adjusted p-values;
* arm figures: the block-wise Welch tests and the crossings of ``experiment compare``
  (``compare.compare_groups``) and the episode at which each smoothed mean curve first reaches
  a return of 0 ("≥ 0 at"), computed on the 100-episode block means (see ``block_compare``);
* the hash-table census per curve (mean ± sd over runs), where the runs counted it;
* the figure (``plots.plot_figure``);
* where the entry names the committed summary it stands for (``summary``), whether the
  recomputed one equals it.

Entries without per-run data are listed as such: nothing is left out silently.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from delay_rl_ros.experiments import run_data
from delay_rl_ros.experiments.compare import compare_groups, format_comparison
from delay_rl_ros.experiments.plots import plot_figure
from delay_rl_ros.experiments.results import Group, labels
from delay_rl_ros.experiments.stats import holm, moving_average
from delay_rl_ros.experiments.summary import summarize

MANIFEST = "manifest.json"
DEFAULT_BLOCK = 2000  # episodes per Welch-test block (experiment compare's default)
DEFAULT_SMOOTH = 500  # episodes of the moving average for crossings and "≥ 0 at"
REL_TOLERANCE = 1e-9  # "equal" to a committed number: within this relative difference
REACH = 700  # claim (d): learning steps until the W-maze mean curve first reaches ≤ this


def load_manifest(path: Path) -> tuple[Path, list[dict], dict]:
    """(folder of the per-run files, entries, the rest: "elsewhere" = sections recomputed by
    other means, "paired" = paired comparisons of two entries) of a manifest file or of a
    folder holding one."""
    path = Path(path)
    if path.is_dir():
        path = path / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the manifest ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise ValueError(f"{path}: not a JSON manifest ({exc})") from None
    entries = manifest.get("entries") if isinstance(manifest, dict) else None
    if not isinstance(entries, list) or not all(
            isinstance(e, dict) and isinstance(e.get("id"), str)
            and isinstance(e.get("files", []), list) for e in entries):
        raise ValueError(f"{path}: expected {{\"entries\": [{{\"id\": ..., \"files\": [...]}}]}}")
    paired = manifest.get("paired", [])
    ids = {e["id"] for e in entries}
    for p in paired:
        if not (isinstance(p, dict) and p.get("a") in ids and p.get("b") in ids):
            raise ValueError(f"{path}: a 'paired' item needs entries 'a' and 'b' of the "
                             f"manifest, got {p!r}")
    return path.parent, entries, {"elsewhere": list(manifest.get("elsewhere", [])),
                                  "paired": paired}


def paired_differences(a: run_data.RunData, b: run_data.RunData) -> list[dict]:
    """Per method in both: final(a) − final(b) over the runs with the same seed (the goal and
    the table size are not part of a run's seed), mean ± sd and the paired t-test."""
    from scipy import stats as scipy_stats

    out = []
    for method in dict.fromkeys(a.runs["method"]):
        fa = {int(s): f for m, s, f in zip(a.runs["method"], a.runs["seed"], a.runs["final"],
                                           strict=True) if m == method and s >= 0}
        fb = {int(s): f for m, s, f in zip(b.runs["method"], b.runs["seed"], b.runs["final"],
                                           strict=True) if m == method and s >= 0}
        seeds = [s for s in fa if s in fb]
        if not seeds:
            continue
        d = np.array([fa[s] - fb[s] for s in seeds])
        row = {"method": str(method), "pairs": len(seeds), "mean": float(d.mean()),
               "sd": float(d.std(ddof=1)) if d.size > 1 else 0.0, "t": None, "p_value": None}
        if d.size > 1 and d.std() == 0.0:  # constant differences: as stats.welch_ttest
            row |= {"t": 0.0 if d[0] == 0 else math.copysign(math.inf, d[0]),
                    "p_value": 1.0 if d[0] == 0 else 0.0}
        elif d.size > 1:
            t = scipy_stats.ttest_rel([fa[s] for s in seeds], [fb[s] for s in seeds])
            row |= {"t": float(t.statistic), "p_value": float(t.pvalue)}
        out.append(row)
    return out


def _steps(option: str, episodes: int, block: int) -> int:
    if episodes % block:
        raise ValueError(f"{option} {episodes}: must be a multiple of the per-run data's "
                         f"{block}-episode blocks")
    return episodes // block


def block_compare(groups: list[Group], block: int, smooth: int,
                  step: int = run_data.BLOCK_EPISODES) -> list[dict]:
    """``compare.compare_groups`` on curves of ``step``-episode block means.

    Exact (to rounding) where the full data would give the same: a Welch block of ``block``
    episodes is the mean of its ``block/step`` block means; the ``smooth``-episode trailing mean
    at a block's end is the mean of the last ``smooth/step`` block means. Crossings are found
    at block ends only, so an episode printed here is the end of the first block after the
    sign change (100-episode resolution: the full-data episode is usually up to 99 earlier), and
    the "keeps its sign for ``smooth`` episodes" rule is checked at block ends only: a block end
    inside a short sign excursion that the per-episode rule rejects can put the printed
    crossing before the full-data one, or add crossings (2026-12-24 re-runs: 17,800 for
    17,868; 22,000, 22,500, 23,000 for 21,972).
    """
    b, s = _steps("--block", block, step), _steps("--smooth", smooth, step)
    out = compare_groups(groups, b, s)
    x = groups[0].x
    for c in out:
        c["smooth"] = smooth
        c["crossings"] = [int(x[i - 1]) for i in c["crossings"]]
        for row in c["blocks"]:
            lo, hi = row["episodes"]
            row["episodes"] = [(lo - 1) * step + 1, int(x[hi - 1])]
        c["resolution_episodes"] = step
    return out


def zero_at(group: Group, smooth: int, step: int = run_data.BLOCK_EPISODES) -> int | None:
    """First block end at which the ``smooth``-episode trailing mean of the mean curve ≥ 0."""
    mean = moving_average(group.curves, _steps("--smooth", smooth, step)).mean(axis=0)
    hit = np.flatnonzero(mean >= 0)
    return int(group.x[hit[0]]) if hit.size else None


def first_at_most(group: Group, level: float) -> int | None:
    """W-maze: the first evaluation (learning steps) at which the mean curve is ≤ ``level``."""
    hit = np.flatnonzero(group.curves.mean(axis=0) <= level)
    return int(group.x[hit[0]]) if hit.size else None


def census_table(data: run_data.RunData, groups: list[Group]) -> list[dict]:
    """Per curve: mean ± sd over its runs of each census field (runs that counted it)."""
    names = labels(groups)
    out = []
    for g in groups:
        idx = run_data.census_of(data, g)
        row: dict = {"label": names[g.key]}
        for f in run_data.CENSUS_FIELDS:
            v = data.census[f][idx]
            v = v[~np.isnan(v)]
            if v.size:
                row |= {"runs": int(v.size), f + "_mean": float(v.mean()),
                        f + "_sd": float(v.std(ddof=1)) if v.size > 1 else 0.0}
        if "runs" in row:
            out.append(row)
    return out


def _rel(a: float, b: float) -> float:
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def check_summary(summary: dict, reference: dict) -> dict:
    """How the recomputed summary compares with the committed one, number by number."""
    numbers = []  # (field, recomputed, committed)
    ref_groups = {g["label"]: g for g in reference.get("groups", [])}
    missing = [g["label"] for g in summary["groups"] if g["label"] not in ref_groups]
    for g in summary["groups"]:
        r = ref_groups.get(g["label"])
        if r is not None:
            numbers += [(k, g[k], r[k]) for k in ("runs", "final_mean", "final_sd",
                                                  "final_ci95", "diverged_runs") if k in r]
    ref_welch = {(w["a"], w["b"]): w for w in reference.get("welch", [])}
    for w in summary.get("welch", []):
        r = ref_welch.get((w["a"], w["b"]))
        if r is not None:
            numbers += [("welch_" + k, w[k], r[k]) for k in ("t", "df", "p_value")]
    diffs = [(k, _rel(float(a), float(b))) for k, a, b in numbers]
    worst = max((d for _, d in diffs), default=0.0)
    return {"numbers_compared": len(numbers), "equal_exactly": worst == 0.0 and not missing,
            "max_relative_difference": worst, "groups_not_in_reference": missing,
            "fields_not_equal_exactly": sorted({k for k, d in diffs if d > 0.0}),
            "equal": worst <= REL_TOLERANCE and not missing}


def _reference(base: Path, spec: str) -> dict:
    """``file.json`` (its "summary") or ``file.json#key`` (the "summary" of an entry in it)."""
    name, _, key = spec.partition("#")
    doc = json.loads((base / name).read_text())
    if key:
        doc = doc[key]
    return doc["summary"]


def recompute_entry(entry: dict, base: Path, out: Path) -> tuple[str, dict]:
    """Text and JSON of one manifest entry with per-run data; writes ``out/<id>.png``."""
    data = run_data.join([run_data.load(base / f) for f in entry["files"]])
    groups = run_data.groups(data)
    title = entry.get("title", entry["id"])
    text, summary = summarize(data.figure, groups)
    if summary.get("welch"):
        adjusted = holm([w["p_value"] for w in summary["welch"]])
        for w, p in zip(summary["welch"], adjusted, strict=True):
            w["p_holm"] = p
    result: dict = {"id": entry["id"], "results": entry.get("results"), "files": entry["files"],
                    "figure": data.figure, "runs": len(data), "summary": summary}
    lines = [f"== {entry['id']}: {title} ({len(data)} runs; {', '.join(entry['files'])})",
             text]
    if summary.get("welch"):
        lines.append("  Holm-adjusted over these tests: " + ", ".join(
            f"{w['a']} vs {w['b']}: p = {w['p_holm']:.3g}" for w in summary["welch"]))
    if data.figure == "4":
        _reach_section(entry, groups, result, lines)
    if data.kind == "arm":
        _arm_section(entry, data, groups, result, lines)
    if data.figure == "equalize":
        _equalize_section(entry, base, data, result, lines)
    if entry.get("summary"):
        _summary_check(entry, base, summary, result, lines)
    png = out / f"{entry['id']}.png"
    step = run_data.BLOCK_EPISODES if data.kind == "arm" else 1
    plot_smooth = _steps("plot_smooth", int(entry.get("plot_smooth", step)), step)
    plot_figure(data.figure, groups, png, f"{title} (recomputed from per-run data)",
                plot_smooth, episodes_per_point=step)
    result["png"] = png.name
    lines.append(f"  wrote {png}")
    return "\n".join(lines), result


def _reach_section(entry: dict, groups, result: dict, lines: list[str]) -> None:
    """Fig. 4: learning steps until each mean curve first reaches the entry's ``reach``."""
    reach = float(entry.get("reach", REACH))
    result["first_at_most"] = {"level": reach, "steps": {
        labels(groups)[g.key]: first_at_most(g, reach) for g in groups}}
    lines.append(f"  learning steps until the mean curve first reaches ≤ {reach:g}: "
                 + ", ".join(f"{k}: {v}" for k, v in result["first_at_most"]["steps"].items()))


def _arm_section(entry: dict, data, groups, result: dict, lines: list[str]) -> None:
    """Arm runs: block tests and crossings, the smoothed curves' first zero, the census."""
    block = int(entry.get("block", DEFAULT_BLOCK))
    smooth = int(entry.get("smooth", DEFAULT_SMOOTH))
    comparisons = block_compare(groups, block, smooth)
    result["comparisons"] = comparisons
    result["zero_at"] = {labels(groups)[g.key]: zero_at(g, smooth) for g in groups}
    lines.append(format_comparison(
        f"block tests ({block} episodes) and crossings (from 100-episode block means; "
        "crossing episodes are block ends, ±100)", comparisons))
    lines.append(f"  smoothed ({smooth} episodes) mean curve first ≥ 0 at (block end): "
                 + ", ".join(f"{k}: {v}" for k, v in result["zero_at"].items()))
    census = census_table(data, groups)
    if census:
        result["census"] = census
        for c in census:
            lines.append(f"  census {c['label']}: {c['runs']} runs, distinct weights "
                         f"{c['distinct_weights_mean']:,.0f}, table fill "
                         f"{100 * c['table_fill_mean']:.1f} %, collision rate "
                         f"{100 * c['collision_rate_mean']:.1f} %")


def _equalize_section(entry: dict, base: Path, data, result: dict, lines: list[str]) -> None:
    """The equalizer study: delays, goal steps, paired tests; against its committed
    reference if the entry names one."""
    from delay_rl_ros.experiments.equalize import equalize_report

    text, eq = equalize_report(data)
    result["equalize"] = eq
    lines.append(text)
    if entry.get("equalize_reference"):
        name, _, key = entry["equalize_reference"].partition("#")
        committed = json.loads((base / name).read_text())["summary"][key]
        same = json.dumps(committed, sort_keys=True) == json.dumps(
            json.loads(json.dumps(eq)), sort_keys=True)
        result["equalize_check"] = {"reference": entry["equalize_reference"],
                                    "equal_exactly": same}
        lines.append(f"  against {entry['equalize_reference']}: "
                     f"{'equal exactly' if same else 'DIFFERENT'}")


def _summary_check(entry: dict, base: Path, summary: dict, result: dict,
                   lines: list[str]) -> None:
    """The recomputed summary against the committed one the entry names."""
    check = check_summary(summary, _reference(base, entry["summary"]))
    result["check"] = check | {"reference": entry["summary"]}
    verdict = ("equal exactly" if check["equal_exactly"] else
               f"equal to a relative {check['max_relative_difference']:.1e} (not exactly: "
               f"{', '.join(check['fields_not_equal_exactly'])})"
               if check["equal"] else
               f"DIFFERENT (largest relative difference "
               f"{check['max_relative_difference']:.3g})")
    lines.append(f"  against {entry['summary']}: {check['numbers_compared']} numbers, "
                 f"{verdict}")


def recompute(manifest: Path, out: Path, only: list[str] | None = None) -> tuple[str, dict]:
    """All entries of ``manifest`` (or those in ``only``): text, and ``out/recompute.json``."""
    base, entries, rest = load_manifest(manifest)
    elsewhere = rest["elsewhere"]
    if only:
        unknown = sorted(set(only) - {e["id"] for e in entries})
        if unknown:
            raise ValueError(f"--only: no manifest entry {', '.join(unknown)}")
        entries = [e for e in entries if e["id"] in only]
    out.mkdir(parents=True, exist_ok=True)
    texts, report, uncovered = [], {"manifest": str(manifest), "entries": []}, []
    for entry in entries:
        if not entry.get("files"):
            uncovered.append(entry)
            continue
        text, result = recompute_entry(entry, base, out)
        texts.append(text)
        report["entries"].append(result)
        (out / f"{entry['id']}.json").write_text(json.dumps(result, indent=1) + "\n")
    with_data = {e["id"]: e for e in entries if e.get("files")}
    report["paired"] = []
    for p in rest["paired"] if not only else []:
        if p["a"] not in with_data or p["b"] not in with_data:
            texts.append(f"paired {p['a']} − {p['b']}: not computable, no per-run data for "
                         f"{' and '.join(x for x in (p['a'], p['b']) if x not in with_data)}")
            continue
        rows = paired_differences(*(run_data.join([run_data.load(base / f) for f in
                                                   with_data[p[k]]["files"]]) for k in "ab"))
        report["paired"].append({"a": p["a"], "b": p["b"], "differences": rows})
        texts.append(f"paired final({p['a']}) − final({p['b']}), same seeds: " + "; ".join(
            f"{r['method']} {r['mean']:+.1f} ± {r['sd']:.1f} ({r['pairs']} pairs, p = "
            f"{r['p_value']:.2g})" if r["p_value"] is not None else
            f"{r['method']} {r['mean']:+.1f} ({r['pairs']} pair)" for r in rows))
    report["without_per_run_data"] = [{"id": e["id"], "results": e.get("results"),
                                       "note": e.get("note")} for e in uncovered]
    if uncovered:
        texts.append(f"no per-run data committed yet ({len(uncovered)} entries):")
        texts += [f"  {e['id']}: {e.get('results', '')}" for e in uncovered]
    report["elsewhere"] = elsewhere
    for e in elsewhere if not only else []:
        texts.append(f"recomputed elsewhere: {e.get('results')}: {e.get('data')}; "
                     f"{e.get('recompute')}")
    (out / "recompute.json").write_text(json.dumps(report, indent=1) + "\n")
    texts.append(f"wrote {out / 'recompute.json'}")
    return "\n".join(texts), report
