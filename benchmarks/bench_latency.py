"""The latency budget's trade: what holding the cab S seconds late, to give the MPC S seconds of
preview, gives the pilot, scored honestly (the cab's cues delayed by S, against the undelayed
aircraft, at the head, in perception-threshold RMS units: 0.17 m/s^2, 3 deg/s).

    python benchmarks/bench_latency.py                      # budgets 0 25 50 100 200 ms, the generated suite
    python benchmarks/bench_latency.py --quick              # shortened manoeuvres, budgets 0 50 100 (to iterate)
    python benchmarks/bench_latency.py --budgets 0 0.05     # other budgets (s)
    python benchmarks/bench_latency.py --svg docs/img/latency_trade.svg   # also the plot
    python benchmarks/bench_latency.py --jobs               # also classical, roma, causal mpc, mpc with 1 s preview
    python benchmarks/bench_latency.py --independent        # on generated flights the project does not tune on
    python benchmarks/bench_latency.py --family             # only the joint causal bound on steps and pulses (seconds)

The suite is the project's generated one: the synthetic manoeuvres of
``cueing.evaluation.optimum.manoeuvre_suite`` (steps, pulses, turns, random flight) and the onset
suite of ``cueing.evaluation.scenarios.onset_suite``. A case is one manoeuvre's cue pair
(longitudinal f_x, q; lateral f_y, p) where the aircraft exceeds a perception threshold; its
error is the root sum of squares of its two axes' (the whole cue of the pair, what the MPC and
the optimum minimise), or with ``--measure geomean`` their geometric mean (which has no floor: a
cab that gives up one cue of the pair scores near 0). Per case and budget:

- ``classical``: the causal classical washout (no delay), in thresholds RMS;
- ``mpc``: ``algorithm = "mpc"`` handed the samples up to S past each tick, its cab S late
  (``cueing.evaluation.latency.budget_errors``), as a ratio to classical;
- ``causal bound``: ``cueing.evaluation.optimum.causal_bound``, the least error any causal
  controller, or any controller with a budget scored against the undelayed aircraft, can reach
  on the optimum's model (the optimum at rest until the reference leaves trim: for the root sum
  of squares at rate weight 1, the cost it minimises; for the geometric mean its rate weight
  traced over a grid, the least per case, with ``w = 1`` beside it); one figure per case,
  whatever the budget, as a ratio to classical;
- ``optimum``: the full-preview optimum, S late, as a ratio to classical: it knows the future
  beyond the budget, so no controller with the budget can reach it;
- ``mpc, no delay``: the same mpc run scored undelayed (what the preview alone is worth; more
  preview should never be worse).

``--family`` instead scores the onset family (``cueing.evaluation.scenarios.onset_family``: a
surge step and surge pulses of 0.3 s and 1 s sharing their onset, the same for sway) per flight,
by the root sum of squares: classical, the causal mpc (no preview), the per-flight causal bound
and the joint causal bound (``cueing.evaluation.joint``: one causal cab over the flights, on every
tick their references share), at equal weights (the least sum of the flights' cue costs) and
weighted for the least geometric mean of the ratios to classical, beside the 0.80 target.

The overall figure is the geometric mean of the cases' ratios; the summary sets the causal bound
and the mpc, in both measures, beside the targets (0.80 x classical causal, 0.60 with a 50 ms budget). Prints figures
only (no assertions).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cueing.evaluation.latency import budget_frames, delayed_errors, delayed_optimum_errors, undelayed_errors  # noqa: E402
from cueing.evaluation.optimum import _pair_excited, causal_bound, geomean, manoeuvre_suite, optimum  # noqa: E402
from cueing.evaluation.joint import joint_bound_least_geomean, joint_causal_bound  # noqa: E402
from cueing.evaluation.scenarios import onset_family, onset_suite  # noqa: E402
from cueing.params import CueingParams  # noqa: E402
from cueing.pipeline import simulate  # noqa: E402
from cueing.types import MotionSample  # noqa: E402
from cueing.evaluation.optimum import _errors_of_frames  # noqa: E402

PAIRS = (("long", ("fx", "q")), ("lat", ("fy", "p")))
BUDGETS_S = (0.0, 0.025, 0.05, 0.1, 0.2)
#: issue 26's targets, x the causal classical washout: (budget s, geometric mean, worst case)
TARGETS = ((0.0, 0.80, 1.00), (0.05, 0.60, 0.90))


def generated_suite(quick: bool = False) -> dict:
    """The project's generated suite (shortened manoeuvres with ``quick``)."""
    return {**manoeuvre_suite(duration_scale=0.5 if quick else 1.0), **onset_suite()}


def _scaled(samples, k: float) -> list:
    """The flight with its surge, sway and body rates scaled by ``k`` (gravity kept)."""
    return [MotionSample(s.t_s, (k * s.specific_force_body_mps2[0], k * s.specific_force_body_mps2[1], s.specific_force_body_mps2[2]),
                         tuple(k * w for w in s.omega_body_radps)) for s in samples]


def independent_suite() -> dict:
    """Generated flights the project does not tune on: random flight with other seeds, and the
    onset suite's steps and pulses at 0.6x and 1.4x their amplitude."""
    out = {f"random-seed{seed}": manoeuvre_suite(seed=seed, duration_scale=0.5)["random"] for seed in (101, 202)}
    onset = onset_suite()
    for name in ("surge-step", "surge-pulse-0.3s", "surge-pulse-1s", "sway-step", "sway-pulse-0.3s"):
        for k in (0.6, 1.4):
            out[f"{name}-x{k:g}"] = _scaled(onset[name], k)
    return out


def measure(params: CueingParams, suite: dict, budgets, log=print) -> dict:
    """Per case ``(manoeuvre, pair)``: ``classical`` errors per axis, the causal bound's (at the
    case's best rate weight, and at weight 1), and per budget the mpc's honest errors, its
    undelayed ones and the delayed optimum's. Returns ``{"cases": [(man, pair, axes)],
    "classical": {case: e}, "bound": {case: e}, "bound_w1": {case: e}, "mpc": {(case, S): e}, ...}``."""
    out = {"cases": [], "classical": {}, "bound": {}, "bound_w1": {}, "mpc": {}, "mpc_undelayed": {}, "optimum": {}}
    p_mpc = params.replace(algorithm="mpc")
    for man, samples in suite.items():
        t0 = time.perf_counter()
        _, fr = simulate(params.replace(algorithm="classical"), samples)
        e_cl = _errors_of_frames(fr)
        opt = optimum(params, samples)
        cases = [(man, name, axes) for name, axes in PAIRS if _pair_excited(axes[0], opt.ref_f_mps2, opt.ref_omega_radps)]
        bound = causal_bound(params, samples)
        for c in cases:
            out["cases"].append(c)
            out["classical"][c[:2]] = e_cl
            out["bound"][c[:2]] = bound.pair_errors(c[2])
            out["bound_w1"][c[:2]] = bound.errors[bound.rate_weights.index(1.0)]
        for S in budgets:
            frames = budget_frames(p_mpc, samples, S)
            e_h = delayed_errors(p_mpc, frames, S)
            e_u = undelayed_errors(p_mpc, frames, S)
            e_o = delayed_optimum_errors(params, opt, S)
            for c in cases:
                out["mpc"][(c[:2], S)] = e_h
                out["mpc_undelayed"][(c[:2], S)] = e_u
                out["optimum"][(c[:2], S)] = e_o
        log(f"  {man}: {time.perf_counter() - t0:.1f} s")
    return out


def _errors(m: dict, kind: str, case, S) -> dict:
    """A case's errors: per budget, or the same for every budget (the causal bound)."""
    return m[kind][case] if kind in ("bound", "bound_w1") else m[kind][(case, S)]


#: how a case's two axes make one error: ``geomean``, the geometric mean of their threshold RMS
#: (the issue's measure; it has no floor: a cab that gives up one cue of the pair scores near 0),
#: or ``rss``, the root of their sum of squares (the whole cue of the pair: what the MPC and the
#: optimum minimise, with the causal bound at rate weight 1 as its floor)
MEASURES = ("geomean", "rss")


def _case_error(e: dict, axes, measure: str) -> float:
    return geomean(e[a] for a in axes) if measure == "geomean" else math.sqrt(sum(e[a] ** 2 for a in axes))


def _bound_kind(kind: str, measure: str) -> str:
    """The causal bound of a measure: the least over the rate weights for the geometric mean, the
    weight-1 optimum (the sum of squares itself) for the root sum of squares."""
    return "bound_w1" if kind == "bound" and measure == "rss" else kind


def ratio(m: dict, kind: str, case, S=None, measure: str = "geomean") -> float:
    axes = next(c[2] for c in m["cases"] if c[:2] == case)
    e, cl = _errors(m, _bound_kind(kind, measure), case, S), m["classical"][case]
    return _case_error(e, axes, measure) / _case_error(cl, axes, measure)


def overall(m: dict, kind: str, S=None, measure: str = "geomean") -> float:
    """The geometric mean over the cases of their ratios to classical (for ``geomean``, the same
    as over every scored axis of every case)."""
    return geomean(ratio(m, kind, c[:2], S, measure) for c in m["cases"])


def worst(m: dict, kind: str, S=None, measure: str = "geomean") -> float:
    return max(ratio(m, kind, c[:2], S, measure) for c in m["cases"])


def tables(m: dict, budgets, measure: str = "rss") -> str:
    ms = [f"{S * 1e3:g} ms" for S in budgets]
    how = "a case's error: the root sum of squares of its two axes" if measure == "rss" else "a case's error: the geometric mean of its two axes"
    lines = []
    for kind, title in (
        ("mpc", "mpc with a budget S: preview S, cab S late, against the undelayed aircraft (x classical), beside the causal bound"),
        ("optimum", "the full-preview optimum delayed S: it knows the future beyond the budget, not reachable (x classical)"),
        ("mpc_undelayed", "mpc handed S of preview, scored undelayed (x classical)"),
    ):
        bound = kind == "mpc"
        kinds = (("bound", "causal bound"),) if measure == "rss" else (("bound", "causal bound"), ("bound_w1", "w = 1"))
        extra = "".join(f" {label} |" for _, label in kinds) if bound else ""
        lines += ["", f"{title}; {how}", "", "| case | classical (thr RMS) | " + " | ".join(ms) + " |" + extra,
                  "| --- | --- |" + " --- |" * (len(budgets) + len(kinds) * bound)]
        for man, pair, axes in m["cases"]:
            cl = _case_error(m["classical"][(man, pair)], axes, measure)
            b = "".join(f" {ratio(m, k, (man, pair), None, measure):.2f} |" for k, _ in kinds) if bound else ""
            lines.append(f"| {man} {pair} | {cl:.2f} | " + " | ".join(f"{ratio(m, kind, (man, pair), S, measure):.2f}" for S in budgets) + " |" + b)
        for name, f in (("geometric mean", overall), ("worst case", worst)):
            b = "".join(f" {f(m, k, None, measure):.2f} |" for k, _ in kinds) if bound else ""
            lines.append(f"| {name} | | " + " | ".join(f"{f(m, kind, S, measure):.2f}" for S in budgets) + " |" + b)
    return "\n".join(lines + ["", summary(m, budgets)])


def summary(m: dict, budgets) -> str:
    """The causal bound and the mpc beside issue 26's targets (x classical), in both measures."""
    lines = ["summary (x classical): the causal bound holds for every budget; a case's error as the geometric mean of its two axes, "
             "and as their root sum of squares (the whole cue of the pair)", "",
             "| run | geometric mean of the pair: overall | worst case | root sum of squares: overall | worst case | target: overall | target: worst case |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    def row(name, kind, S=None, target=("", "")):
        g = [f"{f(m, kind, S, meas):.2f}" for meas in MEASURES for f in (overall, worst)]
        return f"| {name} | " + " | ".join(g) + f" | {target[0]} | {target[1]} |"
    lines.append(row("causal bound (any causal or budgeted controller)", "bound"))
    for S_t, g_t, w_t in TARGETS:
        for S in budgets:
            if abs(S - S_t) < 1e-12:
                lines.append(row(f"mpc, budget {S * 1e3:g} ms", "mpc", S, (f"{g_t:.2f}", f"{w_t:.2f}")))
    return "\n".join(lines)


def svg_plot(m: dict, budgets, path: Path, measure: str = "rss") -> None:
    """A plain SVG of the geometric means against the budget (no plotting library needed)."""
    W, H, L, R, T, B = 640, 340, 60, 230, 20, 50
    xs = [S * 1e3 for S in budgets]
    series = [
        ("mpc, cab S late", "#1f77b4", [overall(m, "mpc", S, measure) for S in budgets]),
        ("mpc worst case", "#1f77b4", [worst(m, "mpc", S, measure) for S in budgets]),
        ("causal bound", "#9467bd", [overall(m, "bound", None, measure) for _ in budgets]),
        ("optimum S late (unreachable)", "#2ca02c", [overall(m, "optimum", S, measure) for S in budgets]),
        ("classical (causal)", "#d62728", [1.0 for _ in budgets]),
    ]
    ymax = max(1.3, max(max(v) for _, _, v in series) * 1.05)
    xmax = max(xs) or 1.0
    px = lambda x: L + (W - L - R) * x / xmax  # noqa: E731
    py = lambda y: T + (H - T - B) * (1 - y / ymax)  # noqa: E731
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">',
           f'<rect width="{W}" height="{H}" fill="white"/>',
           f'<line x1="{L}" y1="{py(0)}" x2="{W - R}" y2="{py(0)}" stroke="black"/>',
           f'<line x1="{L}" y1="{py(0)}" x2="{L}" y2="{T}" stroke="black"/>']
    for x in xs:
        out.append(f'<text x="{px(x):.1f}" y="{py(0) + 16:.1f}" text-anchor="middle">{x:g}</text>')
    y = 0.0
    while y <= ymax + 1e-9:
        out.append(f'<line x1="{L}" y1="{py(y):.1f}" x2="{W - R}" y2="{py(y):.1f}" stroke="#ddd"/>')
        out.append(f'<text x="{L - 6}" y="{py(y) + 4:.1f}" text-anchor="end">{y:.1f}</text>')
        y += 0.2
    out.append(f'<text x="{(L + W - R) / 2:.0f}" y="{H - 12}" text-anchor="middle">latency budget S (ms)</text>')
    out.append(f'<text x="14" y="{(T + H - B) / 2:.0f}" text-anchor="middle" transform="rotate(-90 14 {(T + H - B) / 2:.0f})">error x causal classical</text>')
    for i, (label, colour, vals) in enumerate(series):
        dash = ' stroke-dasharray="5,4"' if "worst" in label or "classical" in label else ""
        pts = " ".join(f"{px(x):.1f},{py(v):.1f}" for x, v in zip(xs, vals))
        out.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="2"{dash}/>')
        for x, v in zip(xs, vals):
            out.append(f'<circle cx="{px(x):.1f}" cy="{py(v):.1f}" r="3" fill="{colour}"/>')
        ly = T + 14 + 18 * i
        out.append(f'<line x1="{W - R + 10}" y1="{ly - 4}" x2="{W - R + 30}" y2="{ly - 4}" stroke="{colour}" stroke-width="2"{dash}/>')
        out.append(f'<text x="{W - R + 34}" y="{ly}">{label}</text>')
    out.append("</svg>")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out) + "\n")


def jobs_table(params: CueingParams, suite: dict, m: dict, preview_s: float = 1.0, measure: str = "rss") -> str:
    """Each job's candidates, scored as :func:`measure` scores (x the causal classical washout,
    geometric mean and worst case over the cases of ``m``): live links (causal: classical, roma,
    mpc; the mpc with a budget is the trade above) and logs / scripted flights (the whole future
    known: the mpc handed ``preview_s`` of it; classical and roma cannot use it)."""
    runs = {
        "classical (causal)": params.replace(algorithm="classical"),
        "roma (causal)": params.replace(algorithm="roma"),
        "mpc, causal": params.replace(algorithm="mpc", mpc_preview_s=0.0),
        f"mpc, {preview_s:g} s preview (logs, scripted)": params.replace(algorithm="mpc", mpc_preview_s=preview_s),
    }
    errs = {}
    for name, p in runs.items():
        for man, samples in suite.items():
            _, fr = simulate(p, samples)
            errs[(name, man)] = _errors_of_frames(fr)
    lines = ["", "each job's candidates, undelayed (x classical)", "", "| run | geometric mean | worst case | cases worse than classical |", "| --- | --- | --- | --- |"]
    for name in runs:
        rs = [_case_error(errs[(name, man)], axes, measure) / _case_error(m["classical"][(man, pair)], axes, measure) for man, pair, axes in m["cases"]]
        n_worse = sum(r > 1.0 + 1e-9 for r in rs)
        lines.append(f"| {name} | {geomean(rs):.2f} | {max(rs):.2f} | {n_worse} of {len(m['cases'])} |")
    return "\n".join(lines)


def family_table(params: CueingParams) -> str:
    """The onset family per flight (x classical, a flight's error the root sum of squares of its
    excited pair): the causal mpc, the per-flight causal bound and the joint causal bound at
    equal weights and weighted for the least geometric mean, with their geometric means and
    worst cases beside issue 26's causal targets."""
    family = onset_family()
    cols = {"classical": [], "causal mpc": [], "causal bound": []}
    axes_of = {}
    for name, samples in family.items():
        bound = causal_bound(params, samples, rate_weights=(1.0,))
        ref_f, ref_w = bound.solutions[0].ref_f_mps2, bound.solutions[0].ref_omega_radps
        axes = axes_of[name] = next(axes for _, axes in PAIRS if _pair_excited(axes[0], ref_f, ref_w))
        for kind, p in (("classical", params.replace(algorithm="classical")), ("causal mpc", params.replace(algorithm="mpc", mpc_preview_s=0.0))):
            cols[kind].append(_case_error(_errors_of_frames(simulate(p, samples)[1]), axes, "rss"))
        cols["causal bound"].append(_case_error(bound.errors[0], axes, "rss"))
    cl = cols["classical"]
    for kind, jb in (("joint bound, equal weights", joint_causal_bound(params, family)),
                     ("joint bound, least geomean", joint_bound_least_geomean(params, family, cl))):
        cols[kind] = [_case_error(jb.flight_errors(name), axes_of[name], "rss") for name in family]
    kinds = [k for k in cols if k != "classical"]
    ratios = {k: [v / c for v, c in zip(cols[k], cl)] for k in kinds}
    lines = ["", "the onset family: one causal controller cannot tell a step from a pulse until the pulse ends (x classical; "
             "a flight's error: the root sum of squares of its pair)", "",
             "| flight | classical (thr RMS) | " + " | ".join(kinds) + " | target |", "| --- | --- |" + " --- |" * (len(kinds) + 1)]
    for i, name in enumerate(family):
        lines.append(f"| {name} | {cl[i]:.2f} | " + " | ".join(f"{ratios[k][i]:.2f}" for k in kinds) + " | |")
    for label, f, target in (("geometric mean", geomean, TARGETS[0][1]), ("worst case", max, TARGETS[0][2])):
        lines.append(f"| {label} | | " + " | ".join(f"{f(ratios[k]):.2f}" for k in kinds) + f" | {target:.2f} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shortened manoeuvres and budgets 0, 50, 100 ms (to iterate)")
    ap.add_argument("--budgets", type=float, nargs="+", default=None, metavar="S", help="budgets in seconds")
    ap.add_argument("--only", nargs="+", default=None, metavar="NAME", help="only these manoeuvres")
    ap.add_argument("--independent", action="store_true", help="the flights the project does not tune on instead (random flight of other seeds, "
                    "the onset steps and pulses at 0.6x and 1.4x)")
    ap.add_argument("--svg", type=Path, default=None, help="also write the plot of the geometric means here")
    ap.add_argument("--measure", choices=MEASURES, default="rss", help="a case's error in the tables and the plot: the root sum of squares "
                    "of its two axes (rss, default: the whole cue of the pair) or their geometric mean (geomean); the summary gives both")
    ap.add_argument("--jobs", action="store_true", help="also each job's candidates: classical, roma, causal mpc, mpc with 1 s of preview")
    ap.add_argument("--family", action="store_true", help="only the onset family: classical, causal mpc, causal bound and the joint causal bound "
                    "per flight (seconds)")
    args = ap.parse_args()
    if args.family:
        print(family_table(CueingParams()))
        return 0
    budgets = tuple(args.budgets) if args.budgets else ((0.0, 0.05, 0.1) if args.quick else BUDGETS_S)
    suite = independent_suite() if args.independent else generated_suite(args.quick)
    if args.only:
        suite = {k: v for k, v in suite.items() if k in args.only}
    t0 = time.perf_counter()
    m = measure(CueingParams(), suite, budgets)
    print(f"\n{len(m['cases'])} cases, {len(suite)} manoeuvres{' (quick: shortened)' if args.quick else ''}, {time.perf_counter() - t0:.0f} s")
    print(tables(m, budgets, args.measure))
    if args.jobs:
        print(jobs_table(CueingParams(), suite, m, measure=args.measure))
    if args.svg is not None:
        svg_plot(m, budgets, args.svg, args.measure)
        print(f"\nplot: {args.svg}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
