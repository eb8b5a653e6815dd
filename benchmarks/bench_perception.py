"""Figures for the perception-based evaluation (issue 8): run as ``python benchmarks/bench_perception.py``.

Prints: the per-tick cost of the vestibular bank and of the live perceived error (the dashboard's
10 ms path), the cost of the record metrics on a 30-minute record, the OMCT wall time per
algorithm, and the OMCT's headline numbers for the default parameters.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from cueing.evaluation import metrics, omct, perception
from cueing.params import DEFAULT_PARAMS
from cueing.types import CueFrame

DT = 0.01


def per_call_us(fn, n):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    coeffs = perception.design_vestibular(DT)
    state = perception.vestibular_initial_state(coeffs)
    f, w = (0.3, -0.2, -9.7), (0.01, 0.02, 0.03)
    box = [state]

    def tick():
        box[0], _ = perception.vestibular_step(coeffs, box[0], f, w)

    runs = [per_call_us(tick, 20000) for _ in range(5)]
    print(f"vestibular_step (6 channels): median {statistics.median(runs):.1f} us/tick")

    frame = CueFrame(0.0, f, w, (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0.1, 0.0, -9.8), (0.0, 0.01, 0.0), (1, 1, 1), ("", "", ""), False, 0)
    pstate = [metrics.perceived_error_initial_state(coeffs, frame)]

    def live():
        pstate[0], _ = metrics.perceived_error_step(coeffs, pstate[0], frame)

    runs = [per_call_us(live, 10000) for _ in range(5)]
    print(f"perceived_error_step (aircraft + cab): median {statistics.median(runs):.1f} us/tick")

    n = 30 * 60 * 100
    rng = np.random.default_rng(0)
    t = np.arange(n) * DT
    rf = np.column_stack([np.sin(0.3 * t), np.cos(0.2 * t), np.full(n, -9.80665)]) + 0.05 * rng.standard_normal((n, 3))
    rw = 0.1 * np.column_stack([np.sin(0.5 * t), np.sin(0.7 * t), np.sin(0.11 * t)])
    cf, cw = 0.7 * np.roll(rf, 7, axis=0), 0.8 * np.roll(rw, 4, axis=0)
    ang = 0.2 * np.column_stack([np.sin(0.05 * t), np.sin(0.3 * t), np.cos(0.2 * t)])
    t0 = time.perf_counter()
    m = metrics.cue_metrics(rf, rw, cf, cw, ang, DT)
    print(f"cue_metrics on a 30-min record ({n} ticks): {time.perf_counter() - t0:.2f} s "
          f"(lag q found {m.raw['q'].lag_s:.3f} s, true 0.040 s)")

    tables = {}
    for alg in ("classical", "roma"):
        t0 = time.perf_counter()
        tables[alg] = omct.omct_table(params=DEFAULT_PARAMS.replace(algorithm=alg))
        print(f"omct_table({alg}): {time.perf_counter() - t0:.1f} s for {len(tables[alg].points)} points")
    for alg, tab in tables.items():
        pr = {round(p.omega_radps, 2): p for p in tab.for_path("pitch_rate")}
        su = {round(p.omega_radps, 2): p for p in tab.for_path("surge")}
        sat = sorted({p.path for p in tab.saturated_points})
        print(
            f"{alg}: pitch rate gain/phase at 1 rad/s {pr[1.0].gain:.3f}/{pr[1.0].phase_deg:.0f} deg, "
            f"at 10 rad/s {pr[10.0].gain:.3f}/{pr[10.0].phase_deg:.0f} deg; "
            f"surge at 0.1 rad/s {su[0.1].gain:.3f}/{su[0.1].phase_deg:.0f} deg, at 10 rad/s {su[10.0].gain:.3f}/{su[10.0].phase_deg:.0f} deg; "
            f"paths with limits acting: {', '.join(sat) or 'none'}"
        )


if __name__ == "__main__":
    main()
