"""``polarstar fly [NAME|script.xml]``: fly a JSBSim manoeuvre (or a JSBSim script) through the cueing.

Headless (``--no-view``) flies as fast as possible and writes the per-tick cue CSV (``-o``);
otherwise it flies in real time with the dashboard. ``--list`` lists the manoeuvres.

With the dashboard and no ``--duration``, ``fly`` flies the tour programme over and over until
Ctrl-C (or the dashboard's Stop); a repeating manoeuvre named does the same. ``--duration S`` ends
the run when the flight ends, unless ``--stay`` keeps the dashboard open after it.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import math
import time
from typing import Callable

from app.commands.common import Progress, RunSink, add_cueing_arguments, add_force_argument, live_latency_budget, live_options, params_from_args, preview_note, write_run_sidecar
from app.errors import UsageError
from app.output_files import AtomicOutput

log = logging.getLogger(__name__)

HELP = "fly a JSBSim manoeuvre or script through the cueing (headless to a cue CSV, or live)"

#: headless runs longer than this (sim seconds) show a progress bar
PROGRESS_MIN_S = 20.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "manoeuvre", nargs="?", default=None, metavar="NAME|script.xml",
        help="manoeuvre name (see --list; default: with the dashboard the tour, flown over and over; headless steady-turn) or a JSBSim script XML",
    )
    parser.add_argument("--list", action="store_true", help="list the manoeuvres and exit")
    parser.add_argument("--no-view", action="store_true", help="headless: fly as fast as possible, no dashboard")
    parser.add_argument("-o", "--output", metavar="OUT.csv", default=None, help="write the per-tick cue CSV here")
    add_force_argument(parser)
    parser.add_argument("--aircraft", default=None, help="JSBSim aircraft (default: the manoeuvre's, e.g. c172x, f16, 737)")
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S",
        help="flight duration in sim seconds (default: the manoeuvre's; with the dashboard a repeating one flies until Ctrl-C); "
        "with the dashboard the run ends with the flight",
    )
    parser.add_argument("--stay", action="store_true", help="with the dashboard and --duration: keep the dashboard open after the flight (until Ctrl-C)")
    parser.add_argument("--rate-hz", type=float, default=30.0, help="source sample rate in Hz (JSBSim itself runs at 120 Hz; default 30)")
    add_cueing_arguments(parser)
    from app.live_options import add_latency_argument, add_live_arguments

    add_live_arguments(parser)
    add_latency_argument(parser)  # for a MAVLink link the dashboard switches to: the flight itself keeps its whole future


def list_manoeuvres() -> str:
    from aircraft.manoeuvres import MANOEUVRES

    width = max(len(n) for n in MANOEUVRES)
    lines = [
        f"{m.name:<{width}}  {m.aircraft:<6} {m.default_duration_s:5.0f} s  {m.description}" for m in MANOEUVRES.values()
    ]
    lines.append("A JSBSim script XML runs too: polarstar fly path/to/script.xml")
    return "\n".join(lines)


def make_source_factory(name: str | None, aircraft: str | None = None, duration_s: float | None = None, rate_hz: float = 30.0,
                        *, live_view: bool = False) -> Callable:
    """A function building a fresh :class:`~aircraft.jsbsim_source.JSBSimSource` for ``name`` (a
    manoeuvre or a script path); called once to check it, again for each (re)start of a live run.
    ``live_view``: flown with the dashboard: no name is the tour programme, and a repeating
    manoeuvre loops, until ``duration_s`` (None: for ever). Raises :class:`~app.cli.UsageError` with one
    line for anything the user can fix."""
    from aircraft.jsbsim_source import JSBSimError, JSBSimSource
    from aircraft.manoeuvres import DEFAULT_MANOEUVRE, DEFAULT_PROGRAMME, MANOEUVRES, make_manoeuvre_source

    name = name or (DEFAULT_PROGRAMME if live_view else DEFAULT_MANOEUVRE)
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise UsageError(f"--duration must be a positive number of seconds, got {duration_s!r}")
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= 120):
        raise UsageError(f"--rate-hz must be in (0, 120] (JSBSim runs at 120 Hz), got {rate_hz!r}")
    is_script = name.lower().endswith(".xml")
    if not is_script and name not in MANOEUVRES:
        raise UsageError(f"unknown manoeuvre {name!r}; known: {', '.join(MANOEUVRES)} (or a JSBSim script .xml)")
    if is_script and aircraft:
        raise UsageError("--aircraft does not apply to a JSBSim script (the script names its aircraft)")

    loop = live_view and not is_script and MANOEUVRES[name].repeats

    def factory():
        try:
            if is_script:
                return JSBSimSource.script(name, duration_s=duration_s, sample_rate_hz=rate_hz)
            if loop:
                return make_manoeuvre_source(name, aircraft, rate_hz=rate_hz, duration_s=duration_s, loop=True)
            return make_manoeuvre_source(name, aircraft, rate_hz=rate_hz, duration_s=duration_s)
        except (JSBSimError, ValueError) as exc:
            raise UsageError(str(exc)) from None

    return factory


class _Summary:
    """Peaks over a run: cab angles and rates against their bounds, motor speeds, reference cues."""

    def __init__(self, params) -> None:
        self.params = params
        self.cab = [0.0] * 3
        self.rate = [0.0] * 3
        self.accel = [0.0] * 3
        self.motor_speed = [0.0] * 3
        self.ref_f = [0.0] * 3
        self.ref_w = [0.0] * 3
        self.limited = 0
        self.stale = 0
        self.ticks = 0

    def add(self, f) -> None:
        self.ticks += 1
        for a in range(3):
            self.cab[a] = max(self.cab[a], abs(f.cab_rad[a]))
            self.rate[a] = max(self.rate[a], abs(f.cab_rate_radps[a]))
            self.accel[a] = max(self.accel[a], abs(f.cab_accel_radps2[a]))
            self.motor_speed[a] = max(self.motor_speed[a], abs(f.motor_speed_radps[a]))
            self.ref_f[a] = max(self.ref_f[a], abs(f.ref_specific_force_mps2[a]))
            self.ref_w[a] = max(self.ref_w[a], abs(f.ref_omega_radps[a]))
        if any(f.limit_active):
            self.limited += 1
        if f.stale:
            self.stale += 1

    def add_block(self, block) -> None:
        """:meth:`add` of every tick of a :class:`cueing.offline.Block`, from its columns."""
        import numpy as np

        ch, ref = np.abs(block.chain), np.abs(block.ref)
        self.ticks += len(block.t)
        for peaks, cols in ((self.cab, ch[:, 0:3]), (self.rate, ch[:, 15:18]), (self.accel, ch[:, 18:21]), (self.motor_speed, ch[:, 21:24]),
                            (self.ref_f, ref[:, 0:3]), (self.ref_w, ref[:, 3:6])):
            peaks[:] = [max(p, float(c)) for p, c in zip(peaks, cols.max(axis=0))]
        self.limited += int(np.count_nonzero((block.limits != 0).any(axis=1)))  # code 0: no limit ("")
        self.stale += int(np.count_nonzero(block.stale))

    def lines(self) -> list[str]:
        p, d = self.params, math.degrees
        axes = ("yaw", "pitch", "roll")
        use = ", ".join(
            f"{ax} {d(self.cab[a]):.1f} deg ({100 * self.cab[a] / p.angle_bounds_rad[a]:.0f} %), "
            f"{d(self.rate[a]):.0f} deg/s ({100 * self.rate[a] / p.rate_bounds_radps[a]:.0f} %)"
            for a, ax in enumerate(axes)
        )
        return [
            "aircraft peaks: |f| x {:.2f} y {:.2f} z {:.2f} m/s^2, |p q r| {:.0f} {:.0f} {:.0f} deg/s".format(
                *self.ref_f, *(d(w) for w in self.ref_w)
            ),
            f"cab peaks (share of the platform bound): {use}",
            "motor speed peaks: m1 {:.0f}, m2 {:.0f}, m3 {:.0f} deg/s; a platform limit shaped {:.0f} % of the ticks; {} stale ticks".format(
                *(d(w) for w in self.motor_speed), 100 * self.limited / max(self.ticks, 1), self.stale
            ),
        ]


def fly_headless(source, params, *, on_frame: Callable | None = None, progress: Callable[[float, float | None], None] | None = None):
    """Fly ``source`` through the cueing pipeline tick by tick, as fast as possible.

    Ticks every ``params.dt_s`` from sim time 0 on the pipeline's nanosecond grid; each sample is
    delivered at the first tick at or after its timestamp (exactly as :func:`cueing.pipeline.simulate`). Runs to the source's duration (after a
    divergence the cab fades home on the stale feed) or, for an open-ended script, until it ends.
    Returns ``(state, n_ticks)``.
    """
    from cueing.pipeline import design, initial_state, preview_window_s, step

    coeffs = design(params)
    look = preview_window_s(params)  # the MPC's preview: the flight is flown that far ahead
    state = initial_state(params)
    dt_ns = round(params.dt_s * 1e9)  # the pipeline's integer-nanosecond tick grid (cueing.pipeline.tick_times)
    t_end = source.duration_s
    lookahead_s = 0.5  # fly ahead in chunks: same samples, same delivery ticks, fewer calls
    pending: list = []
    i = 0  # next undelivered sample in pending
    k = 0
    while True:
        t = k * dt_ns / 1e9
        if t_end is not None and t > t_end + 1e-9:
            break
        if not source.finished and (i == len(pending) or pending[-1].t_s <= t + look + 1e-9):
            pending = pending[i:]
            i = 0
            pending.extend(source.advance_to(t + look + lookahead_s))
        if source.finished and t_end is None and i == len(pending):
            break
        j = i
        while j < len(pending) and pending[j].t_s <= t + 1e-9:
            j += 1
        preview = [s for s in pending[j:] if s.t_s <= t + look] if look else ()
        state, frame = step(params, state, t, pending[i:j], coeffs, preview)
        i = j
        if on_frame is not None:
            on_frame(frame)
        if progress is not None and k % 100 == 0:
            progress(t, t_end)
        k += 1
    return state, k


def fly_headless_blocks(source, params, *, on_block: Callable, progress: Callable[[float, float | None], None] | None = None) -> int:
    """:func:`fly_headless` on the compiled chain (:func:`cueing.offline.run_blocks`): the same
    ticks and frames (the MPC's within 1e-9), handed over as blocks of columns. For a source with
    a duration and parameters the compiled chain runs for it (:func:`cueing.offline.covers`);
    returns the ticks run."""
    from cueing import offline

    dt_ns, t_end = round(params.dt_s * 1e9), source.duration_s
    n_ticks = int(t_end * 1e9 // dt_ns) + 2  # fly_headless' count: every k with k dt <= t_end + 1e-9
    while n_ticks > 0 and (n_ticks - 1) * dt_ns / 1e9 > t_end + 1e-9:
        n_ticks -= 1

    def samples():
        t = 0.0
        while not source.finished:
            t += 0.5
            yield from source.advance_to(t)

    run = offline.run_blocks(params, samples(), t_start_s=0.0, n_ticks=n_ticks, compiled=offline.compiled_for(n_ticks))
    for block in run:
        on_block(block)
        if progress is not None:
            progress(float(block.t[-1]), t_end)
    return run.ticks


def ends_with_flight(args: argparse.Namespace) -> bool | None:
    """Whether a live run ends when the flight does: with ``--duration`` unless ``--stay``; without
    it, the run's default (yes without the dashboard, no with it: the dashboard offers to fly again)."""
    if getattr(args, "duration", None) is not None:
        return not getattr(args, "stay", False)
    return None


def fly_live(factory: Callable, params, args: argparse.Namespace, output: AtomicOutput | None = None) -> int:
    """Real time with the dashboard (``app.run.run_live``), JSBSim stepped by the 10 ms loop."""
    from app.run import run_live

    live = live_options(args)
    first = factory()  # fail early, with one line, on a model that does not trim
    label = first.description
    first.close()
    if params.algorithm == "mpc":
        log.info("mpc: %s (the flight is flown that far ahead of the cab)", preview_note(params))
        if args.output:
            write_run_sidecar(args.output, params)
    summary = _Summary(params)
    with output if output is not None else contextlib.nullcontext():
        try:
            config = dataclasses.replace(live, view=not args.no_view, record_csv=output.path if output is not None else None, source_label=label,
                                         stop_when_finished=ends_with_flight(args), latency_budget_s=live_latency_budget(args))
            stats = run_live(factory, params, config, on_frame=summary.add)
        except ValueError as exc:  # a bad --host or --motor-udp
            raise UsageError(str(exc)) from None
    log.info("%s", stats.summary())
    for line in summary.lines():
        log.info("%s", line)
    return 0


def run(args: argparse.Namespace) -> int:
    if args.list:
        print(list_manoeuvres())
        return 0
    params = params_from_args(args)
    live_latency_budget(args)  # a bad value is one line, whatever the mode
    from app.run import device_flags

    live = not args.no_view or bool(device_flags(args))  # a device output always runs in real time
    factory = make_source_factory(args.manoeuvre, args.aircraft, args.duration, args.rate_hz, live_view=not args.no_view)
    output = None
    if args.output:
        output = AtomicOutput(args.output, force=getattr(args, "force", False), inputs=[args.manoeuvre, getattr(args, "config", None)])
    if live:
        return fly_live(factory, params, args, output)

    from cueing import offline

    source = factory()
    summary = _Summary(params)
    started = time.perf_counter()
    long_run = source.duration_s is None or source.duration_s >= PROGRESS_MIN_S
    bar = Progress(args if long_run else argparse.Namespace(progress="never"), total=source.duration_s, desc="fly", unit="s sim")

    def progress(t_s: float, t_end: float | None) -> None:
        bar.to(t_s)

    log.info("flying %s", source.description)
    if params.algorithm == "mpc":
        log.info("mpc: %s", preview_note(params))
        if args.output:
            write_run_sidecar(args.output, params)
    interrupted = False
    with contextlib.ExitStack() as stack:
        stack.callback(source.close)
        stack.callback(bar.close)
        writer = None
        if output is not None:
            from app.cuecsv import FrameCsvWriter

            stack.enter_context(output)
            long_run = source.duration_s is not None and offline.compiled_for(source.duration_s / params.dt_s) is not False
            writer = stack.enter_context(FrameCsvWriter(output.path, compiled_numbers=long_run))
        sink = RunSink(summary, writer)
        try:
            if source.duration_s is not None and offline.covers(params, source.duration_s / params.dt_s):  # the compiled chain, in blocks
                fly_headless_blocks(source, params, on_block=sink.block, progress=progress)
            else:
                fly_headless(source, params, on_frame=sink.frame, progress=progress)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: flush, keep the partial file, summarise
            interrupted = True
            if output is not None:
                output.abandon()
    elapsed = time.perf_counter() - started
    n_ticks = sink.ticks
    span = (n_ticks - 1) * params.dt_s
    rate = span / elapsed if elapsed > 0 else float("inf")
    out = f" -> {args.output}" if args.output and not interrupted else ""
    log.info(
        f"{params.algorithm}: {n_ticks} ticks ({span:.1f} s sim) in {elapsed:.2f} s ({rate:.0f}x real time){out}; "
        f"{source.samples_emitted} samples at {source.sample_rate_hz:g} Hz, {source.rejected_samples} rejected"
    )
    for line in summary.lines():
        log.info("%s", line)
    if interrupted:
        raise KeyboardInterrupt(output.kept().lstrip("; ") if output is not None else "")
    if not source.diverged and source.duration_s is not None and source.t_s < source.duration_s - 0.5 / source.model_rate_hz:
        log.info("the flight ended at t = %.2f s (end of the script); the cab faded home on the stale feed", source.t_s)
    if source.diverged:
        log.error("the flight model %s; the cab faded home on the stale feed", source.status)
        return 1
    return 0
