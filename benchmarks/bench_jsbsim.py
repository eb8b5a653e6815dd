"""Real-time factor of a headless ``polarstar fly``: JSBSim + autopilot + cueing, and its parts.

    python benchmarks/bench_jsbsim.py [--manoeuvre steady-turn] [--duration 60] [--repeat 3]

Prints, for one 60 s manoeuvre (best of ``--repeat`` runs, wall clock):
- JSBSim alone (trimmed, no pilot), and JSBSim flown by the manoeuvre autopilot;
- the cueing pipeline alone on the recorded samples (``cueing.pipeline.simulate``);
- the whole headless fly (source stepped tick by tick + pipeline), without and with the cue CSV.
Target (issue 4): the whole headless fly at >= 100x real time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from aircraft.jsbsim_source import JSBSimSource  # noqa: E402
from aircraft.manoeuvres import get_manoeuvre, make_manoeuvre_source, profile_for  # noqa: E402
from app.commands.fly import fly_headless  # noqa: E402
from app.cuecsv import FrameCsvWriter  # noqa: E402
from cueing.params import DEFAULT_PARAMS  # noqa: E402
from cueing.pipeline import simulate  # noqa: E402


def best(fn, repeat):
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return min(times), result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--manoeuvre", default="steady-turn")
    ap.add_argument("--aircraft", default=None)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    m = get_manoeuvre(args.manoeuvre)
    aircraft = args.aircraft or m.aircraft
    d = args.duration
    params = DEFAULT_PARAMS
    print(f"{args.manoeuvre} on {aircraft}, {d:g} s sim, {params.algorithm}, best of {args.repeat} (wall clock, {os.cpu_count()} CPUs shared)")

    def bare():
        with JSBSimSource.aircraft(aircraft, profile_for(aircraft).cruise, duration_s=d) as s:
            return list(s)

    def piloted():
        with make_manoeuvre_source(args.manoeuvre, aircraft, duration_s=d) as s:
            return list(s)

    t_bare, _ = best(bare, args.repeat)
    t_pilot, samples = best(piloted, args.repeat)
    t_cue, (_, frames) = best(lambda: simulate(params, samples), args.repeat)

    def fly(csv_path=None):
        with make_manoeuvre_source(args.manoeuvre, aircraft, duration_s=d) as s:
            if csv_path is None:
                return fly_headless(s, params)
            with FrameCsvWriter(csv_path) as w:
                return fly_headless(s, params, on_frame=w.write)

    t_fly, (_, n_ticks) = best(fly, args.repeat)
    with tempfile.TemporaryDirectory() as tmp:
        t_fly_csv, _ = best(lambda: fly(os.path.join(tmp, "out.csv")), args.repeat)

    rows = [
        ("JSBSim alone (trimmed, no pilot, 120 Hz)", t_bare),
        ("JSBSim + manoeuvre autopilot", t_pilot),
        (f"cueing pipeline alone ({len(frames)} ticks of {params.dt_s * 1000:g} ms)", t_cue),
        ("headless fly: JSBSim + autopilot + cueing", t_fly),
        ("headless fly + cue CSV (polarstar fly --no-view -o)", t_fly_csv),
    ]
    for label, t in rows:
        print(f"  {label:<55} {t * 1000:8.1f} ms  {d / t:7.0f}x real time")
    print(f"  per tick: pipeline {t_cue / len(frames) * 1e6:.0f} us, whole fly {t_fly / n_ticks * 1e6:.0f} us; "
          f"JSBSim share of the fly {t_pilot / t_fly * 100:.0f} %")
    print(f"target >= 100x for the headless fly: {'met' if d / t_fly_csv >= 100 else 'NOT met'} ({d / t_fly_csv:.0f}x with CSV)")


if __name__ == "__main__":
    main()
