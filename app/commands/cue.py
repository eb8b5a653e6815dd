"""``polarstar cue IN.csv -o OUT.csv``: run the cueing offline on a cue CSV, as fast as possible."""

from __future__ import annotations

import argparse
import logging
import time

from aircraft.cue_csv import CueCsvError, read_cue_csv
from app.commands.common import Progress, add_cueing_arguments, params_from_args, preview_note, write_run_sidecar
from app.cuecsv import ParallelFrameCsvWriter
from app.errors import UsageError

log = logging.getLogger(__name__)

HELP = "run the cueing offline on a cue CSV (t p q r fx fy fz) and write the per-tick cue CSV"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN.csv", help="input samples: t p q r fx fy fz [phi theta psi], SI, body FRD")
    parser.add_argument("-o", "--output", metavar="OUT.csv", required=True, help="output cue CSV, one row per 10 ms tick")
    add_cueing_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from cueing.pipeline import initial_state, iter_ticks

    params = params_from_args(args)
    try:
        data = read_cue_csv(args.input)
    except CueCsvError as exc:
        raise UsageError(str(exc)) from None
    samples = data.samples
    started = time.perf_counter()
    t0, t_end = samples[0].t_s, samples[-1].t_s
    state = initial_state(params)
    n_ticks = 0
    peak = [0.0, 0.0, 0.0]
    try:
        writer = ParallelFrameCsvWriter(args.output)
    except CueCsvError as exc:
        raise UsageError(str(exc)) from None
    with writer, Progress(args, total=t_end - t0, desc="cue", unit="s sim") as bar:
        for state, frame in iter_ticks(params, samples, state):
            writer.write(frame)
            n_ticks += 1
            if n_ticks % 100 == 0:
                bar.to(frame.t_s - t0)
            y, p, r = frame.cab_rad
            if y > peak[0] or -y > peak[0]:
                peak[0] = abs(y)
            if p > peak[1] or -p > peak[1]:
                peak[1] = abs(p)
            if r > peak[2] or -r > peak[2]:
                peak[2] = abs(r)
    if params.algorithm == "mpc":  # the only algorithm a preview changes
        write_run_sidecar(args.output, params)
    elapsed = time.perf_counter() - started
    span = t_end - t0
    log.info("%s: %s; %d rejected by the resampler", args.input, data.summary(), state.resampler.rejected)
    log.info("%s: %s", params.algorithm, preview_note(params))
    log.info(
        f"{params.algorithm}: {n_ticks} ticks ({span:.1f} s) in {elapsed:.2f} s ({span / elapsed if elapsed > 0 else float('inf'):.0f}x real time) -> {args.output}; "
        f"peak |yaw| {peak[0] * 57.29578:.1f} deg, |pitch| {peak[1] * 57.29578:.1f} deg, |roll| {peak[2] * 57.29578:.1f} deg"
    )
    return 0
