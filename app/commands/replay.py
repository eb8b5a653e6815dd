"""``polarstar replay LOG``: a flight log (.tlog, dataflash .bin/.log, PX4 .ulg, cue CSV) through the cueing.

``--speed 0`` (the default with ``--no-view``) runs as fast as possible; ``--speed 1`` paces the
ticks in real time, ``--speed X`` plays the log X times faster (the samples are restamped, so the
pilot would feel the motion X times faster). ``--speed 1`` and ``--speed 0`` give the same frames.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import math
import time
from pathlib import Path
from typing import Callable

from app.commands.common import Progress, RunSink, input_path, add_cueing_arguments, add_force_argument, live_options, params_from_args, preview_note, write_run_sidecar
from app.errors import UsageError
from app.output_files import AtomicOutput

log = logging.getLogger(__name__)

HELP = "replay a flight log (.tlog, dataflash .bin/.log, PX4 .ulg, cue CSV) through the cueing"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", help="MAVLink .tlog, ArduPilot .bin/.log, PX4 .ulg, cue .csv (input or output), or sample:steady-turn")
    parser.add_argument("--speed", type=float, default=None, metavar="X", help="1 = real time, 0 = as fast as possible (default: 0 with --no-view, else 1)")
    parser.add_argument("--start", type=float, default=0.0, metavar="S", help="start S seconds after the log's first sample (default 0)")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="play only S seconds from --start (default: to the end)")
    parser.add_argument("-o", "--output", metavar="OUT.csv", default=None, help="write the per-tick cue CSV here")
    add_force_argument(parser)
    parser.add_argument("--no-view", action="store_true", help="run headless (no dashboard)")
    parser.add_argument(
        "--ulog-imu", choices=("auto", "filtered", "raw"), default="auto",
        help="PX4 .ulg: filtered = vehicle_acceleration + vehicle_angular_velocity, raw = sensor_combined (default auto: filtered if logged)",
    )
    add_cueing_arguments(parser)
    from app.live_options import add_live_arguments

    add_live_arguments(parser)


def replay_offline(samples, params, on_frame: Callable, progress: Callable[[float], None] | None = None) -> int:
    """Every tick back to back through the live runtime (the same code as a paced run); returns
    ticks. ``progress(run_time_s)`` is called every 100 ticks."""
    from app.runtime import LiveRuntime
    from app.sources import IteratorSource

    rt = LiveRuntime(lambda: IteratorSource(samples, name="replay"), params)
    n = 0
    try:
        while True:
            frame = rt.step(n)
            n += 1
            if frame is not None:
                on_frame(frame)
            if progress is not None and n % 100 == 0:
                progress(rt.t_s)
            if rt.source.status().finished:
                break
    finally:
        rt.close()
    return n


def replay_blocks(samples, params, on_block: Callable, progress: Callable[[float], None] | None = None) -> int:
    """:func:`replay_offline` on the compiled chain (:func:`cueing.offline.run_blocks`), for a
    non-empty list of samples and parameters it runs (:func:`cueing.offline.covers`): the same
    ticks (run time from 0, each sample delivered at its time less the first's, to the tick that
    delivers the last) and frames, handed over as blocks of columns; returns the ticks."""
    from cueing import offline

    dt_ns, last_run_t = round(params.dt_s * 1e9), samples[-1].t_s - samples[0].t_s
    k = max(0, int(last_run_t * 1e9 // dt_ns) - 1)
    while k * dt_ns / 1e9 + 1e-9 < last_run_t:  # the first tick at or after the last sample's run time
        k += 1
    run = offline.run_blocks(params, samples, t_start_s=0.0, n_ticks=k + 1, arrival_offset_s=samples[0].t_s, compiled=offline.compiled_for(k + 1))
    for block in run:
        on_block(block)
        if progress is not None:
            progress(float(block.t[-1]))
    return run.ticks


class _Peaks:
    def __init__(self) -> None:
        self.peak = [0.0, 0.0, 0.0]
        self.stale = 0
        self.ticks = 0

    def add_block(self, block) -> None:
        import numpy as np

        self.ticks += len(block.t)
        self.stale += int(np.count_nonzero(block.stale))
        self.peak = [max(p, float(a)) for p, a in zip(self.peak, np.abs(block.chain[:, 0:3]).max(axis=0))]

    def add(self, frame) -> None:
        self.ticks += 1
        self.stale += bool(frame.stale)
        for a in range(3):
            v = abs(frame.cab_rad[a])
            if v > self.peak[a]:
                self.peak[a] = v

    __call__ = add


def run(args: argparse.Namespace, *, clock=None) -> int:
    args.log = input_path(args.log)
    from aircraft.logs import LogError, check_window, describe, read_log, time_window
    from app.run import run_live  # imported before the clock starts (scipy is slow to load)
    from app.sources import IteratorSource

    from app.run import device_flags

    view = not args.no_view
    devices = device_flags(args)
    speed = args.speed if args.speed is not None else (1.0 if view or devices else 0.0)
    if not (math.isfinite(speed) and speed >= 0):
        raise UsageError(f"--speed must be >= 0 (0 = as fast as possible), got {args.speed!r}")
    if devices and speed == 0:
        raise UsageError(f"{' and '.join(devices)} drive a rig in real time: --speed 0 (as fast as possible) cannot; use --speed 1 (or any X > 0)")
    live = live_options(args)
    params = params_from_args(args)
    output = AtomicOutput(args.output, force=getattr(args, "force", False), inputs=[args.log, getattr(args, "config", None)]) if args.output else None
    start_s, duration_s = getattr(args, "start", 0.0), getattr(args, "duration", None)
    try:
        check_window(start_s, duration_s)
        flight = read_log(args.log, ulog_imu=args.ulog_imu)
        log.info("%s", describe(flight))
        if start_s or duration_s is not None:
            flight = time_window(flight, start_s, duration_s)
            log.info("playing %.1f s from %g s in (--start/--duration)", flight.duration_s, start_s)
    except (LogError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    if params.algorithm == "mpc":
        log.info("mpc: %s", preview_note(params))
    if args.output and params.algorithm == "mpc":
        write_run_sidecar(args.output, params)
    peaks = _Peaks()
    started = time.perf_counter()
    interrupted = False
    with contextlib.ExitStack() as stack:
        if output is not None:
            stack.enter_context(output)
        if speed == 0:
            from app.cuecsv import FrameCsvWriter
            from cueing import offline

            span_s = flight.samples[-1].t_s - flight.samples[0].t_s if flight.samples else 0.0
            long_run = offline.compiled_for(span_s / params.dt_s) is not False
            sink = RunSink(peaks, stack.enter_context(FrameCsvWriter(output.path, compiled_numbers=long_run)) if output is not None else None)
            try:
                with Progress(args, total=span_s, desc="replay", unit="s log") as bar:
                    if flight.samples and offline.covers(params):  # the compiled chain, in blocks
                        replay_blocks(flight.samples, params, sink.block, progress=bar.to)
                    else:
                        replay_offline(flight.samples, params, sink.frame, progress=bar.to)
            except KeyboardInterrupt:  # Ctrl-C or SIGTERM: flush, keep the partial file, summarise
                interrupted = True
                if output is not None:
                    output.abandon()
        else:
            try:
                config = dataclasses.replace(live, view=view, record_csv=output.path if output is not None else None, source_label=str(args.log),
                                             stop_when_finished=not view)
                stats = run_live(lambda: IteratorSource(flight.samples, name=Path(args.log).name, speed=speed), params, config,
                                 on_frame=peaks, clock=clock)
            except ValueError as exc:  # a bad --host or --motor-udp
                raise UsageError(str(exc)) from None
            log.info("%s", stats.summary())
    elapsed = time.perf_counter() - started
    span = peaks.ticks * params.dt_s
    d = 57.29577951308232
    log.info(
        f"{params.algorithm}: {peaks.ticks} ticks ({span:.1f} s) in {elapsed:.2f} s"
        + (f" ({span / elapsed:.0f}x real time)" if elapsed > 0 and speed == 0 else "")
        + f"; peak |yaw| {peaks.peak[0] * d:.1f} deg, |pitch| {peaks.peak[1] * d:.1f} deg, |roll| {peaks.peak[2] * d:.1f} deg"
        + f"; {peaks.stale} stale ticks"
        + (f" -> {args.output}" if args.output and not interrupted else "")
    )
    if interrupted:
        raise KeyboardInterrupt(output.kept().lstrip("; ") if output is not None else "")
    return 0
