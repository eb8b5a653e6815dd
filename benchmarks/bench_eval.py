"""Offline evaluation throughput: ``cueing.evaluation.batch.evaluate`` against ``simulate`` + metrics,
both in one process on the built-in suite (the aerobatic flight, the onset suite, the manoeuvre
suite), the same candidates, alternating, with the machine's load average beside the figures.

    python benchmarks/bench_eval.py [--candidates 6] [--repeats 3] [--python]

Per-core throughput is ticks scored per second of this process's CPU time (one thread); the
ratio is fast / simulate. "cold" clears the remembered references first (each flight's resampler
pass is paid once per batch), "warm" is a tuning loop's steady state (new candidates, the same
flights again), "per pair" the same with one candidate and one flight per call (a worker pool's
tasks).
The numba compile (once per process) is timed apart. ``--python``: the fast loop uncompiled.
Target (the tune issue): at least 10x simulate per core, with equal outputs. The candidates run
the whole chain with its defaults: the drive stage (motor speed and acceleration limits) and the
azimuth gate on; a line says whether every candidate ran on the fast loop.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cueing.evaluation import batch  # noqa: E402
from cueing.evaluation.optimum import manoeuvre_suite  # noqa: E402
from cueing.evaluation.scenarios import aerobatic, onset_suite  # noqa: E402
from cueing.params import CueingParams  # noqa: E402


def suite() -> dict:
    return {"aerobatic": aerobatic(), **onset_suite(), **manoeuvre_suite()}


def candidates(k: int) -> list[CueingParams]:
    """Alternately ROMA and classical, spread over a few tuning knobs (deterministic)."""
    rng = np.random.default_rng(1)
    out = []
    for i in range(k):
        out.append(
            CueingParams(
                algorithm="roma" if i % 2 == 0 else "classical",
                sf_highpass_radps=float(rng.uniform(1.0, 5.0)),
                tilt_lowpass_radps=float(rng.uniform(2.0, 8.0)),
                tilt_scale=float(rng.uniform(0.5, 1.0)),
                onset_gain_kp=float(rng.uniform(2.0, 30.0)),
                rot_angle_washout_radps=float(rng.uniform(0.3, 2.0)),
            )
        )
    return out


def n_ticks(params: CueingParams, flights) -> int:
    """Ticks of one candidate's runs over ``flights`` (as simulate counts them)."""
    return sum(batch.presented_reference(params, f).rows.shape[0] for f in flights)


def cpu(fn):
    t0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - t0, time.perf_counter() - w0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--python", action="store_true", help="the fast loop uncompiled (no numba)")
    a = ap.parse_args(argv)
    compiled = False if a.python else None
    flights = list(suite().values())
    cands = candidates(a.candidates)
    ticks = n_ticks(cands[0], flights) * len(cands)
    print(f"suite: {len(flights)} flights, {ticks // len(cands)} ticks each candidate; {len(cands)} candidates (roma, classical alternately)")
    p0 = cands[0]
    covered = all(batch.fast_path_covers(p) for p in cands)
    print(f"chain: drive stage {p0.motor_speed_limit_radps * 57.29577951308232:.0f} deg/s, {p0.motor_accel_limit_radps2 * 57.29577951308232:.0f} deg/s^2, azimuth gate {p0.azimuth_gate_max_s} s; "
          f"{'every candidate on the fast loop' if covered else 'NOT every candidate on the fast loop (some through simulate)'}")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}  (cores: {os.cpu_count()})")
    compile_s = None
    if not a.python:
        _, c, w = cpu(lambda: batch.evaluate(cands[:1], [flights[1][:10]]))
        compile_s = w
        print(f"compile (once per process, numba): {w:.1f} s wall, {c:.1f} s CPU" if batch._compiled_loop() else "numba not installed: the plain-Python loop")
    slow_cpu, cold_cpu, warm_cpu, pair_cpu = [], [], [], []
    max_rel = 0.0
    for _ in range(a.repeats):
        expected, c, _ = cpu(lambda: np.array([[batch.evaluate_by_simulation(p, f) for f in flights] for p in cands]))
        slow_cpu.append(c)
        batch._REFERENCE_CACHE.clear()
        batch._CANDIDATES.clear()
        got, c, _ = cpu(lambda: batch.evaluate(cands, flights, compiled=compiled))
        cold_cpu.append(c)
        batch._CANDIDATES.clear()  # new candidates, known flights: a tuning loop's steady state
        got_warm, c, _ = cpu(lambda: batch.evaluate(cands, flights, compiled=compiled))
        warm_cpu.append(c)
        batch._CANDIDATES.clear()
        got_pairs, c, _ = cpu(lambda: np.array([[batch.evaluate([p], [f], compiled=compiled)[0, 0] for f in flights] for p in cands]))
        pair_cpu.append(c)
        for g in (got, got_warm, got_pairs):
            max_rel = max(max_rel, float(np.max(np.abs(g - expected) / np.maximum(np.abs(expected), 1e-300))))
    s, cold, warm, pairs = (float(np.median(x)) for x in (slow_cpu, cold_cpu, warm_cpu, pair_cpu))
    print(f"simulate + metrics : {ticks / s:12,.0f} ticks/s per core  ({1e6 * s / ticks:6.2f} us/tick, {s / len(cands):.2f} s per candidate over the suite)")
    print(f"evaluate, cold     : {ticks / cold:12,.0f} ticks/s per core  ({1e6 * cold / ticks:6.2f} us/tick)  ratio {s / cold:6.1f}x")
    print(f"evaluate, warm     : {ticks / warm:12,.0f} ticks/s per core  ({1e6 * warm / ticks:6.2f} us/tick)  ratio {s / warm:6.1f}x")
    print(f"evaluate, per pair : {ticks / pairs:12,.0f} ticks/s per core  ({1e6 * pairs / ticks:6.2f} us/tick)  ratio {s / pairs:6.1f}x  (one candidate and one flight per call, flights known)")
    print(f"outputs: largest relative difference {max_rel:.3g} ({'equal' if max_rel == 0.0 else 'not bit-equal'})")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}  (median of {a.repeats} alternating repeats, CPU time of this process)")
    if compile_s is not None:
        print(f"one candidate over the suite, warm: {warm / len(cands) * 1e3:.1f} ms CPU (+ {compile_s:.1f} s compile once per process)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
