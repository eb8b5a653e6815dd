"""Entry points of a run: :func:`run_live` (paced by the 10 ms loop, with the dashboard and the
outputs, as a :class:`RunConfig` says) and :func:`run_offline` (the same
:meth:`~app.runtime.LiveRuntime.step` back to back).

This is the wiring, the composition root: it builds the outputs, the runtime and the dashboard,
hands the runtime's tick to the loop (:mod:`app.loop`: the timing), and owns their
clean-up (one :class:`contextlib.ExitStack`: whatever was opened is closed, in reverse order,
however the run ends). Ctrl-C ends a run cleanly (the stats are still returned). For the same
input both entry points give identical frames; tests pace :func:`run_live` with a FakeClock.
"""

from __future__ import annotations

import contextlib
import functools
import gc
import logging
import math
import os
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

from aircraft.mavlink.link import LinkPolicy
from cueing.params import CueingParams
from cueing.types import CueFrame

from .bus import SinkStatus, SourceFactory, SourceStatus
from .dashboard import run_dashboard
from .dashboard.process import DashboardProcess
from .live_options import AUTO_RT_PRIORITY, add_live_arguments, device_flags, parse_rt_priority  # noqa: F401  (re-exported)
from .loop import NS_PER_S, Clock, LoopMonitor, LoopStats, MonotonicClock, RunGrid, SlackCollector, run_loop
from .priority import HELPER_RT_PRIORITY, RESET_ON_FORK, set_fifo
from .rig.motor_udp import MotorUdpOutput
from .rig.options import OUTPUT_OPTIONS, read_output_table
from .rig.output import RigOutput
from .runtime import LiveRuntime, prepare_for

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class LiveStats:
    """What a run did: loop figures, frames, the source, the sinks, the dashboard."""

    loop: LoopStats
    frames: int
    run_time_s: float
    source: SourceStatus
    csv_rows: int
    motor_sent: int  # over every output (``outputs``: one status each, motor UDP first)
    motor_errors: int
    url: str | None
    dashboard_refresh_hz: float  # mean over the run
    outputs: tuple[SinkStatus, ...] = ()
    rt_priority: int | None = None  # the loop thread's SCHED_FIFO priority (None: normal priority)

    def summary(self) -> str:
        lp = self.loop
        return (
            f"{self.frames} ticks ({self.run_time_s:.2f} s run time), loop: {lp.missed_ticks} missed in {lp.overruns} overruns, "
            f"jitter p50 {lp.jitter_p50_ns / 1e3:.0f} us p99 {lp.jitter_p99_ns / 1e3:.0f} us max {lp.jitter_max_ns / 1e3:.0f} us; "
            f"source {self.source.name}: {self.source.samples} samples, {self.source.rejected} rejected"
            + (f"; CSV {self.csv_rows} rows" if self.csv_rows else "")
            + "".join(f"; {o.name} {o.written} sent, {o.errors} errors" for o in self.outputs if o.written or o.errors)
        )



# --------------------------------------------------------------------------------------------
# What a run changes in the process, undone on the way out
# --------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _niceness(nice: int) -> Iterator[None]:
    """Nice value ``nice`` for the calling thread (threads started later inherit it: the dashboard's,
    viser's, the CSV writer's), so that a thread holding the GIL is not starved by other programs
    while the loop thread waits for it. Left as it was when refused."""
    try:
        old = os.getpriority(os.PRIO_PROCESS, 0)
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except (AttributeError, OSError):
        yield
        return
    try:
        yield
    finally:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, old)
        except OSError:
            pass




def loop_rt_priority(rt_priority: int | str | None, clock: Clock | None = None) -> int | None:
    """The SCHED_FIFO priority the loop thread asks for: ``"auto"`` is :data:`AUTO_RT_PRIORITY` when the
    loop runs on the real clock (:class:`~app.loop.MonotonicClock`; a test's FakeClock has no deadlines
    and asks for nothing), ``N`` in 1..99 is N, 0 or None is nothing (normal priority)."""
    if rt_priority is None or rt_priority == 0:
        return None
    if rt_priority == "auto":
        return AUTO_RT_PRIORITY if clock is None or isinstance(clock, MonotonicClock) else None
    if isinstance(rt_priority, bool) or not isinstance(rt_priority, int) or not 1 <= rt_priority <= 99:
        raise ValueError(f"rt_priority must be 'auto', 0 (off) or 1..99, got {rt_priority!r}")
    return rt_priority


@contextlib.contextmanager
def realtime(priority: int | None, *, report: bool = True) -> Iterator[int | None]:
    """SCHED_FIFO at ``priority`` for the calling thread while inside; yields the priority it runs at,
    or None when ``priority`` is None or the OS refused (root, CAP_SYS_NICE or an RLIMIT_RTPRIO >=
    ``priority`` are needed). A refusal never fails the run: it is said in one log line (``report``)
    and the thread goes on at normal priority. ``SCHED_RESET_ON_FORK``: the threads and processes
    this thread starts do not inherit it (a source being built, a CSV writer, a dashboard)."""
    if priority is None:
        yield None
        return
    try:
        old = (os.sched_getscheduler(0) & ~RESET_ON_FORK, os.sched_getparam(0))
        set_fifo(priority)
    except (AttributeError, OSError, ValueError) as exc:
        if report:
            log.warning("real-time priority refused (SCHED_FIFO %d: %s); the loop runs at normal priority "
                        "(root, CAP_SYS_NICE or an RLIMIT_RTPRIO >= %d grant it; --rt-priority 0 does not ask)", priority, exc, priority)
        yield None
        return
    log.info("the loop thread runs SCHED_FIFO at priority %d", priority)
    try:
        yield int(priority)
    finally:
        try:
            os.sched_setscheduler(0, old[0], old[1])
        except OSError:
            pass


@contextlib.contextmanager
def _switch_interval(interval_s: float | None) -> Iterator[None]:
    """Python's GIL switch interval for the run (None: unchanged)."""
    old = sys.getswitchinterval()
    if interval_s is not None:
        sys.setswitchinterval(interval_s)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


@contextlib.contextmanager
def _terminate_ends_run(stop: threading.Event) -> Iterator[None]:
    """SIGTERM sets ``stop``: the run ends at the next tick and closes what it opened, as on Ctrl-C
    (a recording is complete). Only the main thread may handle signals: elsewhere, nothing changes.
    Only the first SIGTERM sets it: a second one (``timeout`` forwards its own, a service manager
    signals the whole group) can come while the first handler is inside ``stop.set()``, holding
    the event's lock, and its handler, run on the same thread, would wait for that lock for ever."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired: list[int] = []

    def on_term(signum, _frame):
        if fired:
            return
        fired.append(signum)  # before set(): a handler nested in it returns above
        stop.set()

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old if old is not None else signal.SIG_DFL)


def _open_dashboard(runtime: LiveRuntime, monitor: LoopMonitor, *, in_process: bool, rt_priority: int | None, **options):
    """The dashboard in its own process (default) or on a thread of this one. Opened before the loop
    thread takes its priority: neither the process nor viser's threads inherit it; only the bridge
    thread, which feeds the process, asks for SCHED_FIFO one below the loop."""
    if in_process:
        return run_dashboard(runtime, monitor, **options)
    bridge_prio = max(1, rt_priority - 1) if rt_priority is not None else None
    return DashboardProcess(runtime, monitor, bridge_rt_priority=bridge_prio, **options)


class _Pacing:
    """The loop's ``tick`` and ``should_stop`` for one run, wired to the runtime: each deadline's
    slot on the run's grid (:class:`~app.loop.RunGrid`) to :meth:`LiveRuntime.step`; the run's end
    (stop event, duration, a finished source)."""

    def __init__(self, runtime: LiveRuntime, clock: Clock, period_ns: int, *, duration_s: float | None, stop: threading.Event,
                 stop_when_finished: bool, on_frame: Callable[[CueFrame], None] | None) -> None:
        self.runtime, self.clock, self.grid = runtime, clock, RunGrid(period_ns)
        self.period_ns = self.grid.period_ns
        self.end_ns = None if duration_s is None else round(duration_s * NS_PER_S)
        self.stop, self.stop_when_finished, self.on_frame = stop, stop_when_finished, on_frame
        self.told_finished = False

    def tick(self, k: int, deadline_ns: int) -> None:
        frame = self.runtime.step(*self.grid.slot(deadline_ns))
        if frame is not None and self.on_frame is not None:
            self.on_frame(frame)

    def should_stop(self, k: int) -> bool:
        if self.stop.is_set() or self.runtime.stop_requested:
            return True
        if self.end_ns is not None and self.grid.t0_ns is not None and self.grid.run_time_ns(self.clock.now_ns()) >= self.end_ns:
            return True
        if k > 0 and k % 10 == 0 or self.stop_when_finished:
            finished = self.runtime.source.status().finished
            if finished and self.stop_when_finished and k > 0:
                return True
            if finished and not self.told_finished:
                self.told_finished = True
                log.info("the source has finished (the cab fades home); Reset in the dashboard runs it again, Ctrl-C quits")
            elif not finished:
                self.told_finished = False
        return False


#: the longest parking phase by default (the fade brings yaw home at the yaw indifference rate)
PARK_TIMEOUT_S = 60.0


def park_bound_s(params: CueingParams, angles_rad=(math.pi, 0.5, 0.5), rates_radps=(0.0, 0.0, 0.0)) -> float:
    """A bound on the time the fade needs to bring the cab home from ``angles_rad`` (yaw, pitch,
    roll) moving at ``rates_radps``: braking from the rate (and the way it costs), the distance
    at the fade's rate, the ramp up and down; the slowest axis, plus a second of margin."""
    acc = params.tilt_accel_limit_radps2
    speeds = (params.yaw_indifference_radps, params.tilt_rate_limit_radps, params.tilt_rate_limit_radps)
    return max(
        (abs(d) + w * w / (2 * acc)) / v + 2 * v / acc + abs(w) / acc for d, w, v in zip(angles_rad, rates_radps, speeds)
    ) + 2 * params.dt_s + 1.0


def _park(runtime: LiveRuntime, pacing: "_Pacing", clock: Clock, monitor: LoopMonitor, timeout_s: float) -> bool:
    """The parking phase: ticks still paced on the loop's grid, the source no longer polled, the
    fade bringing the cab home within the platform limits, the outputs flagged ``parking``; ends
    at home, or after ``timeout_s`` (said), or on a second Ctrl-C. True when the cab got home."""
    runtime.begin_parking()
    if pacing.grid.t0_ns is not None and runtime.last_grid is not None:  # the next slot of the run's grid (a Ctrl-C cut a tick short)
        clock.sleep_until_ns(pacing.grid.deadline_ns(runtime.last_grid + 1))
    t_end_ns = clock.now_ns() + round(timeout_s * NS_PER_S)
    home = [runtime.at_home()]
    before, parked_ticks = monitor.ticks, [0]

    def done(k: int) -> bool:
        parked_ticks[0] = k
        if k > 0 and runtime.at_home():
            home[0] = True
            return True
        return clock.now_ns() >= t_end_ns

    if not home[0]:
        log.info("parking: bringing the cab home within the limits (at most %.0f s)", timeout_s)
        try:
            run_loop(clock, pacing.period_ns, pacing.tick, done, monitor=monitor)
        except KeyboardInterrupt:
            log.warning("parking cut short by a second Ctrl-C: the cab is not at home")
            return False
        finally:
            monitor.ticks = before + parked_ticks[0]  # the run's ticks, parking included
    if not home[0]:
        log.warning("parking: the cab was not home after %.0f s; stopping the outputs where it is", timeout_s)
    return home[0]


# --------------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------------


def run_offline(source_factory: SourceFactory, params: CueingParams, n_ticks: int) -> list[CueFrame]:
    """``n_ticks`` of :meth:`LiveRuntime.step` back to back, no clock: the offline twin of :func:`run_live`."""
    rt = LiveRuntime(source_factory, params)
    try:
        frames = [rt.step(n) for n in range(n_ticks)]
    finally:
        rt.close()
    return [f for f in frames if f is not None]


@dataclass(frozen=True)
class RunConfig:
    """The options of a live run (:func:`run_live`); the live commands build one from their flags
    (:func:`live_config`), tests and scripts directly.

    - ``view``: serve the dashboard on ``host:port`` (127.0.0.1 by default) and print its URL;
      ``view_process``: in a process of its own (default), so its Python work never holds the
      loop's GIL (False: a thread of this one); ``dashboard_options``: more keywords for it.
    - ``duration_s``: stop after this much wall-clock time (None: until Ctrl-C, or until the source
      finishes when ``stop_when_finished``; default: stop at the end only without a view).
    - ``record_csv``: write every frame to this cue CSV.
    - ``motor_udp``: ``PORT`` or ``HOST:PORT`` for the UDP motor output (off when None).
    - ``outputs``: factories of more :class:`~app.rig.output.RigOutput` s, written each tick after
      the motor UDP output; run_live opens them before the runtime and closes them when the run ends.
    - ``source_label``: what the dashboard calls the source.
    - ``rt_priority``: the loop thread's real-time priority (:func:`loop_rt_priority`). ``"auto"``
      (default): ``SCHED_FIFO`` at :data:`AUTO_RT_PRIORITY` on the real clock; ``N`` (1-99): at N;
      0 or None: normal priority. When one is asked for, the dashboard bridge asks for one below it
      and the run's other threads for nice -10. Needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO >= N;
      refused, the run goes on at normal priority after one log line (never an error). The
      priority the loop ran at is in the stats (``LiveStats.rt_priority``).
    - ``switch_interval_s``: Python's GIL switch interval during the run (default 0.1 ms instead of
      5 ms): how long the loop may wait for the GIL held by the dashboard bridge, a source's or the
      CSV writer's thread before that thread is told to let it go.
    - ``link_policy``: which MAVLink links a source switch (the dashboard's) may open
      (:class:`aircraft.mavlink.link.LinkPolicy`; default: listen on loopback only).
    - ``record_dir``: the folder the dashboard records into (by plain file name, never overwriting);
      ``log_dir``: the folder whose logs the dashboard may replay (None: the replay field is absent).
    - ``park_timeout_s``: the bound on the parking phase (default: :func:`park_bound_s`, at most
      :data:`PARK_TIMEOUT_S`).
    - ``latency_budget_s``: a live link's samples are held this long and handed to the MPC as its
      preview; the cab then runs this late (:class:`~app.runtime.LiveRuntime`, docs/mpc.md). A
      source that knows its future (a scripted flight, a replay) is never held. 0: causal.
    - ``compiled_chain``: the ticks of the classical washout, ROMA and the MPC (causal or handed a
      preview) run on the chain's compiled copy (the same numbers, a fraction of the time per
      tick) once numba has it cached; the first run compiles it in a background process and runs
      the plain-Python chain meanwhile (:class:`~app.runtime.LiveRuntime`). False: always the plain-Python chain.
    """

    view: bool = True
    host: str = "127.0.0.1"
    port: int = 8080
    view_process: bool = True
    dashboard_options: Mapping[str, Any] | None = None
    duration_s: float | None = None
    stop_when_finished: bool | None = None
    record_csv: str | Path | None = None
    motor_udp: str | int | None = None
    outputs: Sequence[Callable[[], RigOutput]] = ()
    source_label: str = ""
    rt_priority: int | str | None = "auto"
    switch_interval_s: float | None = 0.0001
    link_policy: LinkPolicy | None = None
    record_dir: str | Path = "."
    log_dir: str | Path | None = None
    park_timeout_s: float | None = None
    latency_budget_s: float = 0.0
    compiled_chain: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "outputs", tuple(self.outputs))

    @property
    def stops_when_finished(self) -> bool:
        """Whether the run ends when the source does (by default: only without a view)."""
        return not self.view if self.stop_when_finished is None else self.stop_when_finished


def run_live(
    source_factory: SourceFactory,
    params: CueingParams,
    config: RunConfig = RunConfig(),
    *,
    clock: Clock | None = None,
    stop_event: threading.Event | None = None,
    on_frame: Callable[[CueFrame], None] | None = None,
    out=sys.stdout,
) -> LiveStats:
    """Run a source through the cueing pipeline in real time (100 Hz at the default ``dt_s``), as
    ``config`` (:class:`RunConfig`) says.

    - ``source_factory()``: builds the source (called again on Reset); see :func:`app.sources.as_source`.
    - ``clock``: a :class:`~app.loop.Clock` (tests pass a FakeClock; default: the real one).
    - ``stop_event``: set it (from any thread) to end the run at the next tick.
    - ``on_frame``: called with each frame on the loop thread (keep it short).
    - ``out``: where the dashboard's URL line goes (diagnostics go to the ``logging`` module).

    However the run ends (the duration, the source's end, Ctrl-C, SIGTERM when run on the main
    thread, the dashboard's Stop, an output that faulted, an exception in the loop), a parking
    phase brings the cab home within the limits before the outputs are closed (a device is told
    to stop there). The stats are still returned; an exception is raised again after parking.
    """
    wanted_priority = loop_rt_priority(config.rt_priority, clock)
    clock = clock or MonotonicClock()
    monitor = LoopMonitor()
    stop = stop_event if stop_event is not None else threading.Event()
    with contextlib.ExitStack() as stack:  # closed in reverse: dashboard, runtime, outputs, niceness
        stack.enter_context(_terminate_ends_run(stop))
        runtime = _open_runtime(stack, source_factory, params, config, niced=wanted_priority is not None)
        dash = None
        if config.view:  # a bad host, Ctrl-C while starting: the stack leaves nothing open
            dash = stack.enter_context(contextlib.closing(_open_dashboard(
                runtime, monitor, in_process=not config.view_process, rt_priority=wanted_priority, host=config.host, port=config.port,
                out=out, **(config.dashboard_options or {})
            )))
        pacing = _Pacing(runtime, clock, round(params.dt_s * NS_PER_S), duration_s=config.duration_s, stop=stop,
                         stop_when_finished=config.stops_when_finished, on_frame=on_frame)
        with _switch_interval(config.switch_interval_s), realtime(wanted_priority) as loop_priority:
            _run_then_park(runtime, pacing, clock, monitor, config.park_timeout_s)
        loop_stats = monitor.stats()
        refresh = dash.mean_refresh_hz() if dash is not None else 0.0
        url = dash.url if dash is not None else None
    status = runtime.status()  # closed: the CSV complete, the source as it was at the end
    return LiveStats(
        loop=loop_stats,
        frames=runtime.frames,
        run_time_s=runtime.t_s,
        source=status.source,
        csv_rows=status.csv_rows,
        motor_sent=status.motor_sent,
        motor_errors=status.motor_errors,
        url=url,
        dashboard_refresh_hz=refresh,
        outputs=status.outputs,
        rt_priority=loop_priority,
    )


def _open_runtime(stack: contextlib.ExitStack, source_factory: SourceFactory, params: CueingParams, config: RunConfig, *, niced: bool) -> LiveRuntime:
    """The rig outputs (motor UDP first), the nice value, the runtime: each closed by ``stack``."""
    factories = ([functools.partial(MotorUdpOutput.to, config.motor_udp)] if config.motor_udp is not None else []) + list(config.outputs)
    outputs = [stack.enter_context(contextlib.closing(open_output())) for open_output in factories]
    if niced:
        stack.enter_context(_niceness(-10))
    prepare_for(params)  # before the clock starts
    return stack.enter_context(contextlib.closing(LiveRuntime(
        source_factory, params, source_label=config.source_label, outputs=outputs, record_csv=config.record_csv,
        link_policy=config.link_policy, record_dir=config.record_dir, log_dir=config.log_dir,
        latency_budget_s=config.latency_budget_s, compiled_chain=config.compiled_chain,
        helper_rt_priority=HELPER_RT_PRIORITY if niced else None,
    )))


def _run_then_park(runtime: LiveRuntime, pacing: "_Pacing", clock: Clock, monitor: LoopMonitor, park_timeout_s: float | None) -> None:
    """The run's loop until it ends, then (with rig outputs) the parking phase; an exception of the
    loop is raised again after parking, Ctrl-C ends the run cleanly."""
    gc.freeze()  # everything built so far (modules, JSBSim, the dashboard bridge) leaves the GC's scans: shorter pauses
    failure: BaseException | None = None
    collector = SlackCollector(gc.collect, period_ns=pacing.period_ns) if isinstance(clock, MonotonicClock) else None
    try:
        with collector if collector is not None else contextlib.nullcontext():  # the collector in the ticks' slack
            run_loop(clock, pacing.period_ns, pacing.tick, pacing.should_stop, monitor=monitor, idle=collector)
    except KeyboardInterrupt:  # Ctrl-C: the run ends here, cleanly
        pass
    except Exception as exc:  # the loop failed (a source, the pipeline): park, then raise it
        failure = exc
        log.error("the run failed (%s: %s); parking the cab", type(exc).__name__, exc)
    if runtime.outputs:
        last = runtime.last_frame
        bound = park_bound_s(runtime.params, last.cab_rad, last.cab_rate_radps) if last is not None else 0.0
        _park(runtime, pacing, clock, monitor, park_timeout_s if park_timeout_s is not None else min(PARK_TIMEOUT_S, bound))
    if failure is not None:
        raise failure


# --------------------------------------------------------------------------------------------
# Command-line options shared by the live commands (fly, connect, replay)
# --------------------------------------------------------------------------------------------


def _output_factory(opt, value: str, options: dict, config) -> Callable[[], RigOutput]:
    """The factory of an output flag's output; an output with a ``[rig]`` table is configured here,
    once, from the table and its flags (a bad format: ValueError before anything opens)."""
    if opt.configure is None:
        return functools.partial(opt.open, value, **options)
    return functools.partial(opt.open, opt.configure(value, read_output_table(config, opt.table), **options))


def live_config(args, **changes) -> RunConfig:
    """The :class:`RunConfig` of :func:`add_live_arguments`' options (ValueError on bad ones), with
    ``changes`` (the command's own: ``view``, ``record_csv``, ``source_label``...).

    ``--motor-udp`` becomes ``motor_udp``; any other output flag given, a factory in ``outputs``."""
    chosen = [(opt, getattr(args, opt.dest)) for opt in OUTPUT_OPTIONS if getattr(args, opt.dest, None) is not None]
    for opt, value in chosen:
        opt.check(value)  # fail before anything opens
    extras: dict[str, dict] = {}
    for opt in OUTPUT_OPTIONS:
        for sub in opt.options:
            text = getattr(args, sub.dest, None)
            if text is None:
                continue
            if getattr(args, opt.dest, None) is None:
                raise ValueError(f"{sub.flag} needs {opt.flag}")
            extras.setdefault(opt.dest, {})[sub.keyword] = sub.parse(text)
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    kw = {"host": args.host, "port": args.port, "motor_udp": getattr(args, "motor_udp", None), "rt_priority": parse_rt_priority(args.rt_priority)}
    kw["outputs"] = tuple(_output_factory(opt, value, extras.get(opt.dest, {}), getattr(args, "config", None))
                          for opt, value in chosen if opt.dest != "motor_udp")
    for flag, name in (("--record-dir", "record_dir"), ("--log-dir", "log_dir")):
        value = getattr(args, name, None)
        if value is not None:
            if not Path(value).is_dir():
                raise ValueError(f"{flag} {value}: not a folder")
            kw[name] = value
    return RunConfig(**{**kw, **changes})
