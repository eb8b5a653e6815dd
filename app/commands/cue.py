"""``polarstar cue IN.csv -o OUT.csv``: run the cueing offline on a cue CSV, as fast as possible.

The input is streamed: rows are read, cued and handed to the writer as they come, so memory stays
bounded whatever the file's length (``benchmarks/bench_memory.py``). Classical and ROMA run on the
compiled chain in blocks of ticks (:mod:`cueing.offline`: the same numbers as the live path); so
does the MPC once a run has four minutes of ticks (:func:`cueing.offline.covers`: the live loop's
compiled MPC tick, within 1e-9 of the Python MPC), else tick by tick through
:func:`cueing.pipeline.iter_ticks` (plain Python: a short run's output does not depend on numba's
cache). The output is written as
``OUT.csv.partial`` and renamed into place when the run ends (``app/output_files.py``); Ctrl-C or
SIGTERM stops the run, flushes what was cued, keeps it as the partial file and prints the summary.
"""

from __future__ import annotations

import argparse
import gc
import itertools
import logging
import time

from app.commands.common import Progress, input_path, add_cueing_arguments, add_force_argument, params_from_args, preview_note, write_run_sidecar
from app.errors import UsageError
from app.output_files import AtomicOutput

log = logging.getLogger(__name__)

HELP = "run the cueing offline on a cue CSV (t p q r fx fy fz, or a cue output's ref_*) and write the per-tick cue CSV"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "input", metavar="IN.csv",
        help="input samples: t p q r fx fy fz [phi theta psi], SI, body FRD; or a cue output CSV (fly -o, replay -o: its t and ref_* "
             "columns); or sample:steady-turn, the sample flight shipped with polarstar",
    )
    parser.add_argument("-o", "--output", metavar="OUT.csv", required=True, help="output cue CSV, one row per 10 ms tick")
    add_force_argument(parser)
    add_cueing_arguments(parser)


def run(args: argparse.Namespace) -> int:
    with _StartUp() as start_up:
        return _run(args, start_up)


class _StartUp:
    """The garbage collector held off while a run starts, until :meth:`done`: the imports (numba's
    among them) and the compiled loops make some 80 000 objects that live as long as the run,
    and its collections over them took 40-60 ms of an hour's cue. :meth:`done` freezes what was
    made (``gc.freeze``: out of the collector's later scans, as the live loop's start is,
    app/run.py) and lets it collect again; leaving the context lets it collect in any case."""

    def __enter__(self) -> "_StartUp":
        self._was_enabled, self._open = gc.isenabled(), True
        gc.disable()
        return self

    def done(self) -> None:
        if self._open:
            gc.freeze()
            self._end()

    def _end(self) -> None:
        if self._open and self._was_enabled:
            gc.enable()
        self._open = False

    def __exit__(self, *exc) -> None:
        self._end()


def _run(args: argparse.Namespace, start_up: _StartUp) -> int:
    args.input = input_path(args.input)  # a typo fails here, before the numeric modules load
    params = params_from_args(args)
    from aircraft.cue_csv import CueCsvError, CueCsvStream
    from app.cuecsv import ParallelFrameCsvWriter
    from cueing import offline
    from cueing.pipeline import initial_state

    output = AtomicOutput(args.output, force=getattr(args, "force", False), inputs=[args.input, getattr(args, "config", None)])
    try:
        stream = CueCsvStream(args.input)
        blocks = stream.blocks()  # the samples as blocks of columns
        first = next(blocks)  # a file without one usable row fails here, before any output
    except CueCsvError as exc:
        raise UsageError(str(exc)) from None
    started = time.perf_counter()
    t0 = float(first.rows[0, 0])
    interrupted = False
    samples = itertools.chain([first], blocks)
    expected = _expected_ticks(stream, first.rows[:, 0], params.dt_s)
    run = _blocks(params, samples, expected)
    fast = run is not None
    tally = _Tally(initial_state(params), t0)
    with output:
        try:  # after the chain: the writer process inherits numba as loaded, and loads its formatter alone
            writer = ParallelFrameCsvWriter(output.path, compiled_numbers=offline.compiled_for(expected) is not False)
        except CueCsvError as exc:
            raise UsageError(str(exc)) from None
        start_up.done()
        with writer, Progress(args, total=1.0, desc="cue", unit="s sim") as bar:

            def progress(done_s: float) -> None:  # the total sim time, estimated from the share of the file read
                share = stream.bytes_read / stream.size_bytes if stream.size_bytes else 0.0
                if share > 0:
                    bar.set_total(max(done_s / share, done_s))
                bar.to(done_s)

            try:
                if fast:  # the compiled chain, in blocks of ticks (cueing/offline.py)
                    tally.blocks(run, writer, progress if bar.shown else None)
                else:
                    tally.frames(params, (b.sample(i) for b in samples for i in range(b.n)), writer, progress if bar.shown else None)
            except CueCsvError as exc:
                if "cannot write" in str(exc):
                    raise
                raise UsageError(str(exc)) from None
            except KeyboardInterrupt:  # Ctrl-C or SIGTERM (app.cli): flush, keep the partial file, summarise
                interrupted = True
                output.abandon()
                stream.close()
    if params.algorithm == "mpc" and not interrupted:  # the only algorithm a preview changes
        write_run_sidecar(args.output, params)
    elapsed = time.perf_counter() - started
    span = stream.last_t_s - t0
    n_ticks, peak = tally.ticks, tally.peak
    log.info("%s: %s; %d rejected by the resampler", args.input, stream.summary(), tally.state.resampler.rejected)
    log.info("%s: %s", params.algorithm, preview_note(params))
    dest = f"{output.partial} (interrupted: partial output)" if interrupted else args.output
    log.info(
        f"{params.algorithm}: {n_ticks} ticks ({span:.1f} s) in {elapsed:.2f} s ({span / elapsed if elapsed > 0 else float('inf'):.0f}x real time) -> {dest}; "
        f"peak |yaw| {peak[0] * 57.29578:.1f} deg, |pitch| {peak[1] * 57.29578:.1f} deg, |roll| {peak[2] * 57.29578:.1f} deg"
    )
    if interrupted:
        raise KeyboardInterrupt(output.kept().lstrip("; "))
    return 0



def _expected_ticks(stream, head_t_s, dt_s: float) -> float:
    """About how many ticks the input makes: its rows (the file's size over the bytes a row read
    so far) at the rate of its first samples (their times ``head_t_s``), over the tick."""
    if len(head_t_s) < 2 or head_t_s[-1] <= head_t_s[0] or not stream.rows_read:
        return 0.0
    rate_hz = (len(head_t_s) - 1) / float(head_t_s[-1] - head_t_s[0])
    rows = stream.size_bytes / max(stream.bytes_read / stream.rows_read, 1.0)
    return rows / rate_hz / dt_s


def _blocks(params, samples, n_ticks: float):
    """The run in blocks of ticks (:func:`cueing.offline.run_blocks`) where they run these
    parameters for a run of about ``n_ticks`` (:func:`cueing.offline.covers`: the MPC from four
    minutes of ticks on), else None (the run goes frame by frame)."""
    from cueing import offline

    if not offline.covers(params, n_ticks):
        return None
    try:
        return offline.run_blocks(params, samples, compiled=offline.compiled_for(n_ticks))
    except LookupError as exc:  # the MPC's arrays not available (another DAQP release): frame by frame, in Python
        log.warning("the compiled MPC is not available (%s); this run uses the plain-Python chain", exc)
        return None


class _Tally:
    """What a run has done so far (kept when it is interrupted): the pipeline's last state, the
    ticks written, the peak |yaw|, |pitch|, |roll| of the realised cab."""

    def __init__(self, state, t0_s: float):
        self.state, self.t0_s, self.ticks, self.peak = state, t0_s, 0, [0.0, 0.0, 0.0]

    def blocks(self, run, writer, progress) -> None:
        """The compiled chain's blocks (:func:`cueing.offline.run_blocks`) to the writer."""
        import numpy as np

        try:
            for block in run:
                writer.write_block(block)
                self.ticks += len(block.t)
                self.peak = [max(p, float(a)) for p, a in zip(self.peak, np.abs(block.chain[:, 0:3]).max(axis=0))]
                if progress is not None:
                    progress(float(block.t[-1]) - self.t0_s)
        finally:
            self.state = run.state  # after the last block written (made once: it is the resampler's whole buffer)

    def frames(self, params, samples, writer, progress) -> None:
        """The run frame by frame to the writer (:func:`cueing.pipeline.iter_ticks`: a short MPC run)."""
        from cueing.pipeline import iter_ticks

        def python_frames():
            for self.state, frame in iter_ticks(params, samples, self.state):
                yield frame

        self._write_frames(python_frames(), writer, progress)

    def _write_frames(self, frames, writer, progress) -> None:
        peak = self.peak
        for frame in frames:
            writer.write(frame)
            self.ticks += 1
            if self.ticks % 100 == 0 and progress is not None:
                progress(frame.t_s - self.t0_s)
            y, p, r = frame.cab_rad
            if y > peak[0] or -y > peak[0]:
                peak[0] = abs(y)
            if p > peak[1] or -p > peak[1]:
                peak[1] = abs(p)
            if r > peak[2] or -r > peak[2]:
                peak[2] = abs(r)
