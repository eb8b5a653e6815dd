"""``polarstar cue IN.csv -o OUT.csv``: run the cueing offline on a cue CSV, as fast as possible."""

from __future__ import annotations

import argparse
import sys
import time

from app.commands.common import add_cueing_arguments, params_from_args
from app.cuecsv import CueCsvError, FrameCsvWriter, read_cue_csv

HELP = "run the cueing offline on a cue CSV (t p q r fx fy fz) and write the per-tick cue CSV"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN.csv", help="input samples: t p q r fx fy fz [phi theta psi], SI, body FRD")
    parser.add_argument("-o", "--output", metavar="OUT.csv", required=True, help="output cue CSV, one row per 10 ms tick")
    add_cueing_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from app.cli import UsageError
    from cueing.pipeline import design, initial_state, step

    params = params_from_args(args)
    try:
        data = read_cue_csv(args.input)
    except CueCsvError as exc:
        raise UsageError(str(exc)) from None
    samples = data.samples
    started = time.perf_counter()
    coeffs = design(params)
    state = initial_state(params)
    dt = params.dt_s
    t0, t_end = samples[0].t_s, samples[-1].t_s
    n_ticks = int((t_end - t0) / dt + 1e-9) + 1
    i, n = 0, len(samples)
    peak = [0.0, 0.0, 0.0]
    try:
        writer = FrameCsvWriter(args.output)
    except CueCsvError as exc:
        raise UsageError(str(exc)) from None
    with writer:
        for k in range(n_ticks):
            t = t0 + k * dt
            j = i
            while j < n and samples[j].t_s <= t + 1e-9:
                j += 1
            state, frame = step(params, state, t, samples[i:j], coeffs)
            i = j
            writer.write(frame)
            for a in range(3):
                v = abs(frame.cab_rad[a])
                if v > peak[a]:
                    peak[a] = v
    elapsed = time.perf_counter() - started
    span = t_end - t0
    print(f"{args.input}: {data.summary()}; {state.resampler.rejected} rejected by the resampler", file=sys.stderr)
    print(
        f"{params.algorithm}: {n_ticks} ticks ({span:.1f} s) in {elapsed:.2f} s ({span / elapsed if elapsed > 0 else float('inf'):.0f}x real time) -> {args.output}; "
        f"peak |yaw| {peak[0] * 57.29578:.1f} deg, |pitch| {peak[1] * 57.29578:.1f} deg, |roll| {peak[2] * 57.29578:.1f} deg",
        file=sys.stderr,
    )
    return 0
