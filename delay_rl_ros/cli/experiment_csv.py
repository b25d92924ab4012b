"""``delay-rl experiment plot | compare | runs``: the kinds that read figure CSVs an experiment
wrote (re-plot and summarize, block-wise Welch tests, the compact per-run file), no ROS.

Registered by ``delay_rl_ros.cli.experiment`` beside the kinds that run experiments.
"""

from __future__ import annotations

from pathlib import Path


def add_plot(sub) -> None:
    """``experiment plot``: re-plotting a figure CSV."""
    pl = sub.add_parser("plot", help="re-plot and summarize a figN.csv (also a partial one)",
                        description="Re-plot and summarize a figure CSV written by "
                                    "'delay-rl experiment' (complete or interrupted).")
    pl.add_argument("csv", type=Path, help="a figN.csv file")
    pl.add_argument("--png", type=Path, help="output image (default: next to the CSV)")
    pl.add_argument("--smooth", type=int, default=0, metavar="N",
                    help="moving-average window for arm curves (default: episodes/20, ≤ 100)")
    pl.set_defaults(func=run_plot)


def add_compare(sub) -> None:
    """``experiment compare``: comparing arm curves block by block."""
    c = sub.add_parser("compare", help="arm curves over time: Welch tests per block of "
                                       "episodes, where one method overtakes another, panels",
                       description="Compare the curves of arm figure CSVs block by block "
                                   "(one panel per CSV; 'a.csv,b.csv' joins runs split over "
                                   "several files).")
    c.add_argument("csv", nargs="+", help="figure CSV(s) of one panel, comma-separated")
    c.add_argument("--label", nargs="+", metavar="L", help="panel titles (default: the paths)")
    c.add_argument("--block", type=int, default=2000, metavar="N",
                   help="episodes per Welch-test block (default 2000)")
    c.add_argument("--smooth", type=int, default=500, metavar="N",
                   help="moving-average window for the crossing episodes and the panels "
                        "(default 500)")
    c.add_argument("--png", type=Path, help="write the panels side by side to this image")
    c.add_argument("--json", type=Path, help="write the tests to this JSON file")
    c.set_defaults(func=run_compare)


def add_runs(sub) -> None:
    """``experiment runs``: a figure CSV's per-run file."""
    r = sub.add_parser("runs", help="write a figure CSV's compact per-run file (.npz)",
                       description="Convert a figure CSV (and the figN.json beside it: seeds, "
                                   "goal, census) into its per-run file: each run's curve per "
                                   "100 episodes, its final and census (docs/EXPERIMENTS.md).")
    r.add_argument("csv", type=Path, help="a figN.csv file")
    r.add_argument("--out", type=Path, metavar="FILE",
                   help="the per-run file to write (default: figN_runs.npz beside the CSV); "
                        "an existing file is replaced only if it is a per-run file")
    r.add_argument("--json", type=Path, nargs="+", metavar="JSON",
                   help="figN.json file(s) with the runs' seeds and census (default: the one "
                        "beside the CSV); several are merged, e.g. a run's first JSON and its "
                        "--resume's, which lacks the census of the runs it kept")
    r.set_defaults(func=run_runs)


def run_plot(args) -> int:
    from delay_rl_ros.experiments.plots import plot_figure
    from delay_rl_ros.experiments.results import group_results, load_csv
    from delay_rl_ros.experiments.summary import summarize

    figure, pairs = load_csv(args.csv)
    if not pairs:
        raise ValueError(f"{args.csv}: no rows")
    groups = group_results(pairs)
    text, _ = summarize(figure, groups)
    png = args.png or args.csv.with_suffix(".png")
    smooth = (args.smooth if args.smooth > 0
              else max(1, min(100, groups[0].curves.shape[1] // 20)))
    runs = max(len(g.runs) for g in groups)
    plot_figure(figure, groups, png, f"fig{figure} from {args.csv.name} ({runs} runs)", smooth)
    print(text)
    print(f"wrote {png}")
    return 0


def run_compare(args) -> int:
    import json

    from delay_rl_ros.experiments.compare import (
        compare_groups,
        format_comparison,
        load_panel,
        plot_panels,
    )

    if args.label is not None and len(args.label) != len(args.csv):
        raise ValueError(f"--label: give one per CSV panel ({len(args.csv)}), "
                         f"got {len(args.label)}")
    if args.block < 1 or args.smooth < 1:
        raise ValueError("--block and --smooth must be >= 1")
    titles = args.label or args.csv
    panels, report = [], {}
    for title, spec in zip(titles, args.csv, strict=True):
        groups = load_panel(spec)
        comparisons = compare_groups(groups, args.block, args.smooth)
        print(format_comparison(title, comparisons))
        panels.append((title, groups))
        report[title] = {"csv": spec, "comparisons": comparisons}
    if args.png is not None:
        plot_panels(panels, args.png, args.smooth)
        print(f"wrote {args.png}")
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


def run_runs(args) -> int:
    from delay_rl_ros.experiments.run_data import convert

    path, data = convert(args.csv, args.out, args.json)
    print(f"wrote {path}: {len(data)} runs of fig{data.figure}, {path.stat().st_size:,} bytes")
    return 0
