"""``polarstar compare``: every algorithm on one flight; the paper's Figs. 11-18, metrics, OMCT."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.commands.common import params_from_args
from app.cuecsv import CueCsvError, read_cue_csv
from cueing.params import ALGORITHMS
from cueing.evaluation.scenarios import BUILTIN

HELP = "compare cueing algorithms on a cue CSV or a built-in flight: paper Figs. 11-18 (PNG), metrics, OMCT"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", nargs="?", default=None, metavar="IN.csv", help="input cue CSV (default: the built-in flight)")
    parser.add_argument("--builtin", choices=sorted(BUILTIN), default="aerobatic", help="built-in flight when no IN.csv is given (default: aerobatic, like the paper's Fig. 10)")
    parser.add_argument("-o", "--output", metavar="DIR", default="compare-out", help="folder for report.md, metrics.json and the PNGs")
    parser.add_argument("--algorithms", default=",".join(a for a in ALGORITHMS), help=f"comma-separated, first is the baseline (default: {','.join(ALGORITHMS)})")
    parser.add_argument("--no-omct", action="store_true", help="skip the objective motion cueing test (faster)")
    parser.add_argument("--no-limit", action="store_true", help="skip the full-preview optimum (the physical limit of the rig)")
    parser.add_argument("--config", metavar="FILE", default=None, help="TOML file of cueing parameters (shared by all algorithms)")


def run(args: argparse.Namespace) -> int:
    from app.cli import UsageError
    from app.report import metrics_table, run_algorithms, table_markdown, write_figures

    args.algorithm = None
    base = params_from_args(args)
    names = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    bad = [a for a in names if a not in ALGORITHMS]
    if bad or not names:
        raise UsageError(f"--algorithms: unknown {', '.join(bad) or '(none given)'}; known: {', '.join(ALGORITHMS)}")
    if args.input:
        try:
            samples = read_cue_csv(args.input).samples
        except CueCsvError as exc:
            raise UsageError(str(exc)) from None
        source = args.input
    else:
        samples = BUILTIN[args.builtin]()
        source = f"built-in '{args.builtin}' flight"
    outdir = Path(args.output)
    params_by_name = {n: base.replace(algorithm=n) for n in names}
    print(f"compare: {', '.join(names)} on {source} ({samples[-1].t_s - samples[0].t_s:.0f} s)", file=sys.stderr)
    runs = run_algorithms(samples, params_by_name)
    figures = write_figures(runs, outdir)
    rows = metrics_table(runs)
    lines = [f"# polarstar comparison: {source}", "", "## The paper's measures and limits", "", table_markdown(rows), ""]
    lines += [
        "onset_rmse: tangential cue at the head (-l alpha) against the high-passed reference (the paper's Figs. 11-14);",
        "whole_f: the whole specific force at the head, gravity included, against the reference;",
        "kkt_*: ticks in case 1/2/3; limited_ticks: ticks where a platform limit shaped the command.",
        "",
    ]
    try:
        from cueing.evaluation.metrics import columns_from_frames, comparison_markdown, cue_metrics_from_frames, perceived_error_traces, plot_error_traces

        perceived = {r.name: cue_metrics_from_frames(r.frames, r.params.dt_s, bounds_rad=r.params.angle_bounds_rad) for r in runs}
        lines += ["## Perception-based metrics", "", comparison_markdown(perceived), ""]
        traces = {r.name: perceived_error_traces(columns_from_frames(r.frames), dt_s=r.params.dt_s) for r in runs}
        figures.append(plot_error_traces(traces, outdir / "perceived_error.png", title="Cue error at the head, raw and perceived (vestibular models)"))
    except ImportError:  # pragma: no cover - the perception module ships with polarstar
        pass
    if not args.no_limit:
        from cueing.evaluation.optimum import compare_to_limit, limit_table_markdown

        limit_rows = compare_to_limit({Path(source).stem if args.input else args.builtin: samples}, params_by_name)
        lines += [
            "## Distance to the physical limit",
            "",
            "Threshold-normalised RMS error at the head (f in units of 0.17 m/s^2, rates in 3 deg/s) of each",
            "algorithm and of the non-causal full-preview optimum of the same rig model (cueing/evaluation/optimum.py);",
            "'x limit' is the ratio to the optimum's geometric mean.",
            "",
            limit_table_markdown(limit_rows),
            "",
        ]
    if not args.no_omct:
        from cueing.evaluation.omct import omct_table, plot_omct

        tables = {n: omct_table(params=p) for n, p in params_by_name.items()}
        figures.append(plot_omct(tables, outdir / "omct.png", title="Objective motion cueing test"))
        lines += ["## Objective motion cueing test", ""]
        for n, tb in tables.items():
            lines += [f"### {n}", "", tb.to_markdown(), ""]
    lines += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures]
    (outdir / "report.md").write_text("\n".join(lines) + "\n")
    (outdir / "metrics.json").write_text(json.dumps(rows, indent=1))
    print(table_markdown(rows))
    print(f"compare: wrote {outdir / 'report.md'} and {len(figures)} figures", file=sys.stderr)
    return 0
