"""Per-run data (issue 20, item 1): the compact format, its converter, ``experiment recompute``.

Published numbers are recomputed from the committed per-run files (docs/results/runs/); the
format is checked on synthetic CSVs written by the runner's own row formatter; one quick arm
experiment checks that the runner writes the file and that recompute equals its summary.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from delay_rl_ros.cli.main import main
from delay_rl_ros.experiments import recompute, run_data
from delay_rl_ros.experiments.compare import compare_groups
from delay_rl_ros.experiments.results import final_arm, group_results, load_csv
from delay_rl_ros.experiments.runner import JobResult, csv_columns, format_rows
from delay_rl_ros.experiments.specs import Job
from delay_rl_ros.experiments.stats import moving_average

REPO = Path(__file__).resolve().parents[1]
RUNS = REPO / "docs" / "results" / "runs"
RESULTS_MD = REPO / "docs" / "RESULTS.md"


def run_cli(capsys, *args: str) -> tuple[int, str]:
    """``delay-rl experiment …`` in this process (no interpreter start): (exit code, stderr)."""
    capsys.readouterr()
    code = main(["experiment", *args])
    return code, capsys.readouterr().err


def write_arm_csv(path: Path, returns: dict[tuple[str, int], np.ndarray]) -> Path:
    """A fig7 CSV through the runner's row formatter: (method, run) -> returns per episode."""
    with open(path, "w") as f:
        f.write(",".join(csv_columns("7")) + "\n")
        for i, ((method, run), r) in enumerate(returns.items()):
            job = Job(index=i, kind="arm", method=method, lam=0.92, alpha=0.4, delay=0.74,
                      run=run, seed=100 + i, episodes=len(r),
                      effective="measured" if method.startswith("d") else "none")
            f.write(format_rows("7", job, JobResult(i, 0.0, returns=r)))
    return path


def synthetic(n: int = 1000, runs: int = 4) -> dict[tuple[str, int], np.ndarray]:
    """dSARSA rises through 0 at episode ≈ 500 (plus run noise), the other stays at 0.1."""
    rng = np.random.default_rng(3)
    e = np.arange(1, n + 1)
    out = {}
    for run in range(runs):
        out[("dSARSA(0.92)", run)] = (e - 500.5) / 250 + rng.normal(0, 0.3, n)
    for run in range(runs):
        out[("SARSA(0.92)+aug", run)] = 0.1 + rng.normal(0, 0.3, n)
    return out


def test_published_fig3_fig4_numbers_recompute_from_the_committed_runs(tmp_path):
    _, report = recompute.recompute(RUNS, tmp_path, only=["fig3", "fig4"])
    by_id = {e["id"]: e for e in report["entries"]}
    for fig in ("fig3", "fig4"):
        committed = json.loads((REPO / "docs" / "results" / f"{fig}.json").read_text())
        check = by_id[fig]["check"]
        assert check["equal"], check
        ours = by_id[fig]["summary"]["groups"]
        for a, b in zip(ours, committed["summary"]["groups"], strict=True):
            assert (a["final_mean"], a["final_sd"], a["runs"], a["diverged_runs"]) == \
                   (b["final_mean"], b["final_sd"], b["runs"], b["diverged_runs"])
        assert (tmp_path / f"{fig}.png").stat().st_size > 10_000
    cell = {(g["method"], g["alpha"]): g for g in by_id["fig3"]["summary"]["groups"]}
    # RESULTS.md, claims (a) and (c): 603 ± 38 vs 1545 ± 260 at α = 0.2; dQ(0.8) diverged
    # in 20 of 20 runs at α = 1, in none at α ≤ 0.5
    assert round(cell["dSARSA(0.8)", 0.2]["final_mean"]) == 603
    assert round(cell["dSARSA(0.8)", 0.2]["final_sd"]) == 38
    assert round(cell["SARSA(0.8)", 0.2]["final_mean"]) == 1545
    assert round(cell["SARSA(0.8)", 0.2]["final_sd"]) == 260
    assert cell["dQ(0.8)", 1.0]["diverged_runs"] == 20
    assert sum(cell["dQ(0.8)", a]["diverged_runs"] for a in (0.005, 0.5)) == 0
    # claim (d): steps until the mean curve first reaches ≤ 700
    steps = by_id["fig4"]["first_at_most"]["steps"]
    assert list(steps.values()) == [10_000, 20_000, 70_000, 80_000, 330_000]
    finals = [round(g["final_mean"]) for g in by_id["fig4"]["summary"]["groups"]]
    assert finals == [611, 570, 561, 580, 1545]


def _quoted(pattern: str, text: str) -> list[tuple[int, ...]]:
    """Every match of ``pattern`` in ``text``, its groups as episodes ("4,600" -> 4600)."""
    return [tuple(int(g.replace(",", "")) for g in m.groups())
            for m in re.finditer(pattern, text)]


def test_fig7_hold_crossings_in_results_md_recompute_from_the_committed_runs(tmp_path):
    """Issue 30, item 3: every episode RESULTS.md quotes for where Fig. 7's (hold) curves cross
    and first reach 0 is what ``experiment recompute`` gives from fig7_runs.npz (500-episode
    smoothing, the manifest's), and so are the 100-episode-smoothing values and the block-end
    differences its note on the replaced 4,100 / 2,250 / 3,032 cites."""
    _, report = recompute.recompute(RUNS, tmp_path, only=["fig7"])
    (entry,) = report["entries"]
    (comparison,) = entry["comparisons"]
    assert comparison["smooth"] == 500
    assert comparison["ahead_at_end"] == "SARSA(0.92)+aug"
    (crossing,) = comparison["crossings"]  # one sign change: augmented ahead from there on
    zero = (entry["zero_at"]["dSARSA(0.92)"], entry["zero_at"]["SARSA(0.92)+aug"])
    text = " ".join(RESULTS_MD.read_text().split())  # a line break is a space
    # the crossing: Recomputing the numbers, claim table, hold column, Fig. 7 section
    overtakes = _quoted(r"overtake[sn] (?:it |dSARSA\(λ\) )?at the block ending at "
                        r"(?:episode )?(\d[\d,]*)", text)
    assert overtakes == [(crossing,)] * 4, (overtakes, crossing)
    reach = _quoted(r"first reach 0 at the blocks ending at (\d[\d,]*) \(dSARSA\(λ\)\) "
                    r"and (\d[\d,]*) \(augmented\)", text)
    reach += _quoted(r"first reaches 0 by episode (\d[\d,]*), augmented SARSA\(λ\)'s by "
                     r"(\d[\d,]*)", text)
    assert reach == [zero] * 2, (reach, zero)
    # the note: the last block end before the crossing, and the 100-episode smoothing
    groups = run_data.groups(run_data.join([run_data.load(RUNS / "fig7_runs.npz")]))
    step = run_data.BLOCK_EPISODES
    before = _quoted(r"dSARSA\(λ\) is ahead at every block end from (\d[\d,]*) to "
                     r"(\d[\d,]*), by", text)
    assert before == [(500, crossing - step)]
    a, b = (moving_average(g.curves, 500 // step).mean(axis=0) for g in groups)
    x = groups[0].x
    lead = (x >= 500) & (x < crossing)
    assert (a - b)[lead].min() > 0 and ((a - b)[x >= crossing] < 0).all()
    assert f"by {(a - b)[x == crossing - step][0]:.1f} at {crossing - step:,}" in text
    (c100,) = recompute.block_compare(groups, 2000, 100)
    z100 = tuple(recompute.zero_at(g, 100) for g in groups)
    assert _quoted(r"the blocks give (\d[\d,]*) for the last crossing and (\d[\d,]*) and "
                   r"(\d[\d,]*) for the first reaches of 0", text) == [
        (c100["crossings"][-1], *z100)]
    d100 = groups[0].curves.mean(axis=0) - groups[1].curves.mean(axis=0)
    at = [np.flatnonzero(x == e)[0] for e in (4100, 4200)]
    assert (f"in the 100-episode (by {d100[at[0]]:.1f} and {d100[at[1]]:.1f}) and in the "
            f"500-episode trailing means ({(a - b)[at[0]]:.1f} and {(a - b)[at[1]]:.1f})") in text


def test_the_manifest_lists_every_entry_without_data():
    _, entries, rest = recompute.load_manifest(RUNS)
    elsewhere = rest["elsewhere"]
    for e in entries:
        for f in e["files"]:
            assert run_data.is_run_data(RUNS / f), f
        assert e["files"] or e.get("note"), e["id"]
        if e.get("summary"):
            name = e["summary"].partition("#")[0]
            assert (RUNS / name).is_file(), name
    assert elsewhere


def test_round_trip_is_exact_and_holds_no_pickle(tmp_path):
    returns = synthetic(n=1050)  # a last block of 50 episodes
    csv_path = write_arm_csv(tmp_path / "fig7.csv", returns)
    path, data = run_data.convert(csv_path)
    assert path == tmp_path / "fig7_runs.npz"
    with np.load(path, allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)
    back = run_data.load(path)
    assert back.settings == data.settings and back.figure == "7"
    for k, v in data.runs.items():
        np.testing.assert_array_equal(back.runs[k], v)
    np.testing.assert_array_equal(back.curves, data.curves)
    np.testing.assert_array_equal(back.x, np.r_[np.arange(100, 1001, 100), 1050])
    first = returns[("dSARSA(0.92)", 0)]
    assert back.runs["final"][0] == final_arm(first)  # exact, not from blocks
    np.testing.assert_allclose(back.curves[0, :10], first[:1000].reshape(10, 100).mean(axis=1),
                               rtol=0, atol=1e-12)
    assert back.curves[0, 10] == pytest.approx(first[1000:].mean(), abs=1e-12)
    assert list(back.runs["seed"]) == [-1] * 8  # no figN.json beside the CSV: unknown
    assert np.isnan(back.census["distinct_weights"]).all()


def test_block_compare_matches_the_full_data(tmp_path):
    csv_path = write_arm_csv(tmp_path / "fig7.csv", synthetic())
    _, data = run_data.convert(csv_path)
    _, pairs = load_csv(csv_path)
    full = compare_groups(group_results(pairs), block=200, smooth=100)[0]
    ours = recompute.block_compare(run_data.groups(data), block=200, smooth=100)[0]
    for a, b in zip(full["blocks"], ours["blocks"], strict=True):
        assert a["episodes"] == b["episodes"]
        for k in ("mean_a", "mean_b", "t", "df", "p_value"):
            assert b[k] == pytest.approx(a[k], rel=1e-9, abs=1e-12)
    (c,), (cb,) = full["crossings"], ours["crossings"]
    assert 400 < c <= cb < c + 100  # the block end after the full-data episode
    assert full["ahead_at_end"] == ours["ahead_at_end"]
    with pytest.raises(ValueError, match="--block 250: must be a multiple"):
        recompute.block_compare(run_data.groups(data), block=250, smooth=100)
    assert recompute.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])


def test_bad_files_give_one_line_errors(tmp_path, capsys):
    text = tmp_path / "text.npz"
    text.write_text("not a zip\n")
    foreign = tmp_path / "foreign.npz"
    np.savez_compressed(foreign, a=np.arange(3))
    for path, needle in ((text, "not a per-run .npz"), (foreign, "not a per-run file"),
                         (tmp_path / "none.npz", "no such file")):
        with pytest.raises((ValueError, FileNotFoundError), match=needle) as exc:
            run_data.load(path)
        assert "\n" not in str(exc.value)
    code, err = run_cli(capsys, "recompute", str(text), "--out", str(tmp_path / "o"))
    assert code == 2 and err.count("\n") == 1 and "JSON manifest" in err
    (tmp_path / "manifest.json").write_text('{"entries": [{"id": "x", "files": ["text.npz"]}]}')
    code, err = run_cli(capsys, "recompute", str(tmp_path), "--out", str(tmp_path / "o"))
    assert code == 2 and err.count("\n") == 1 and "not a per-run" in err


def test_damaged_per_run_files_are_one_line_errors(tmp_path):
    """Random damage (bit flips, cuts, zeroed or random blocks): a one-line ValueError."""
    src = (RUNS / "fig4_runs.npz").read_bytes()
    rng = np.random.default_rng(1)
    path = tmp_path / "damaged.npz"
    for i in range(120):
        b = bytearray(src)
        j = int(rng.integers(len(b)))
        if i % 4 == 0:
            b[j] ^= 1 << int(rng.integers(8))
        elif i % 4 == 1:
            b = b[:j]
        elif i % 4 == 2:
            b[j:j + 64] = bytes(len(b[j:j + 64]))
        else:
            b[j:j + 200] = rng.bytes(len(b[j:j + 200]))
        path.write_bytes(bytes(b))
        try:
            run_data.load(path)
        except ValueError as exc:
            assert "\n" not in str(exc) and str(path) in str(exc)


def test_the_converter_never_overwrites_an_input_or_a_foreign_file(tmp_path, capsys):
    csv_path = write_arm_csv(tmp_path / "fig7.csv", synthetic(n=200, runs=2))
    (tmp_path / "fig7.json").write_text('{"config": null, "runs": []}\n')
    before = csv_path.read_bytes()
    foreign = tmp_path / "mine.npz"
    foreign.write_bytes(b"user data")
    for out, needle in ((foreign, "exists and is not a per-run file"),
                        (csv_path, "must end in .npz"), (tmp_path / "fig7.json", ".npz")):
        code, err = run_cli(capsys, "runs", str(csv_path), "--out", str(out))
        assert code == 2 and needle in err and err.count("\n") == 1, err
    assert foreign.read_bytes() == b"user data" and csv_path.read_bytes() == before
    code, err = run_cli(capsys, "runs", str(csv_path))
    assert code == 0 and (tmp_path / "fig7_runs.npz").is_file(), err
    code, err = run_cli(capsys, "runs", str(csv_path))  # its own earlier output may be replaced
    assert code == 0, err


def test_a_quick_experiment_writes_its_runs_and_recompute_equals_its_summary(tmp_path):
    from delay_rl_ros.experiments.report import finish
    from delay_rl_ros.experiments.runner import run_experiment
    from delay_rl_ros.experiments.specs import build_config

    outcome = run_experiment(build_config("arm", "7", quick=True, out=tmp_path, workers=1),
                             progress=False)
    assert outcome.complete
    finish(outcome)
    meta = json.loads((tmp_path / "fig7.json").read_text())
    assert meta["runs_file"] == "fig7_runs.npz"
    data = run_data.load(tmp_path / "fig7_runs.npz")
    assert list(data.runs["seed"]) == [r["seed"] for r in meta["runs"]]
    assert list(data.runs["goal"]) == ["hold"] * len(meta["runs"])
    (tmp_path / "manifest.json").write_text(json.dumps({"entries": [
        {"id": "quick", "files": ["fig7_runs.npz"], "summary": "fig7.json", "block": 100,
         "smooth": 100}, {"id": "later", "files": [], "results": "a table"}],
        "paired": [{"a": "quick", "b": "later"}, {"a": "quick", "b": "quick"}]}))
    text, report = recompute.recompute(tmp_path, tmp_path / "re")
    assert [e["id"] for e in report["without_per_run_data"]] == ["later"]
    assert "later: a table" in text and "paired quick − later: not computable" in text
    (same,) = report["paired"]  # a file against itself: every difference 0
    assert [(r["mean"], r["p_value"]) for r in same["differences"]] == [(0.0, 1.0)] * 2
    entry = report["entries"][0]
    assert entry["check"]["equal_exactly"], entry["check"]
    for ours, theirs in zip(entry["census"], meta["tiles"], strict=True):
        assert ours["distinct_weights_mean"] == theirs["distinct_weights_mean"]
        assert ours["collision_rate_mean"] == theirs["collision_rate_mean"]
    _, pairs = load_csv(tmp_path / "fig7.csv")
    full = compare_groups(group_results(pairs), block=100, smooth=100)[0]["blocks"]
    for a, b in zip(full, entry["comparisons"][0]["blocks"], strict=True):
        assert b["mean_a"] == pytest.approx(a["mean_a"], abs=1e-12)


def test_paired_differences_pair_runs_by_seed(tmp_path):
    csv_path = write_arm_csv(tmp_path / "fig7.csv", synthetic(n=200, runs=3))
    a = run_data.from_csv(csv_path)
    a.runs["seed"] = np.array([7, 8, 9, 7, 8, 9])
    b = run_data.from_csv(csv_path)
    b.runs["seed"] = np.array([9, 8, 5, 9, 8, 5])  # seeds 8 and 9 in both
    b.runs["final"] = b.runs["final"] - np.array([1.0, 3.0, 0.0, 2.0, 2.0, 0.0])
    rows = recompute.paired_differences(a, b)
    fa, fb = a.runs["final"], b.runs["final"]
    # seed 8: run 1 of each; seed 9: a's run 2, b's run 0 (per method: rows 0-2, 3-5)
    for row, off in zip(rows, (0, 3), strict=True):
        d = np.array([fa[off + 1] - fb[off + 1], fa[off + 2] - fb[off]])
        assert row["pairs"] == 2
        assert row["mean"] == pytest.approx(d.mean(), abs=1e-12)
        assert row["sd"] == pytest.approx(d.std(ddof=1), abs=1e-12)
        assert row["t"] == pytest.approx(d.mean() / (d.std(ddof=1) / np.sqrt(2)), rel=1e-9)


def test_an_interrupted_experiment_writes_the_runs_it_kept(tmp_path):
    from delay_rl_ros.experiments.report import finish
    from delay_rl_ros.experiments.runner import Outcome
    from delay_rl_ros.experiments.specs import build_config, build_jobs

    cfg = build_config("arm", "7", quick=True, out=tmp_path, workers=1, goal="absorbing")
    jobs = build_jobs(cfg)
    rng = np.random.default_rng(0)
    results = {j.index: JobResult(j.index, 0.1, returns=rng.normal(size=cfg.episodes),
                                  steps=60 * cfg.episodes) for j in jobs[:2]}
    csv_path = tmp_path / "fig7.csv"
    with open(csv_path, "w") as f:  # finishing order: run 1 first
        f.write(",".join(csv_columns("7")) + "\n")
        for i in (1, 0):
            f.write(format_rows("7", jobs[i], results[i]))
    finish(Outcome(cfg, jobs, results, csv_path, False, 15, 1.0, 1))
    data = run_data.load(tmp_path / "fig7_runs.npz")
    assert data.settings["complete"] is False and len(data) == 2
    assert list(data.runs["seed"]) == [jobs[1].seed, jobs[0].seed]
    assert list(data.runs["goal"]) == ["absorbing"] * 2
    assert data.runs["final"][1] == final_arm(results[0].returns)


def test_several_jsons_merge_the_census_of_a_resumed_run(tmp_path):
    csv_path = write_arm_csv(tmp_path / "fig7.csv", synthetic(n=200, runs=1))
    rec = {"method": "dSARSA(0.92)", "alpha": 0.4, "delay_steps": 0.74, "run": 0,
           "jitter": 0.0, "effective": "measured", "seed": 5}
    tiles = {"table_size": 64, "distinct_tiles": 10, "distinct_weights": 9,
             "table_fill": 9 / 64, "collision_rate": 0.2}
    first, resumed = tmp_path / "first.json", tmp_path / "fig7.json"
    first.write_text(json.dumps({"config": {"goal": "absorbing"},
                                 "runs": [rec | {"tiles": tiles}]}))
    resumed.write_text(json.dumps({"config": {"goal": "absorbing"},
                                   "runs": [rec | {"resumed": True}]}))
    _, data = run_data.convert(csv_path, json_paths=[resumed, first])
    assert data.runs["seed"][0] == 5 and data.census["distinct_weights"][0] == 9
    assert data.runs["table_size"][0] == 64 and data.runs["goal"][0] == "absorbing"
    assert np.isnan(data.census["distinct_weights"][1])  # the other run: no record
    with pytest.raises(FileNotFoundError, match="--json"):
        run_data.convert(csv_path, json_paths=[tmp_path / "none.json"])
