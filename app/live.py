"""The live runtime: source -> 10 ms loop -> cueing pipeline -> sinks (dashboard, CSV, UDP motors).

::

    source (JSBSim stepped by the loop | MAVLink on its own thread | log replay at --speed)
        -> LiveRuntime.step(grid index)     # the same code offline and in real time
            -> Pipeline.step(t_s, samples) -> CueFrame
                -> FrameBus (latest frame + bounded history; the dashboard reads it, never blocks)
                -> CSV writer thread (bounded queue)          -> MotorUdpSink (non-blocking)

Time: the runtime's ``t_s`` is *run time*: ``n * dt_s`` over the ticks that ran unpaused, where
``n`` counts grid slots (a skipped, overrun slot still advances run time: the loop stays on the
wall-clock grid). A JSBSim source is advanced to ``t_s`` on each tick (sim time = run time); a
replay releases the samples whose ``(t - t_first) / speed <= t_s``; a MAVLink source is drained.

Everything that changes the run (parameters, pause, reset, a new source, recording) is a command
posted to the runtime's :class:`~app.loop.Mailbox` from any thread and applied at the start of a
tick, before the source is polled: a tick always runs on one consistent set of parameters.

Offline and real time share :meth:`LiveRuntime.step`; :func:`run_offline` runs it back to back,
:func:`run_live` paces it with a :class:`~app.loop.MonotonicClock` (tests use a FakeClock) and gives
identical frames for the same input.
"""

from __future__ import annotations

import collections
import dataclasses
import gc
import logging
import math
import queue
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Protocol, Sequence

from cueing.params import CueingParams
from cueing.pipeline import Pipeline
from cueing.types import CueFrame, MotionSample

from .loop import NS_PER_S, Clock, LoopMonitor, LoopStats, Mailbox, MonotonicClock, run_loop
from .motor_output import MotorUdpSink, frame_flags, parse_destination

log = logging.getLogger(__name__)

_EPS_S = 1e-9  # same tolerance as cueing.pipeline.simulate: a sample at a tick's time belongs to it


# --------------------------------------------------------------------------------------------
# Sources, as the loop sees them
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SourceStatus:
    """What a source has done so far: ``rate_hz`` is the recent sample rate (source clock)."""

    name: str
    samples: int = 0
    rejected: int = 0
    rate_hz: float = 0.0
    finished: bool = False
    detail: str = ""


class Source(Protocol):
    """Hands the loop the samples available by run time ``t_s`` (called once per tick, loop thread)."""

    name: str

    def poll(self, t_s: float) -> Sequence[MotionSample]: ...

    def status(self) -> SourceStatus: ...

    def close(self) -> None: ...


class _RateMeter:
    """Recent sample rate from source timestamps (bounded window)."""

    def __init__(self, size: int = 64) -> None:
        self._t: collections.deque[float] = collections.deque(maxlen=size)

    def add(self, t_s: float) -> None:
        self._t.append(t_s)

    def rate_hz(self) -> float:
        if len(self._t) < 2 or self._t[-1] <= self._t[0]:
            return 0.0
        return (len(self._t) - 1) / (self._t[-1] - self._t[0])


class IteratorSource:
    """Samples pulled lazily from an iterable in time order: a JSBSim run or a log replay.

    The iterable is advanced only as far as the tick needs (a JSBSim generator is thereby stepped
    in sim time by the loop itself). ``speed`` != 1 restamps the samples to run time
    ``(t - t_first) / speed`` so the pipeline sees a consistent clock.
    Items that are not MotionSamples, or whose construction failed upstream, are counted rejected.
    """

    def __init__(self, samples: Iterable[MotionSample], name: str = "replay", speed: float = 1.0, on_close: Callable[[], None] | None = None) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be > 0, got {speed!r}")
        self.name = name
        self.speed = float(speed)
        self._it: Iterator = iter(samples)
        self._next: MotionSample | None = None
        self._t_first: float | None = None
        self._done = False
        self._count = 0
        self._rejected = 0
        self._rate = _RateMeter()
        self._on_close = on_close

    def _peek(self) -> MotionSample | None:
        while self._next is None and not self._done:
            try:
                item = next(self._it)
            except StopIteration:
                self._done = True
                break
            if isinstance(item, MotionSample):
                self._next = item
            else:
                self._rejected += 1
        return self._next

    def poll(self, t_s: float) -> list[MotionSample]:
        out: list[MotionSample] = []
        while (s := self._peek()) is not None:
            if self._t_first is None:
                self._t_first = s.t_s
            run_t = (s.t_s - self._t_first) / self.speed
            if run_t > t_s + _EPS_S:
                break
            self._next = None
            if self.speed != 1.0:
                s = dataclasses.replace(s, t_s=run_t)
            out.append(s)
            self._count += 1
            self._rate.add(s.t_s)
        return out

    def status(self) -> SourceStatus:
        return SourceStatus(self.name, self._count, self._rejected, self._rate.rate_hz(), self._done and self._next is None)

    def close(self) -> None:
        if self._on_close is not None:
            self._on_close()
            self._on_close = None
        close = getattr(self._it, "close", None)
        if close is not None:
            close()


class SteppedSource:
    """A simulation the loop advances to each tick's time: ``advance_to(t_s) -> samples``."""

    def __init__(self, sim: Any, name: str = "jsbsim") -> None:
        self.name = name
        self._sim = sim
        self._pending: collections.deque[MotionSample] = collections.deque()
        self._count = 0
        self._rate = _RateMeter()

    def poll(self, t_s: float) -> list[MotionSample]:
        # A model steps in its own increments and may overshoot t_s by a step: a sample stamped
        # after the tick waits for the first tick at or after its time (as cueing.pipeline.simulate).
        self._pending.extend(self._sim.advance_to(t_s))
        out = []
        while self._pending and self._pending[0].t_s <= t_s + _EPS_S:
            out.append(self._pending.popleft())
        self._count += len(out)
        for s in out:
            self._rate.add(s.t_s)
        return out

    def status(self) -> SourceStatus:
        sim = self._sim
        finished = bool(getattr(sim, "finished", False)) and not self._pending
        rejected = int(getattr(sim, "rejected_samples", getattr(sim, "rejected", 0)) or 0)
        detail = getattr(sim, "status", "")
        detail = detail if isinstance(detail, str) else ""
        return SourceStatus(self.name, self._count, rejected, self._rate.rate_hz(), finished, detail)

    def close(self) -> None:
        close = getattr(self._sim, "close", None)
        if close is not None:
            close()


class DrainedSource:
    """A source receiving on its own thread (MAVLink): ``drain()`` each tick, ``stats()``, ``close()``."""

    def __init__(self, receiver: Any, name: str = "mavlink") -> None:
        self.name = name
        self._rx = receiver
        self._count = 0
        self._rate = _RateMeter()

    def poll(self, t_s: float) -> list[MotionSample]:
        out = list(self._rx.drain())
        self._count += len(out)
        for s in out:
            self._rate.add(s.t_s)
        return out

    def status(self) -> SourceStatus:
        rejected, detail = 0, ""
        rate = self._rate.rate_hz()
        stats = getattr(self._rx, "stats", None)
        if stats is not None:
            try:
                st = stats()
            except Exception as exc:  # a receiver's bookkeeping must not stop the loop
                st, detail = None, f"stats failed: {exc}"
            if isinstance(st, dict):
                rejected = int(st.get("rejected", 0) or 0)
                detail = ", ".join(f"{k}={v}" for k, v in st.items() if isinstance(v, (int, float, str)))
            elif st is not None:  # aircraft.mavlink_source.MavlinkStats
                counters = getattr(st, "counters", None)
                rejected = int(getattr(counters, "rejected_samples", getattr(st, "rejected", 0)) or 0)
                parts = [f"autopilot {getattr(st, 'autopilot', '?')}"]
                if getattr(st, "imu_source", None):
                    parts.append(f"IMU {st.imu_source}")
                if getattr(st, "link_state", "up") != "up":
                    parts.append(f"link {st.link_state} ({st.link_drops} drops)")
                if getattr(st, "last_error", None):
                    parts.append(f"error: {st.last_error}")
                others = getattr(counters, "other_system", 0) + getattr(counters, "other_component", 0)
                if others:
                    parts.append(f"{others} msgs from other vehicles ignored")
                if getattr(st, "clock_conflict", False):
                    parts.append(f"CLOCK CONFLICT ({st.clock_conflicts} stamps off the time line)")
                # the receiver's arrival-clock rate of its IMU message: 0 once the feed is stale
                rates = {m.name: m.rate_hz for m in getattr(st, "messages", ())}
                if getattr(st, "imu_source", None) in rates:
                    rate = rates[st.imu_source]
                detail = ", ".join(parts)
        return SourceStatus(self.name, self._count, rejected, rate, False, detail)

    def close(self) -> None:
        self._rx.close()


def as_source(obj: Any, name: str | None = None) -> Source:
    """Wrap what a source module returns: a :class:`Source`, an object with ``advance_to``
    (stepped sim), with ``drain`` (threaded receiver), or an iterable of MotionSamples."""
    if all(hasattr(obj, a) for a in ("poll", "status", "close")):
        return obj
    if hasattr(obj, "advance_to"):
        return SteppedSource(obj, name or getattr(obj, "name", "jsbsim"))
    if hasattr(obj, "drain"):
        return DrainedSource(obj, name or getattr(obj, "name", "mavlink"))
    if hasattr(obj, "__iter__"):
        return IteratorSource(obj, name or getattr(obj, "name", "replay"), on_close=getattr(obj, "close", None))
    raise TypeError(f"not a sample source: {type(obj).__name__} (needs poll/advance_to/drain or iteration)")


SourceFactory = Callable[[], Any]


# --------------------------------------------------------------------------------------------
# Commands (posted from any thread, applied at a tick boundary)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SetParams:
    params: CueingParams


@dataclass(frozen=True)
class UpdateParams:
    """Changes to the parameters *as they are when applied* (two quick GUI edits never undo each
    other); an invalid change is refused, reported in the status, and leaves the parameters as they were."""

    changes: dict


@dataclass(frozen=True)
class SetPaused:
    paused: bool


@dataclass(frozen=True)
class Reset:
    """Back to run time 0: a fresh source from the current factory (built on a helper thread, like
    :class:`SwitchSource`), the pipeline at home."""


@dataclass(frozen=True)
class SwitchSource:
    """A new source factory; the source is built by the runtime's helper thread, not the loop.

    A factory with a ``link_spec()`` method (a MAVLink link, ``aircraft.mavlink_source.MavlinkFactory``)
    is checked against the runtime's ``link_policy`` first: refused, nothing is opened.
    """

    factory: SourceFactory
    label: str = ""


@dataclass(frozen=True)
class StartRecording:
    path: str


@dataclass(frozen=True)
class StopRecording:
    pass


@dataclass(frozen=True)
class _SourceReady:
    source: Source
    factory: SourceFactory
    label: str


# --------------------------------------------------------------------------------------------
# Sinks
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TickInfo:
    """Loop bookkeeping that travels with a frame: grid slot, run time, overrun before it, pause."""

    seq: int
    grid_index: int
    t_ns: int
    overrun: bool
    paused: bool
    generation: int  # bumps on reset / source switch: views clear their trails


class FrameBus:
    """Latest-frame slot + bounded history for readers on other threads (the dashboard).

    ``publish`` (loop thread) holds a lock for an append only; readers copy what is new since the
    sequence number they last saw. Old frames fall off the end: a slow reader loses history, never
    slows the loop.
    """

    def __init__(self, history: int = 4096) -> None:
        self._lock = threading.Lock()
        self._buf: collections.deque[tuple[TickInfo, CueFrame]] = collections.deque(maxlen=history)
        self.latest: tuple[TickInfo, CueFrame] | None = None

    def publish(self, info: TickInfo, frame: CueFrame) -> None:
        item = (info, frame)
        with self._lock:
            self._buf.append(item)
            self.latest = item

    def since(self, seq: int) -> list[tuple[TickInfo, CueFrame]]:
        """Frames with ``info.seq > seq``, oldest first (at most the history length)."""
        with self._lock:
            if not self._buf or self._buf[-1][0].seq <= seq:
                return []
            first = self._buf[0][0].seq
            start = max(0, seq + 1 - first)
            return [self._buf[i] for i in range(start, len(self._buf))]


class CsvRecorder:
    """Writes frames with ``app.cuecsv.FrameCsvWriter`` on its own thread (bounded queue, drops counted)."""

    def __init__(self, path: str | Path, capacity: int = 60_000) -> None:
        from .cuecsv import FrameCsvWriter

        self.path = Path(path)
        self._writer = FrameCsvWriter(self.path)
        self._q: queue.Queue = queue.Queue(maxsize=capacity)
        self.rows = 0
        self.dropped = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="polarstar-csv", daemon=True)
        self._thread.start()

    def write(self, frame: CueFrame) -> None:
        try:
            self._q.put_nowait(frame)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while True:
            frame = self._q.get()
            if frame is None:
                break
            if self.error is None:
                try:
                    self._writer.write(frame)
                    self.rows += 1
                except Exception as exc:  # disk full...: report, keep the loop alive
                    self.error = str(exc)

    def close(self, timeout_s: float = 10.0) -> None:
        self._q.put(None)
        self._thread.join(timeout=timeout_s)
        try:
            self._writer.close()
        except Exception as exc:
            self.error = self.error or str(exc)


# --------------------------------------------------------------------------------------------
# The runtime
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RuntimeStatus:
    """A snapshot for the dashboard's status panel."""

    t_s: float
    paused: bool
    params: CueingParams
    source: SourceStatus
    source_label: str
    stale: bool
    recording: str | None
    csv_rows: int
    motor_sent: int
    motor_errors: int
    mailbox_dropped: int
    last_error: str
    sources_refused: int = 0  # source switches the link policy refused


def _prepare_for(params: CueingParams, changes: dict | None = None) -> None:
    """Build what new parameters need before the loop uses them (the MPC's QP matrices take ~10 ms,
    a missed tick or two if built on the 10 ms path). Invalid changes are left to the loop to refuse."""
    try:
        candidate = params.replace(**changes) if changes else params
    except ValueError:
        return
    if candidate.algorithm == "mpc":
        from cueing.mpc import prepare

        prepare(candidate)


class LiveRuntime:
    """Owns the source, the pipeline and the sinks; :meth:`step` runs one tick (loop thread only)."""

    def __init__(
        self,
        source_factory: SourceFactory,
        params: CueingParams,
        *,
        source_label: str = "",
        motor_sink: MotorUdpSink | None = None,
        record_csv: str | Path | None = None,
        bus: FrameBus | None = None,
        link_policy: Any = None,
    ) -> None:
        if link_policy is None:
            from aircraft.mavlink_link import LinkPolicy

            link_policy = LinkPolicy()  # switches to a MAVLink link: listen on loopback only
        self.link_policy = link_policy
        self.sources_refused = 0
        self.params = params
        self.pipeline = Pipeline(params)
        self.mailbox: Mailbox = Mailbox()
        self.bus = bus if bus is not None else FrameBus()
        self.motor_sink = motor_sink
        self._factory = source_factory
        self.source_label = source_label
        self.source: Source = as_source(source_factory())
        self.recorder: CsvRecorder | None = CsvRecorder(record_csv) if record_csv is not None else None
        self._closed_recorders: list[CsvRecorder] = []
        self.paused = False
        self.run_index = 0  # grid slots run unpaused since the last reset
        self._fresh = True
        self._last_grid: int | None = None
        self._seq = 0
        self.generation = 0
        self.frames = 0
        self.last_frame: CueFrame | None = None
        self.last_error = ""
        self._error_lock = threading.Lock()

    # -- from any thread ----------------------------------------------------------------
    def post(self, command: Any) -> None:
        """Enqueue a command; a :class:`SwitchSource` is built on a helper thread first."""
        if isinstance(command, SwitchSource):  # from outside (a Reset rebuilds what was allowed)
            refusal = self._refusal(command)
            if refusal is not None:
                with self._error_lock:
                    self.sources_refused += 1
                    self.last_error = refusal
                log.warning("%s", refusal)
                return
        if isinstance(command, Reset):  # a fresh source from the current factory, built off the loop too
            command = SwitchSource(self._factory, self.source_label)
        if isinstance(command, UpdateParams):
            _prepare_for(self.params, command.changes)  # the MPC's QP design, here on the caller's thread
        if isinstance(command, SwitchSource):
            threading.Thread(target=self._build_source, args=(command,), name="polarstar-source-build", daemon=True).start()
        else:
            self.mailbox.post(command)

    def _refusal(self, cmd: SwitchSource) -> str | None:
        """Why the link policy refuses ``cmd`` (one line), or None. Nothing is opened here."""
        link_spec = getattr(cmd.factory, "link_spec", None)
        if link_spec is None:
            return None
        try:
            self.link_policy.check(link_spec())
        except ValueError as exc:  # LinkError: a bad string, a path, a link not allowed
            return f"source switch refused: {exc}"
        except Exception as exc:  # noqa: BLE001 - whatever it is, it is not opened
            return f"source switch refused: {type(exc).__name__}"
        return None

    def _build_source(self, cmd: SwitchSource) -> None:
        try:
            src = as_source(cmd.factory())
        except Exception as exc:  # bad URL, missing file, failed trim: shown, the run goes on
            self._set_error(f"source {cmd.label or ''} failed: {exc}")
            return
        self.mailbox.post(_SourceReady(src, cmd.factory, cmd.label))

    def _set_error(self, text: str) -> None:
        with self._error_lock:
            self.last_error = text

    # -- loop thread --------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Run time of the current tick, on the pipeline's integer-nanosecond grid
        (``cueing.pipeline.tick_times``): the same floats as an offline run."""
        return self.run_index * round(self.params.dt_s * NS_PER_S) / NS_PER_S

    def _apply(self, cmd: Any) -> None:
        if isinstance(cmd, SetParams):
            if cmd.params.dt_s != self.params.dt_s:
                self._set_error("parameters not changed: dt_s cannot change during a run (the loop's period)")
                return
            self.params = cmd.params
            self.pipeline.set_params(cmd.params)
        elif isinstance(cmd, UpdateParams):
            if "dt_s" in cmd.changes and cmd.changes["dt_s"] != self.params.dt_s:
                self._set_error("parameters not changed: dt_s cannot change during a run (the loop's period)")
                return
            try:
                new = self.params.replace(**cmd.changes)
            except ValueError as exc:
                self._set_error(f"parameters not changed: {exc}")
                return
            self.params = new
            self.pipeline.set_params(new)
        elif isinstance(cmd, SetPaused):
            if self.paused and not cmd.paused and isinstance(self.source, DrainedSource):
                self.pipeline.reset()  # a live feed kept running during the pause: re-engage from home
            self.paused = cmd.paused
        elif isinstance(cmd, Reset):
            self._replace_source(None, self._factory, self.source_label)
        elif isinstance(cmd, _SourceReady):
            self._replace_source(cmd.source, cmd.factory, cmd.label)
        elif isinstance(cmd, StartRecording):
            self._stop_recording()
            try:
                self.recorder = CsvRecorder(cmd.path)
            except Exception as exc:
                self._set_error(f"cannot record to {cmd.path}: {exc}")
        elif isinstance(cmd, StopRecording):
            self._stop_recording()

    def _stop_recording(self) -> None:
        if self.recorder is not None:
            rec, self.recorder = self.recorder, None
            self._closed_recorders.append(rec)
            threading.Thread(target=rec.close, name="polarstar-csv-close", daemon=True).start()

    def _replace_source(self, new: Source | None, factory: SourceFactory, label: str) -> None:
        old = self.source
        if new is None:
            try:
                new = as_source(factory())
            except Exception as exc:
                self._set_error(f"reset failed: {exc}")
                return
        self.source, self._factory, self.source_label = new, factory, label
        self.pipeline.reset()
        self.run_index = 0
        self._fresh = True
        self.generation += 1
        threading.Thread(target=old.close, name="polarstar-source-close", daemon=True).start()

    def step(self, grid_index: int, t_ns: int | None = None) -> CueFrame | None:
        """One tick at grid slot ``grid_index``: commands, source, pipeline, sinks.

        Returns the frame (None while paused: the cab holds, sinks receive the held frame).
        """
        for cmd in self.mailbox.drain():
            self._apply(cmd)
        overrun = self._last_grid is not None and grid_index > self._last_grid + 1
        advance = 0 if self._last_grid is None else grid_index - self._last_grid
        self._last_grid = grid_index
        if self.paused:
            if isinstance(self.source, DrainedSource):
                self.source.poll(self.t_s)  # keep a live feed's queue short; samples dropped
            frame = None
        else:
            if self._fresh:
                self._fresh = False  # the first tick after start or reset is run time 0
            else:
                self.run_index += advance
            t_s = self.t_s
            samples = self.source.poll(t_s)
            frame = self.pipeline.step(t_s, samples)
            self.last_frame = frame
            self.frames += 1
        held = frame if frame is not None else self.last_frame
        if held is None:
            return None
        self._seq += 1
        info = TickInfo(self._seq, grid_index, t_ns if t_ns is not None else grid_index * round(self.params.dt_s * NS_PER_S), overrun, self.paused, self.generation)
        self.bus.publish(info, held)
        if frame is not None and self.recorder is not None:
            self.recorder.write(frame)
        if self.motor_sink is not None:
            self.motor_sink.send(grid_index, info.t_ns, held, frame_flags(held, overrun=overrun, paused=self.paused))
        return frame

    def status(self) -> RuntimeStatus:
        rec = self.recorder
        last = self.last_frame
        sink = self.motor_sink
        return RuntimeStatus(
            t_s=self.t_s,
            paused=self.paused,
            params=self.params,
            source=self.source.status(),
            source_label=self.source_label,
            stale=bool(last.stale) if last is not None else False,
            recording=str(rec.path) if rec is not None else None,
            csv_rows=(rec.rows if rec is not None else 0) + sum(r.rows for r in self._closed_recorders),
            motor_sent=sink.sent if sink else 0,
            motor_errors=sink.errors if sink else 0,
            mailbox_dropped=self.mailbox.dropped,
            last_error=self.last_error,
            sources_refused=self.sources_refused,
        )

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
            self._closed_recorders.append(self.recorder)
            self.recorder = None
        for rec in self._closed_recorders:
            rec._thread.join(timeout=10.0)
        try:
            self.source.close()
        except Exception as exc:
            self._set_error(f"closing the source: {exc}")
        if self.motor_sink is not None:
            self.motor_sink.close()


# --------------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LiveStats:
    """What a run did: loop figures, frames, the source, the sinks, the dashboard."""

    loop: LoopStats
    frames: int
    run_time_s: float
    source: SourceStatus
    csv_rows: int
    motor_sent: int
    motor_errors: int
    url: str | None
    dashboard_refresh_hz: float  # mean over the run

    def summary(self) -> str:
        lp = self.loop
        return (
            f"{self.frames} ticks ({self.run_time_s:.2f} s run time), loop: {lp.missed_ticks} missed in {lp.overruns} overruns, "
            f"jitter p50 {lp.jitter_p50_ns / 1e3:.0f} us p99 {lp.jitter_p99_ns / 1e3:.0f} us max {lp.jitter_max_ns / 1e3:.0f} us; "
            f"source {self.source.name}: {self.source.samples} samples, {self.source.rejected} rejected"
            + (f"; CSV {self.csv_rows} rows" if self.csv_rows else "")
            + (f"; motor UDP {self.motor_sent} sent, {self.motor_errors} errors" if self.motor_sent or self.motor_errors else "")
        )


def _enter_realtime(priority: int) -> tuple | None:
    """SCHED_FIFO for the calling thread; returns what to restore (None when refused)."""
    import os

    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return old
    except (AttributeError, OSError, ValueError) as exc:
        log.warning("real-time priority %s refused (%s); running at normal priority", priority, exc)
        return None


def _raise_nice(nice: int) -> int | None:
    """Nice value ``nice`` for the calling thread (threads started later inherit it: the dashboard's,
    viser's, the CSV writer's), so that a thread holding the GIL is not starved by other programs
    while the loop thread waits for it. Returns the old value (None when refused)."""
    import os

    try:
        old = os.getpriority(os.PRIO_PROCESS, 0)
        os.setpriority(os.PRIO_PROCESS, 0, nice)
        return old
    except (AttributeError, OSError):
        return None


def _leave_realtime(old: tuple) -> None:
    import os

    try:
        os.sched_setscheduler(0, old[0], old[1])
    except OSError:
        pass


def run_offline(source_factory: SourceFactory, params: CueingParams, n_ticks: int) -> list[CueFrame]:
    """``n_ticks`` of :meth:`LiveRuntime.step` back to back, no clock: the offline twin of :func:`run_live`."""
    rt = LiveRuntime(source_factory, params)
    try:
        frames = [rt.step(n) for n in range(n_ticks)]
    finally:
        rt.close()
    return [f for f in frames if f is not None]


def run_live(
    source_factory: SourceFactory,
    params: CueingParams,
    *,
    view: bool = True,
    host: str = "127.0.0.1",
    port: int = 8080,
    duration_s: float | None = None,
    record_csv: str | Path | None = None,
    motor_udp: str | int | None = None,
    source_label: str = "",
    clock: Clock | None = None,
    stop_when_finished: bool | None = None,
    dashboard_options: dict | None = None,
    on_frame: Callable[[CueFrame], None] | None = None,
    stop_event: threading.Event | None = None,
    view_process: bool = True,
    rt_priority: int | None = None,
    switch_interval_s: float | None = 0.0005,
    link_policy: Any = None,
    out=sys.stdout,
) -> LiveStats:
    """Run a source through the cueing pipeline in real time (100 Hz at the default ``dt_s``).

    - ``source_factory()``: builds the source (called again on Reset); see :func:`as_source`.
    - ``view``: serve the dashboard on ``host:port`` (127.0.0.1 by default) and print its URL.
    - ``duration_s``: stop after this much wall-clock time (None: until Ctrl-C, or until the source
      finishes when ``stop_when_finished``; default: stop at the end only without a view).
    - ``record_csv``: write every frame to this cue CSV.
    - ``motor_udp``: ``PORT`` or ``HOST:PORT`` for the UDP motor output (off when None).
    - ``clock``: a :class:`~app.loop.Clock` (tests pass a FakeClock).
    - ``view_process``: run the dashboard in a process of its own (default), so its Python work
      never holds the loop's GIL; False keeps it in this process (a thread).
    - ``stop_event``: set it (from any thread) to end the run at the next tick.
    - ``rt_priority``: run the loop thread under ``SCHED_FIFO`` at this priority (1-99), and the
      run's other threads at nice -10 (needs CAP_SYS_NICE; refused with a message otherwise, the
      run goes on at normal priority). Off by default.
    - ``switch_interval_s``: Python's GIL switch interval during the run (default 0.5 ms instead of
      5 ms): how long the loop may wait for the GIL held by the dashboard or a source thread.
    - ``link_policy``: which MAVLink links a source switch (the dashboard's) may open
      (:class:`aircraft.mavlink_link.LinkPolicy`; default: listen on loopback only).
    - ``out``: where the dashboard's URL line goes (diagnostics go to the ``logging`` module).

    Ctrl-C stops the run cleanly (the stats are still returned).
    """
    clock = clock or MonotonicClock()
    sink = MotorUdpSink(*reversed(parse_destination(motor_udp))) if motor_udp is not None else None
    old_nice = _raise_nice(-10) if rt_priority is not None else None
    try:
        _prepare_for(params)  # before the clock starts
        runtime = LiveRuntime(source_factory, params, source_label=source_label, motor_sink=sink, record_csv=record_csv, link_policy=link_policy)
    except BaseException:
        if sink is not None:
            sink.close()
        if old_nice is not None:
            _raise_nice(old_nice)
        raise
    monitor = LoopMonitor()
    period_ns = round(params.dt_s * NS_PER_S)
    if stop_when_finished is None:
        stop_when_finished = not view
    dash = None
    if view:
        try:
            if view_process:
                from .dashboard_process import DashboardProcess

                bridge_prio = max(1, rt_priority - 1) if rt_priority is not None else None
                dash = DashboardProcess(runtime, monitor, host=host, port=port, out=out, bridge_rt_priority=bridge_prio, **(dashboard_options or {}))
            else:
                from .dashboard import run_dashboard

                dash = run_dashboard(runtime, monitor, host=host, port=port, out=out, **(dashboard_options or {}))
        except BaseException:  # a bad host, Ctrl-C while starting: leave nothing open
            runtime.close()
            if old_nice is not None:
                _raise_nice(old_nice)
            raise
    stop = stop_event if stop_event is not None else threading.Event()
    t0: list[int] = []
    end_ns = None if duration_s is None else round(duration_s * NS_PER_S)

    def tick(k: int, deadline_ns: int) -> None:
        if not t0:
            t0.append(deadline_ns)
        grid = (deadline_ns - t0[0]) // period_ns
        frame = runtime.step(grid, deadline_ns - t0[0])
        if frame is not None and on_frame is not None:
            on_frame(frame)

    told_finished = [False]

    def should_stop(k: int) -> bool:
        if stop.is_set():
            return True
        if end_ns is not None and t0 and clock.now_ns() - t0[0] >= end_ns:
            return True
        if k > 0 and k % 10 == 0 or stop_when_finished:
            finished = runtime.source.status().finished
            if finished and stop_when_finished and k > 0:
                return True
            if finished and not told_finished[0]:
                told_finished[0] = True
                log.info("the source has finished (the cab fades home); Reset in the dashboard runs it again, Ctrl-C quits")
            elif not finished:
                told_finished[0] = False
        return False

    old_switch = sys.getswitchinterval()
    if switch_interval_s is not None:
        sys.setswitchinterval(switch_interval_s)
    old_sched = _enter_realtime(rt_priority) if rt_priority is not None else None
    gc.freeze()  # everything built so far (modules, JSBSim, the dashboard bridge) leaves the GC's scans: shorter pauses
    stats: LoopStats
    try:
        stats = run_loop(clock, period_ns, tick, should_stop, monitor=monitor)
    except KeyboardInterrupt:
        stats = monitor.stats()
    finally:
        if old_sched is not None:
            _leave_realtime(old_sched)
        if old_nice is not None:
            _raise_nice(old_nice)
        sys.setswitchinterval(old_switch)
        refresh = dash.mean_refresh_hz() if dash is not None else 0.0
        url = dash.url if dash is not None else None
        if dash is not None:
            dash.close()
        status = runtime.status()
        runtime.close()
    status2 = runtime.status()
    return LiveStats(
        loop=stats,
        frames=runtime.frames,
        run_time_s=runtime.t_s,
        source=status.source,
        csv_rows=status2.csv_rows,
        motor_sent=status2.motor_sent,
        motor_errors=status2.motor_errors,
        url=url,
        dashboard_refresh_hz=refresh,
    )


# --------------------------------------------------------------------------------------------
# Command-line options shared by the live commands (fly, connect, replay)
# --------------------------------------------------------------------------------------------


def add_live_arguments(parser) -> None:
    """``--host``, ``--port``, ``--motor-udp``, ``--rt-priority`` for a command that calls :func:`run_live`."""
    parser.add_argument("--host", default="127.0.0.1", help="dashboard address to bind (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8080, help="dashboard port (default 8080; the next free one if busy)")
    parser.add_argument("--motor-udp", metavar="[HOST:]PORT", default=None,
                        help="send motor angles each tick as UDP datagrams (docs/dashboard.md); off by default, host 127.0.0.1")
    parser.add_argument("--rt-priority", type=int, default=None, metavar="N",
                        help="run the 10 ms loop thread SCHED_FIFO at priority N (1-99; needs CAP_SYS_NICE)")
    parser.add_argument("--dashboard-mavlink", choices=("loopback", "any"), default="loopback",
                        help="MAVLink links the dashboard may switch to: loopback (default: udpin:/tcpin: on 127.0.0.1 only) "
                        "or any (other hosts, all interfaces, outbound tcp:/udpout:, serial devices)")


def live_kwargs(args) -> dict:
    """The :func:`run_live` keywords from :func:`add_live_arguments`' options (ValueError on bad ones)."""
    if args.motor_udp is not None:
        parse_destination(args.motor_udp)  # fail before anything opens
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {args.port}")
    if args.rt_priority is not None and not 1 <= args.rt_priority <= 99:
        raise ValueError(f"--rt-priority must be in 1..99, got {args.rt_priority}")
    return {"host": args.host, "port": args.port, "motor_udp": args.motor_udp, "rt_priority": args.rt_priority}
