"""The experiment runner (issue 3): presets, CSV schema, determinism, interrupts, errors.

Figure runs go through the command line (``delay-rl experiment …``) with the ``--quick``
presets, which take 2–4 s each on two cores: in this process (``cli_in_process``: the same exit
code and output without ~1 s of interpreter start-up per run), and through the real entry point
(``python -m delay_rl_ros.cli.main``) for Fig. 4, one option error and the interrupts. No ROS, no
DDS.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from cli_in_process import run_cli

from delay_rl_ros.experiments.results import final_arm, labels, load_csv
from delay_rl_ros.experiments.runner import JobResult, csv_columns, format_rows
from delay_rl_ros.experiments.specs import (
    FIG3_ALPHAS,
    FIG4_ALPHAS,
    ConfigError,
    build_config,
    build_jobs,
    derive_seed,
)
from delay_rl_ros.experiments.stats import (
    betainc,
    mean_confidence_band,
    moving_average,
    t_cdf,
    t_ppf,
    welch_ttest,
)

CLI = [sys.executable, "-m", "delay_rl_ros.cli.main", "experiment"]


def experiment(*args: str) -> subprocess.CompletedProcess:
    """``delay-rl experiment *args`` in this process."""
    return run_cli("experiment", *args)


def experiment_process(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``delay-rl experiment *args`` through the real entry point, in a new process."""
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames), list(reader)


# --- statistics (scipy.stats behind the summaries' names) ---------------------------------------


def test_t_distribution_matches_tabulated_values():
    # Textbook table (e.g. Montgomery & Runger, Table V; NIST/SEMATECH e-Handbook 1.3.6.7.2):
    # two-sided 95 % critical value t_{0.025, 10} = 2.228.
    assert t_ppf(0.975, 10) == pytest.approx(2.228, abs=5e-4)
    # More digits from R's pt and qt.
    assert t_cdf(2.0, 10) == pytest.approx(0.9633059826, abs=1e-9)
    assert t_cdf(-1.0, 1) == pytest.approx(0.25, abs=1e-12)  # Cauchy
    assert t_cdf(0.0, 7.3) == pytest.approx(0.5, abs=1e-12)
    assert t_ppf(0.975, 1) == pytest.approx(12.70620474, rel=1e-8)
    assert t_ppf(0.975, 19) == pytest.approx(2.093024054, rel=1e-8)
    assert t_ppf(0.975, 59) == pytest.approx(2.000995378, rel=1e-8)
    assert t_ppf(0.025, 59) == pytest.approx(-2.000995378, rel=1e-8)
    # large df tends to the normal distribution
    assert t_ppf(0.975, 1e7) == pytest.approx(1.959963985, rel=1e-6)
    assert betainc(2.0, 3.0, 0.4) == pytest.approx(0.5248, abs=1e-12)
    assert betainc(2.0, 3.0, 0.4) + betainc(3.0, 2.0, 0.6) == pytest.approx(1.0, abs=1e-12)


def test_welch_ttest_matches_r():
    # R: t.test(c(1,2,3,4), c(2,4,6,8,10)) -> t = -2.2514, df = 5.5208, p-value = 0.06913
    w = welch_ttest([1, 2, 3, 4], [2, 4, 6, 8, 10])
    assert w.t == pytest.approx(-2.2514, abs=1e-4)
    assert w.df == pytest.approx(5.5208, abs=1e-4)
    assert w.p_value == pytest.approx(0.06913, abs=1e-5)
    assert welch_ttest([5, 5], [5, 5]).p_value == 1.0
    with pytest.raises(ValueError):
        welch_ttest([1.0], [1.0, 2.0])


def test_confidence_band_and_moving_average():
    x = np.array([[1.0, 2.0], [3.0, 6.0], [5.0, 10.0]])
    mean, half = mean_confidence_band(x)
    assert mean.tolist() == [3.0, 6.0]
    assert half[0] == pytest.approx(t_ppf(0.975, 2) * 2.0 / math.sqrt(3))
    assert moving_average([0, 1, 2, 3, 4], 2).tolist() == [0.0, 0.5, 1.5, 2.5, 3.5]
    assert moving_average([[0, 2], [4, 6]], 3).tolist() == [[0.0, 1.0], [4.0, 5.0]]


# --- presets, jobs and seeds -------------------------------------------------------------------


def test_paper_presets_expand_to_the_papers_run_counts():
    fig3 = build_jobs(build_config("wmaze", "3"))
    assert len(fig3) == 5 * 8 * 20 and len(FIG3_ALPHAS) >= 8
    assert {j.steps for j in fig3} == {1_000_000} and {j.delay for j in fig3} == {2}
    fig4 = build_jobs(build_config("wmaze", "4"))
    assert {(j.method, j.alpha) for j in fig4} == set(FIG4_ALPHAS.items())
    fig6 = build_jobs(build_config("arm", "6"))
    assert sorted({j.delay for j in fig6}) == [0.0, 0.24, 0.5, 0.74, 1.0]
    assert len(fig6) == 100 and {j.episodes for j in fig6} == {20_000}
    fig7 = build_jobs(build_config("arm", "7"))
    assert Counter(j.method for j in fig7) == {"dSARSA(0.92)": 60, "SARSA(0.92)+aug": 60}
    jit = build_jobs(build_config("arm", "jitter"))
    assert Counter((j.method, j.effective) for j in jit) == {
        ("dSARSA(0.92)", "measured"): 20, ("dSARSA(0.92)", "constant"): 20,
        ("SARSA(0.92)", "none"): 20}
    assert {j.jitter for j in jit} == {0.01} and {j.delay for j in jit} == {0.74}
    d15 = build_jobs(build_config("arm", "delay1.5", state_widths="paper"))
    assert {j.delay for j in d15} == {1.5}
    assert d15[0].state_widths == (1 / 12, 1 / 12, 1 / 6, 1 / 6)


def test_seeds_come_from_base_seed_and_job_identity_only():
    a = build_jobs(build_config("wmaze", "3", quick=True))
    b = build_jobs(build_config("wmaze", "3", quick=True, methods=["SARSA(0.8)", "dQ(0)"]))
    seeds_a = {(j.method, j.alpha, j.run): j.seed for j in a}
    for j in b:  # the same run keeps its seed when other runs are added or removed
        assert seeds_a[(j.method, j.alpha, j.run)] == j.seed
    assert len({j.seed for j in a}) == len(a)
    c = build_jobs(build_config("wmaze", "3", quick=True, seed=1))
    assert all(x.seed != y.seed for x, y in zip(a, c, strict=True))
    assert derive_seed(0, "x") == derive_seed(0, "x") != derive_seed(0, "y")
    assert 0 <= derive_seed(12345, "arm|dSARSA(0.92)") < 2**31


@pytest.mark.parametrize("kind, figure, options, option", [
    ("wmaze", "3", {"methods": ["dFOO(0.8)"]}, "--methods"),
    ("wmaze", "3", {"methods": ["SARSA(0.8)+aug"]}, "--methods"),
    ("wmaze", "3", {"alphas": [0.1, 0.0]}, "--alphas"),
    ("wmaze", "3", {"alphas": [float("nan")]}, "--alphas"),
    ("wmaze", "3", {"runs": 0}, "--runs"),
    ("wmaze", "3", {"delays": [1.5]}, "--delay"),
    ("wmaze", "3", {"steps": 5}, "--steps"),
    ("wmaze", "4", {"methods": ["dSARSA(0.5)"]}, "--alphas"),
    ("wmaze", "4", {"alphas": [0.1, 0.2]}, "--alphas"),
    ("wmaze", "6", {}, "--figure"),
    ("arm", "3", {}, "--figure"),
    ("arm", "7", {"episodes": 0}, "--episodes"),
    ("arm", "7", {"jitter": -0.01}, "--jitter"),
    ("arm", "7", {"delays": [-1.0]}, "--delay"),
    ("arm", "7", {"workers": 0}, "--workers"),
    ("arm", "7", {"effective": ["exact"]}, "--effective"),
])
def test_invalid_configs_name_the_option(kind, figure, options, option):
    with pytest.raises(ConfigError, match=f"^{option}"):
        build_config(kind, figure, **options)


def test_fig4_alpha_pairing_and_row_formatting():
    cfg = build_config("wmaze", "4", methods=["dSARSA(0.8)", "Q(0.8)"], alphas=[0.05, 0.5],
                       runs=1, steps=20_000)
    jobs = build_jobs(cfg)
    assert [(j.method, j.alpha) for j in jobs] == [("dSARSA(0.8)", 0.05), ("Q(0.8)", 0.5)]
    res = JobResult(0, 0.1, eval_steps=np.array([10_000, 20_000]),
                    performance=np.array([900, 700]))
    assert format_rows("4", jobs[0], res) == ("dSARSA(0.8),0.8,0.05,2,0,10000,900,0\n"
                                              "dSARSA(0.8),0.8,0.05,2,0,20000,700,0\n")
    assert res.tail_performance(20_000) == 700.0  # the last half holds the evaluation at 20 k
    arm = build_jobs(build_config("arm", "7", runs=1, episodes=3))[0]
    text = format_rows("7", arm, JobResult(0, 0.1, returns=np.array([-60.0, 40.0, 100.5])))
    assert text.splitlines()[2] == "dSARSA(0.92),0.92,0.4,0.74,0.0,measured,0,3,100.5"
    assert final_arm(np.arange(20.0)) == 18.5  # mean of the last 10 %


# --- whole figures through the command line ----------------------------------------------------


@pytest.fixture(scope="module")
def fig3_runs(tmp_path_factory):
    """Quick Fig. 3 three times: 2 workers, 1 worker, another seed."""
    out = {}
    for name, extra in (("w2", ["--workers", "2"]), ("w1", ["--workers", "1"]),
                        ("seed1", ["--workers", "2", "--seed", "1"])):
        d = tmp_path_factory.mktemp(f"fig3_{name}")
        p = experiment("wmaze", "--figure", "3", "--quick", "--out", str(d), *extra)
        assert p.returncode == 0, p.stderr
        out[name] = (d, p)
    return out


def test_fig3_quick_csv_schema_rows_plot_and_timing(fig3_runs):
    d, p = fig3_runs["w2"]
    header, rows = read_csv(d / "fig3.csv")
    assert header == list(csv_columns("3"))
    assert header[:2] == ["method", "lambda"] and {"alpha", "run", "performance",
                                                    "delay", "steps", "diverged"} <= set(header)
    assert len(rows) == 5 * 3 * 3  # methods × quick α × runs
    count = Counter((r["method"], float(r["alpha"])) for r in rows)
    assert set(count.values()) == {3} and len(count) == 15
    for r in rows:
        perf = float(r["performance"])
        assert 405 <= perf <= 60 * 300  # optimal undelayed total .. all 60 trials time out
        assert r["delay"] == "2" and r["steps"] == "200000" and r["diverged"] in ("0", "1")
    assert (d / "fig3.png").stat().st_size > 10_000
    meta = json.loads((d / "fig3.json").read_text())
    assert meta["complete"] and meta["runs_done"] == meta["runs_total"] == 45
    assert len({r["seed"] for r in meta["runs"]}) == 45
    # summary table and timing line
    assert "dSARSA(0.8)" in p.stdout and "±" in p.stdout
    timing = p.stdout.strip().splitlines()[-1]
    assert "45 runs" in timing and "agent-steps" in timing and "per worker" in timing
    # re-plotting the CSV gives the same summary table as the run printed
    replot = experiment("plot", str(d / "fig3.csv"), "--png", str(d / "replot.png"))
    assert replot.returncode == 0, replot.stderr
    table = replot.stdout.strip().splitlines()[:-1]
    assert len(table) == 2 + 3 and "\n".join(table) in p.stdout
    assert (d / "replot.png").stat().st_size > 10_000


def test_fig3_quick_is_deterministic_and_independent_of_the_worker_count(fig3_runs):
    a = (fig3_runs["w2"][0] / "fig3.csv").read_bytes()
    b = (fig3_runs["w1"][0] / "fig3.csv").read_bytes()
    c = (fig3_runs["seed1"][0] / "fig3.csv").read_bytes()
    assert a == b
    assert a != c  # the seed matters (so the equality above is not vacuous)
    assert a.count(b"\n") == c.count(b"\n")


def test_fig3_quick_shows_the_papers_orderings(fig3_runs):
    """dQ(0.8) diverges at α = 1 but not at 0.2; at α = 0.2 dSARSA(0.8) beats SARSA(0.8) and Q(0.8).

    Why this is reliable: measured on this quick preset (3 runs × 2·10⁵ steps, delay 2) for
    base seeds 0–11: dQ(0.8) at α = 1 diverged in 36/36 runs (its Q-values blow up within the
    first 10⁴ steps), at α = 0.2 in 0/36; at α = 0.2 the mean final performance of dSARSA(0.8)
    was 559–680 against 808–2364 for SARSA(0.8) and 1349–3164 for Q(0.8) — never overlapping
    (20 single runs at 2·10⁵ steps: dSARSA 558–656, SARSA mean 1231). This is the paper's
    point: at the same α the delay-aware update learns the delayed task much faster.
    """
    _, rows = read_csv(fig3_runs["w2"][0] / "fig3.csv")

    def sel(method, alpha):
        return [r for r in rows if r["method"] == method and float(r["alpha"]) == alpha]

    assert all(r["diverged"] == "1" for r in sel("dQ(0.8)", 1.0))
    assert all(float(r["performance"]) == 18000 for r in sel("dQ(0.8)", 1.0))
    assert not any(r["diverged"] == "1" for r in sel("dQ(0.8)", 0.2))

    def mean(method, alpha):
        return np.mean([float(r["performance"]) for r in sel(method, alpha)])

    assert mean("dSARSA(0.8)", 0.2) < mean("SARSA(0.8)", 0.2)
    assert mean("dSARSA(0.8)", 0.2) < mean("Q(0.8)", 0.2)


def test_fig4_quick_learning_curves(tmp_path):
    p = experiment_process("wmaze", "--figure", "4", "--quick", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    header, rows = read_csv(tmp_path / "fig4.csv")
    assert header == list(csv_columns("4"))
    assert {"method", "lambda", "alpha", "run", "step", "performance"} <= set(header)
    assert len(rows) == 5 * 2 * 20  # methods × runs × evaluations (every 10⁴ of 2·10⁵ steps)
    assert {(r["method"], float(r["alpha"])) for r in rows} == set(FIG4_ALPHAS.items())
    steps = sorted({int(r["step"]) for r in rows})
    assert steps == list(range(10_000, 200_001, 10_000))
    assert (tmp_path / "fig4.png").is_file()


ARM_QUICK = {  # figure: (expected (method, effective, delay_steps) settings, runs)
    "6": ({("SARSA(0.92)", "none", d) for d in (0.0, 0.24, 0.5, 0.74, 1.0)}, 2),
    "7": ({("dSARSA(0.92)", "measured", 0.74), ("SARSA(0.92)+aug", "none", 0.74)}, 3),
    "jitter": ({("dSARSA(0.92)", "measured", 0.74), ("dSARSA(0.92)", "constant", 0.74),
                ("SARSA(0.92)", "none", 0.74)}, 2),
    "delay1.5": ({("dSARSA(0.92)", "measured", 1.5), ("SARSA(0.92)", "none", 1.5),
                  ("SARSA(0.92)+aug", "none", 1.5)}, 2),
}


@pytest.mark.parametrize("figure", list(ARM_QUICK))
def test_arm_quick_figures_csv_schema_and_rows(tmp_path, figure):
    p = experiment("arm", "--figure", figure, "--quick", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    header, rows = read_csv(tmp_path / f"fig{figure}.csv")
    assert header == list(csv_columns(figure))
    assert {"method", "lambda", "alpha", "delay_steps", "run", "episode", "return"} <= set(header)
    settings, runs = ARM_QUICK[figure]
    episodes = 150
    assert len(rows) == len(settings) * runs * episodes
    seen = Counter((r["method"], r["effective"], float(r["delay_steps"])) for r in rows)
    assert set(seen) == settings and set(seen.values()) == {runs * episodes}
    per_run = Counter((r["method"], r["effective"], r["delay_steps"], r["run"]) for r in rows)
    assert set(per_run.values()) == {episodes}
    for r in rows[:episodes]:
        assert -60 <= float(r["return"]) <= 100 * 60  # −1 or +100 per step, 60 steps
        assert float(r["alpha"]) == 0.4 and float(r["lambda"]) == 0.92
    assert [int(r["episode"]) for r in rows[:episodes]] == list(range(1, episodes + 1))
    assert {float(r["jitter"]) for r in rows} == {0.01 if figure == "jitter" else 0.0}
    assert (tmp_path / f"fig{figure}.png").stat().st_size > 10_000
    meta = json.loads((tmp_path / f"fig{figure}.json").read_text())
    delays = [r["mean_command_delay_s"] for r in meta["runs"]]
    nominal = [r["delay_steps"] * 0.05 for r in meta["runs"]]
    # the jittered delay is uniform around the nominal one: its mean is close to it
    assert np.allclose(delays, nominal, atol=0.002 if figure == "jitter" else 1e-12)
    if figure in ("7", "jitter", "delay1.5"):
        assert "Welch t-test" in p.stdout and "p = " in p.stdout


def test_fig7_quick_twice_gives_identical_csvs_and_replots(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        p = experiment("arm", "--figure", "7", "--quick", "--workers", "2", "--seed", "7",
                       "--out", str(d))
        assert p.returncode == 0, p.stderr
    assert (a / "fig7.csv").read_bytes() == (b / "fig7.csv").read_bytes()
    figure, pairs = load_csv(a / "fig7.csv")
    assert figure == "7" and len(pairs) == 6
    png = tmp_path / "replot.png"
    p = experiment("plot", str(a / "fig7.csv"), "--png", str(png))
    assert p.returncode == 0, p.stderr
    assert png.stat().st_size > 10_000 and "Welch t-test" in p.stdout


def test_labels_show_only_what_differs():
    from delay_rl_ros.experiments.results import GroupKey

    class G:
        def __init__(self, key):
            self.key = key

    keys = [GroupKey("SARSA(0.92)", 0.4, d) for d in (0.0, 0.5)]
    assert list(labels([G(k) for k in keys]).values()) == ["τ_d=0", "τ_d=0.5"]
    keys = [GroupKey("dSARSA(0.92)", 0.4, 0.74, 0.01, e) for e in ("measured", "constant")]
    keys.append(GroupKey("SARSA(0.92)", 0.4, 0.74, 0.01, "none"))
    assert list(labels([G(k) for k in keys]).values()) == [
        "dSARSA(0.92), measured â", "dSARSA(0.92), constant-τ â", "SARSA(0.92)"]


# --- interrupts --------------------------------------------------------------------------------


def _wait_for_rows(path: Path, n_lines: int, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.read_bytes().count(b"\n") >= n_lines:
            return
        if proc.poll() is not None:
            pytest.fail(f"experiment ended early: {proc.communicate()}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"no rows in {path} after {timeout} s")


INTERRUPT_CASES = [
    # Fig. 4 at 10⁶ steps: 100 rows per run, ~0.3 s per run, 100 runs in all
    (signal.SIGINT, 130, ["wmaze", "--figure", "4", "--steps", "1000000", "--runs", "20"], 100),
    # Fig. 6 with 2000 episodes: 2000 rows per run, ~1.5 s per run, 20 runs in all
    (signal.SIGTERM, 143, ["arm", "--figure", "6", "--episodes", "2000", "--runs", "4"], 2000),
]


@pytest.mark.parametrize("sig, code, args, rows_per_run", INTERRUPT_CASES,
                         ids=["sigint-wmaze", "sigterm-arm"])
def test_interrupted_run_keeps_the_finished_runs_only(tmp_path, sig, code, args, rows_per_run):
    figure = args[2]
    csv_path = tmp_path / f"fig{figure}.csv"
    proc = subprocess.Popen([*CLI, *args, "--workers", "2", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_rows(csv_path, 1 + rows_per_run, proc, timeout=60)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    assert "Traceback" not in err + out
    header, rows = read_csv(csv_path)
    assert header == list(csv_columns(figure))
    assert rows and len(rows) % rows_per_run == 0
    assert all(None not in r.values() and "" not in r.values() for r in rows)
    run_col = ("method", "alpha", "delay_steps" if figure == "6" else "delay", "run")
    per_run = Counter(tuple(r[c] for c in run_col) for r in rows)
    assert set(per_run.values()) == {rows_per_run}  # every kept run is whole
    kept = len(per_run)
    total = 100 if figure == "4" else 20
    assert kept < total
    assert f"kept {kept} of {total} runs" in err
    meta = json.loads(csv_path.with_suffix(".json").read_text())
    assert meta["complete"] is False and meta["runs_done"] == kept
    assert meta["interrupted_by"] == int(sig)
    assert not csv_path.with_suffix(".png").exists()


def test_a_stop_signal_while_rows_are_written_keeps_the_csv_and_the_results_in_step(
        tmp_path, monkeypatch):
    """The kernel may hand Ctrl-C to any thread, and Python runs the handler in the main thread
    between two bytecodes: a SIGTERM sent (from another thread) while a run's rows are being
    written must neither cut them nor leave a run in the CSV that the outcome does not count
    (it did: a pthread_sigmask in the main thread does not hold the handler back)."""
    import builtins
    import threading

    from delay_rl_ros.experiments import streaming
    from delay_rl_ros.experiments.runner import run_experiment

    class SignalOnFlush:
        def __init__(self, f, at: int) -> None:
            self._f, self._at, self._flushes = f, at, 0

        def flush(self) -> None:
            self._f.flush()
            self._flushes += 1
            if self._flushes == self._at:  # the header, run 1, then run 2's rows
                sender = threading.Thread(target=os.kill, args=(os.getpid(), signal.SIGTERM))
                sender.start()
                sender.join()

        def __getattr__(self, name):
            return getattr(self._f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return self._f.__exit__(*exc)

    monkeypatch.setattr(streaming, "open", lambda *a, **k: SignalOnFlush(builtins.open(*a, **k),
                                                                          at=3), raising=False)
    cfg = build_config("wmaze", "4", out=tmp_path, workers=1, methods=["dSARSA(0.8)"],
                       runs=4, steps=20_000, eval_every=10_000)
    outcome = run_experiment(cfg, progress=False)
    assert not outcome.complete and outcome.signum == signal.SIGTERM
    rows = outcome.csv_path.read_bytes().count(b"\n") - 1
    assert len(outcome.results) == 2 and rows == 2 * 2, (len(outcome.results), rows)


# --- option errors through the command line ----------------------------------------------------


@pytest.mark.parametrize("args, needle", [
    (["wmaze", "--figure", "3", "--methods", "dSARSA(0.8)", "NOPE(1)"], "--methods"),
    (["wmaze", "--figure", "3", "--alphas", "0.1", "-0.5"], "--alphas"),
    (["wmaze", "--figure", "3", "--runs", "0"], "--runs"),
    (["wmaze", "--figure", "3", "--runs", "many"], "--runs"),
    (["wmaze", "--figure", "3", "--delay", "1.5"], "--delay"),
    (["wmaze", "--figure", "5"], "--figure"),
    (["arm", "--figure", "8"], "--figure"),
    (["arm", "--figure", "7", "--state-widths", "wide"], "--state-widths"),
    (["arm", "--figure", "7", "--bogus"], "--bogus"),
    (["wmaze", "--figure", "3", "--quick", "--out", "/proc/no/such/dir"], "--out"),
])
def test_invalid_options_give_one_line_errors(args, needle):
    # the first case through the real entry point, the others in this process
    p = experiment_process(*args, timeout=60) if needle == "--methods" else experiment(*args)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert needle in lines[0] and "error" in lines[0]


def test_out_that_is_a_file_is_rejected(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = experiment("wmaze", "--figure", "3", "--quick", "--out", str(blocker / "sub"))
    assert p.returncode == 2 and "--out" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_experiment_help_lists_kinds():
    p = experiment("--help")
    assert p.returncode == 0 and "wmaze" in p.stdout and "arm" in p.stdout
