"""How well can the best causal linear time-invariant tilt filter cue? A feasibility measure for
live cueing (no product feature): per cue pair (surge: f_x, q on pitch; sway: f_y, p on roll) a
causal FIR filter from the pair's reference to the cab's tilt, fitted by least squares of the
head-cue error on the optimum's model linearised about level (the same per-tick cost in the same
threshold units: 0.17 m/s^2, 3 deg/s), the platform's bounds hard constraints on the training
flights (``cueing.evaluation.causal_filter``).

    python benchmarks/bench_causal_filter.py                # fit on the generated suite, score on it, the independent flights and the onset family
    python benchmarks/bench_causal_filter.py --taps 500     # another filter length (ticks at 100 Hz; default 300: 3 s)
    python benchmarks/bench_causal_filter.py --no-worst     # only the plain least-squares fit (seconds)
    python benchmarks/bench_causal_filter.py --no-logs      # without the real flight logs

Training: the generated suite of ``bench_latency.py`` (``manoeuvre_suite`` and ``onset_suite``).
Each excited case (a flight's cue pair) weighs one over its ticks times the classical washout's
error on it squared, so the fit minimises the mean squared ratio to classical. Two fits:

- ``fir``: that least squares alone;
- ``fir, r <= 1``: the same with no training case worse than classical (each case's cost at
  most the classical washout's: second-order cones).

Scored causally on the training suite, on the independent flights of ``bench_latency.py
--independent`` (random flight of other seeds, the onset steps and pulses at 0.6x and 1.4x) and
on the onset family (``onset_family``: a step and pulses of 0.3 s and 1 s sharing their onset).
Each fit twice: on the model (its angle the target of the platform limiter, hardware bounds, the
exact head cues with the classical run's yaw, as the causal bound is scored), and, as ``<fit>,
chain``, through the whole chain (``simulate_through_chain``: the filter as the chain's targets
stage, the AWF, the azimuth gate, the feasible motion and the drives after it, as the classical
washout and the mpc are scored). A case's error is the root sum of
squares of its pair's two axes' threshold RMS; figures are x the causal classical washout
(``algorithm = "classical"``, the whole chain), beside the causal mpc (``mpc_preview_s = 0``)
and the per-flight causal bound at rate weight 1 (``causal_bound``); on the onset family also
the joint causal bound (``joint_causal_bound``: equal weights, and weighted for the least
geometric mean). Then the real flight logs (the ArduPilot tlog and the PX4 ULog of tests/data,
replayed causally, as ``bench_targets.py`` scores them), and each filter's step and pulse
responses. Prints figures only.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from bench_latency import PAIRS, generated_suite, independent_suite  # noqa: E402
from cueing.evaluation import metrics  # noqa: E402
from cueing.evaluation.causal_filter import PITCH, ROLL, fit_causal_filter, pair_reference, run_filter, simulate_through_chain  # noqa: E402
from cueing.evaluation.joint import joint_bound_least_geomean, joint_causal_bound  # noqa: E402
from cueing.evaluation.optimum import _errors_of_frames, _pair_excited, causal_bound, geomean  # noqa: E402
from cueing.evaluation.scenarios import onset_family  # noqa: E402
from cueing.params import CueingParams  # noqa: E402
from cueing.pipeline import simulate  # noqa: E402

AXIS_OF_PAIR = {"long": PITCH, "lat": ROLL}


def _rss(e: dict, axes) -> float:
    return math.sqrt(sum(e[a] ** 2 for a in axes))


def flights(params: CueingParams, suite: dict, mpc: bool = True) -> dict:
    """Per flight: the reference at the ticks, the classical run's yaw, and the classical, causal
    mpc and causal bound (rate weight 1) errors per cue axis; its excited cases ``(pair, axes)``."""
    out = {}
    for name, samples in suite.items():
        _, fr = simulate(params.replace(algorithm="classical"), samples)
        cols = metrics.columns_from_frames(fr)
        rf = np.column_stack([cols[c] for c in metrics.REF_F_COLUMNS])
        rw = np.column_stack([cols[c] for c in metrics.REF_OMEGA_COLUMNS])
        d = {"ref_f": rf, "ref_w": rw, "yaw": np.asarray(cols["yaw"]), "classical": _errors_of_frames(fr),
             "cases": [(pair, axes) for pair, axes in PAIRS if _pair_excited(axes[0], rf, rw)]}
        if mpc:
            d["causal mpc"] = _errors_of_frames(simulate(params.replace(algorithm="mpc", mpc_preview_s=0.0), samples)[1])
        d["causal bound"] = causal_bound(params, samples, rate_weights=(1.0,)).errors[0]
        out[name] = d
    return out


def fit(params: CueingParams, train: dict, taps: int, worst_ratio=None) -> list:
    """One filter per tilt axis, fitted on the training flights' excited cases of its pair."""
    filters = []
    for pair, axes in PAIRS:
        ax = AXIS_OF_PAIR[pair]
        cases = [d for d in train.values() if any(p == pair for p, _ in d["cases"])]
        refs = [pair_reference(ax, d["ref_f"], d["ref_w"]) for d in cases]
        scales = [_rss(d["classical"], axes) for d in cases]
        filters.append(fit_causal_filter(params, ax, refs, taps=taps, scales=scales, worst_ratio=worst_ratio))
    return filters


def score(params: CueingParams, fl: dict, fits: dict, samples: dict) -> dict:
    """Each fit's errors per flight into ``fl``: on the model (causal run, limiter after the filter)
    and through the whole chain (``"<fit>, chain"``: the filter as the chain's targets stage)."""
    for name, d in fl.items():
        d["limited"] = {}
        for label, filters in fits.items():
            run = run_filter(params, filters, d["ref_f"], d["ref_w"], d["yaw"])
            d[label] = run.errors
            d["limited"][label] = sum(run.limited_ticks.values())
            d[f"{label}, chain"] = _errors_of_frames(simulate_through_chain(params, filters, samples[name]))
    return fl


def table(title: str, fl: dict, kinds: list[str]) -> str:
    lines = ["", title, "", "| case | classical (thr RMS) | " + " | ".join(kinds) + " | ticks limited |", "| --- | --- |" + " --- |" * (len(kinds) + 1)]
    ratios = {k: [] for k in kinds}
    for name, d in fl.items():
        for pair, axes in d["cases"]:
            cl = _rss(d["classical"], axes)
            rs = [_rss(d[k], axes) / cl for k in kinds]
            for k, r in zip(kinds, rs):
                ratios[k].append(r)
            lim = ", ".join(str(d["limited"][k]) for k in kinds if k in d["limited"])
            lines.append(f"| {name} {pair} | {cl:.2f} | " + " | ".join(f"{r:.2f}" for r in rs) + f" | {lim} |")
    for label, f in (("geometric mean", geomean), ("worst case", max)):
        lines.append(f"| {label} | | " + " | ".join(f"{f(ratios[k]):.2f}" for k in kinds) + " | |")
    n = len(next(iter(ratios.values())))
    lines.append("| cases worse than classical | | " + " | ".join(f"{sum(r > 1 + 1e-9 for r in ratios[k])} of {n}" for k in kinds) + " | |")
    return "\n".join(lines)


def family_joint(params: CueingParams, fam: dict) -> None:
    """The joint causal bound of the onset family into its flights (equal weights, least geomean)."""
    family = {name: d["samples"] for name, d in fam.items()}
    cl = [_rss(d["classical"], d["cases"][0][1]) for d in fam.values()]
    for label, jb in (("joint bound", joint_causal_bound(params, family)), ("joint bound, least geomean", joint_bound_least_geomean(params, family, cl))):
        for name, d in fam.items():
            d[label] = jb.flight_errors(name)


def responses(filters, dt_s: float) -> str:
    """Each filter's tilt for a unit specific-force step and for 0.3 s and 1 s unit pulses
    (deg per m/s^2; full gravity tilt is 1/g = 5.84 deg per m/s^2)."""
    times = (0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 5.0)
    lines = ["", "the fitted filters' tilt for a specific force of 1 m/s^2 from t = 0 (deg; full gravity tilt 5.84 deg, "
             "sign as the filter tilts for +f: pitch nose-up, roll for +f_y)", "",
             "| filter | input | " + " | ".join(f"{t:g} s" for t in times) + " | least | most |",
             "| --- | --- |" + " --- |" * (len(times) + 2)]
    n = int(round(6.0 / dt_s))
    t = np.arange(n) * dt_s
    for label, fs in filters.items():
        for f in fs:
            for inp, u in (("step", np.ones(n)), ("pulse 0.3 s", (t < 0.3).astype(float)), ("pulse 1 s", (t < 1.0).astype(float))):
                x = np.degrees(f.angle(u, np.zeros(n)))
                lines.append(f"| {label} {f.axis.name} | {inp} | " + " | ".join(f"{x[int(round(s / dt_s)) - 1]:.2f}" for s in times)
                             + f" | {x.min():.2f} | {x.max():.2f} |")
    return "\n".join(lines)


def log_table(params: CueingParams, fits: dict, mpc: bool = True) -> str:
    """The real flight logs (the ArduPilot tlog, the airborne part of the PX4 ULog), replayed
    causally: each fit through the chain beside the classical washout and the causal mpc,
    threshold RMS against the recorded aircraft per cue axis (as ``bench_targets.py
    --causal-trade`` scores the logs). Per pair (long: f_x, q; lat: f_y, p) the root sum of
    squares, as the suites score a case, x classical and their geometric mean; beside it the
    geometric mean over the four axes, x classical."""
    from aircraft.logs import read_log, read_ulog, time_window
    from bench_targets import AXES, TLOG, ULOG, ULOG_WINDOW_S, causal_frames, errors_against

    logs = {"ArduPilot tlog (4 Hz)": list(read_log(TLOG).samples),
            "PX4 ULog, airborne": list(time_window(read_ulog(ULOG), *ULOG_WINDOW_S).samples)}
    lines = ["", "real flight logs, replayed causally (not trained on; threshold RMS against the recorded aircraft)", "",
             "| log | run | " + " | ".join(AXES) + " | long x classical | lat x classical | pairs' geomean | axes' geomean x classical |",
             "| --- | --- |" + " --- |" * (len(AXES) + 4)]
    for log_name, samples in logs.items():
        runs = {"classical": causal_frames(params.replace(algorithm="classical"), samples)}
        if mpc:
            runs["causal mpc"] = causal_frames(params.replace(algorithm="mpc", mpc_preview_s=0.0), samples)
        runs.update({f"{label}, chain": simulate_through_chain(params, filters, samples) for label, filters in fits.items()})
        scores = {name: errors_against(frames, samples) for name, frames in runs.items()}
        base = scores["classical"]
        for name, e in scores.items():
            pairs = [_rss(e, axes) / _rss(base, axes) for _, axes in PAIRS]
            axes_ratio = geomean(e[a] for a in AXES) / geomean(base[a] for a in AXES)
            lines.append(f"| {log_name} | {name} | " + " | ".join(f"{e[a]:.2f}" for a in AXES)
                         + "".join(f" | {r:.3f}" for r in pairs) + f" | {geomean(pairs):.3f} | {axes_ratio:.3f} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--taps", type=int, default=300, help="FIR taps per input (ticks; default 300: 3 s at 100 Hz)")
    ap.add_argument("--no-worst", action="store_true", help="only the plain least-squares fit (no per-case cones)")
    ap.add_argument("--no-mpc", action="store_true", help="leave out the causal mpc")
    ap.add_argument("--no-logs", action="store_true", help="leave out the real flight logs")
    args = ap.parse_args()
    params = CueingParams()
    t0 = time.perf_counter()
    suites = {"train": generated_suite(), "independent": independent_suite(), "family": onset_family()}
    train, indep, fam = (flights(params, s, not args.no_mpc) for s in suites.values())
    fam_samples = suites["family"]
    for name, d in fam.items():
        d["samples"] = fam_samples[name]
    t1 = time.perf_counter()
    fits = {"fir": fit(params, train, args.taps)}
    if not args.no_worst:
        fits["fir, r <= 1"] = fit(params, train, args.taps, worst_ratio=1.0)
    t2 = time.perf_counter()
    for fl, samples in zip((train, indep, fam), suites.values()):
        score(params, fl, fits, samples)
    family_joint(params, fam)
    t3 = time.perf_counter()
    kinds = list(fits) + [f"{f}, chain" for f in fits] + ([] if args.no_mpc else ["causal mpc"]) + ["causal bound"]
    print(f"references, classical, mpc and bounds {t1 - t0:.0f} s; fits {t2 - t1:.0f} s ({args.taps} taps per input, "
          f"{args.taps * params.dt_s:g} s); scoring and the joint bounds {t3 - t2:.0f} s")
    for f in fits.values():
        print("  " + "; ".join(f"{x.axis.name}: {x.constraint_rows} bound rows" for x in f))
    how = "x classical; a case's error: the root sum of squares of its pair; ticks limited: the limiter changed the filter's angle, per fit"
    print(table(f"training: the generated suite ({how})", train, kinds))
    print(table(f"independent flights, not trained on ({how})", indep, kinds))
    print(table(f"the onset family, not trained on ({how})", fam, kinds + ["joint bound", "joint bound, least geomean"]))
    if not args.no_logs:
        print(log_table(params, fits, not args.no_mpc))
    print(responses(fits, params.dt_s))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
