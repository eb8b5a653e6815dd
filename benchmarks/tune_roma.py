"""Tune ROMA's ks (tilt scale), Kp, Ke and the damped onset by measurement; print the tables.

    python benchmarks/tune_roma.py [--quick]

Scores on the onset suite and the built-in aerobatic flight (cueing.evaluation.scenarios):
- onset: RMSE of the tangential cue at the head (-l alpha, +l alpha) against the high-passed
  reference, x and y (the paper's measure, Figs. 11-14);
- whole: RMSE of the whole specific force at the head (gravity included) against the reference.
The defaults in cueing/params.py are the ones this prints as best (see docs/cueing.md).
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.report import Run, onset_reference, tangential_cue  # noqa: E402
from cueing.params import DEFAULT_PARAMS  # noqa: E402
from cueing.pipeline import simulate  # noqa: E402
from cueing.evaluation.scenarios import aerobatic, onset_suite  # noqa: E402


def score(params, flights) -> tuple[float, float]:
    onset, whole = [], []
    for samples in flights.values():
        run = Run("x", params, simulate(params, samples)[1])
        e_on = sum(np.mean((tangential_cue(run, a) - onset_reference(run, a)) ** 2) for a in (0, 1))
        ref = run.col("ref_specific_force_mps2")[:, :2]
        cab = run.col("cab_specific_force_mps2")[:, :2]
        onset.append(np.sqrt(e_on))
        whole.append(np.sqrt(np.mean(np.sum((cab - ref) ** 2, axis=1))))
    return float(np.mean(onset)), float(np.mean(whole))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    flights = dict(onset_suite())
    if not args.quick:
        flights["aerobatic"] = aerobatic()
    cl = score(DEFAULT_PARAMS.replace(algorithm="classical"), flights)
    print(f"classical: onset {cl[0]:.3f}  whole {cl[1]:.3f}")
    paper = score(DEFAULT_PARAMS.replace(onset_mode="paper"), flights)
    print(f"roma (paper's literal onset, eqs. 14/20): onset {paper[0]:.3f}  whole {paper[1]:.3f}")
    print(f"roma (defaults): onset {score(DEFAULT_PARAMS, flights)[0]:.3f}")
    print("\nks (tilt scale) by the whole specific force, classical:")
    for ks in (0.4, 0.6, 0.8, 1.0):
        s = score(DEFAULT_PARAMS.replace(algorithm="classical", tilt_scale=ks), flights)
        print(f"  ks={ks:.1f}: whole {s[1]:.3f}  onset {s[0]:.3f}")
    grid = itertools.product((10.0, 30.0, 100.0), (0.0, 4.0, 10.0), (2.0, 3.0, 4.0), (0.5, 1.0)) if not args.quick else itertools.product((30.0,), (4.0,), (3.0,), (1.0,))
    rows = []
    for kp, ke, wn, env in grid:
        p = DEFAULT_PARAMS.replace(onset_gain_kp=kp, onset_decay_ke=ke, onset_washout_radps=wn, onset_envelope_s=env)
        rows.append((*score(p, flights), kp, ke, wn, env))
    rows.sort()
    print("\nROMA damped onset, best by the onset measure (ratio to classical):")
    print("  onset  (ratio)  whole  (ratio)   Kp    Ke   wn   env")
    for on, wh, kp, ke, wn, env in rows[:10]:
        print(f"  {on:.3f} ({on / cl[0]:.2f})  {wh:.3f} ({wh / cl[1]:.2f})  {kp:5.0f} {ke:5.1f} {wn:4.1f} {env:4.1f}")


if __name__ == "__main__":
    main()
