"""The live runtime: one tick at a time (loop thread), read, update, write (as ros2_control's
``read(); update(); write()``)::

    LiveRuntime.step(grid index)            # the same code offline and in real time
        read:   the commands posted (app.bus.Mailbox), then the source
                (JSBSim stepped by the loop | MAVLink on its own thread | log replay at --speed)
        update: Pipeline.step(t_s, samples, preview) -> CueFrame
        write:  rig outputs (motor UDP first: app.rig.output.RigOutput, never blocking)
                -> FrameBus (latest frame + bounded history; the dashboard reads it, never blocks)
                -> CSV recorder (writer thread, bounded queue)

The timing (the deadline loop, the run's grid) is :mod:`app.loop`'s, the message passing
:mod:`app.bus`'s, the wiring (what is opened, in which order, and closed) :mod:`app.run`'s.

Time: the runtime's ``t_s`` is *run time*: ``n * dt_s`` over the ticks that ran unpaused, where
``n`` counts grid slots (a skipped, overrun slot still advances run time: the loop stays on the
wall-clock grid). A JSBSim source is advanced to ``t_s`` on each tick (sim time = run time); a
replay releases the samples whose ``(t - t_first) / speed <= t_s``; a MAVLink source is drained.

Everything that changes the run (parameters, pause, reset, a new source, recording) is a command of
:mod:`app.bus` posted to the runtime's :class:`~app.bus.Mailbox` from any thread and applied at the
start of a tick, before the source is polled: a tick always runs on one consistent set of parameters.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from aircraft.mavlink.link import LinkPolicy
from cueing import latency
from cueing.params import CueingParams
from cueing.pipeline import Pipeline, preview_window_s
from cueing.stages import tilt_from_cab
from cueing.types import CueFrame

from .bus import (
    FrameBus,
    Mailbox,
    Reset,
    RuntimeStatus,
    SetParams,
    SetPaused,
    SourceFactory,
    SinkStatus,
    SourceStatus,
    StartRecording,
    StopRecording,
    StopRun,
    SwitchSource,
    TickInfo,
    UpdateParams,
    recording_path,
)
from .live_options import MAX_LATENCY_BUDGET_S
from .loop import NS_PER_S
from .recording import CsvRecorder
from .rig.output import RigOutput
from .sources import DrainedSource, LogReplay, Source, as_source

log = logging.getLogger(__name__)



@dataclass(frozen=True)
class _SourceReady:
    source: Source
    factory: SourceFactory
    label: str



def prepare_for(params: CueingParams, changes: dict | None = None) -> None:
    """Build what new parameters need before the loop uses them (the MPC's QP matrices take ~10 ms,
    a missed tick or two if built on the 10 ms path). Invalid changes are left to the loop to refuse."""
    try:
        candidate = params.replace(**changes) if changes else params
    except ValueError:
        return
    if candidate.algorithm == "mpc":
        from cueing.mpc import prepare

        prepare(candidate)


def live_pipeline(params: CueingParams) -> Pipeline:
    """The pipeline of a live run: :class:`cueing.live.LivePipeline` on the compiled chain when it
    is cached (the tick of ``params``' algorithm loaded now, before the loop starts), else on the plain-Python chain, with the
    compile started in the background (:func:`compile_chain_in_background`)."""
    from cueing import live
    from cueing.compiled import cache_dir

    if cache_dir() is not None:  # numba imported first, so what its import ran (LLVM's static initialisers) goes before the load's linker runs
        try:
            import numba  # noqa: F401
        except ImportError:
            pass
        release_compiler_pages()
    try:
        chain = live.load(params)
    except Exception as exc:  # noqa: BLE001 - a chain numba cannot load (or a state it cannot hold): run Python
        log.warning("the compiled cueing chain did not load (%s: %s); this run uses the plain-Python chain", type(exc).__name__, exc)
        return live.LivePipeline(params)
    if chain is None:
        compile_chain_in_background()
    else:
        release_compiler_pages()
    return live.LivePipeline(params, chain=chain)


#: ``madvise``'s advice to reclaim the pages of a range now (Linux 5.4 and newer)
MADV_PAGEOUT = 21


def release_compiler_pages() -> int:
    """Give back the pages of the compiler's own library (LLVM, in llvmlite's ``libllvmlite``) once
    the compiled chain is loaded: loading runs LLVM's linker, importing numba runs its static
    initialisers, and together they leave some 70 MB of its code resident that no tick runs (a
    tick is machine code of its own). ``madvise(MADV_PAGEOUT)`` on its read-only mappings asks
    the kernel to reclaim them; a later load (another algorithm's tick) reads back what it needs
    from the file. Best effort: returns the bytes advised, 0 where the OS cannot (not Linux, an
    older kernel) or numba is not loaded."""
    if "llvmlite.binding" not in sys.modules or not sys.platform.startswith("linux"):
        return 0
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        madvise = libc.madvise
        madvise.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int)
        with open("/proc/self/maps", encoding="ascii", errors="replace") as fh:
            lines = fh.readlines()
    except (OSError, AttributeError):
        return 0
    advised = 0
    for line in lines:
        fields = line.split()
        if len(fields) < 6 or not fields[5].endswith("libllvmlite.so") or "w" in fields[1]:
            continue
        start, end = (int(x, 16) for x in fields[0].split("-"))
        if madvise(start, end - start, MADV_PAGEOUT) == 0:
            advised += end - start
    if advised:
        log.debug("released %.0f MB of the compiler's code pages", advised / 2**20)
    return advised


#: what the background compile runs: at the lowest priority (SCHED_IDLE where the OS has it),
#: so a live loop on the same cores never waits for it
_COMPILE_CODE = """
import os
try:
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
except (AttributeError, OSError):
    pass
os.setpriority(os.PRIO_PROCESS, 0, 19)
from cueing.live import compile_ahead
compile_ahead()
"""


def compile_chain_in_background() -> subprocess.Popen | None:
    """Start a process that compiles the live chain into numba's cache (:func:`cueing.live.compile_ahead`,
    about 50 s of CPU at the lowest priority), unless numba or its cache is missing or one is under
    way. It outlives the run if need be; the next live run loads what it compiled."""
    import importlib.util

    from cueing import live
    from cueing.compiled import cache_dir

    if importlib.util.find_spec("numba") is None or cache_dir() is None or live.ready() or live.compiling():
        return None
    log.info("compiling the cueing chain for the live loop in the background; this run uses the plain-Python chain")
    return subprocess.Popen([sys.executable, "-c", _COMPILE_CODE], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True, close_fds=True)


class LiveRuntime:
    """Owns the source, the pipeline and the CSV recorder; :meth:`step` runs one tick (loop thread only).

    ``outputs`` (motor UDP, any other :class:`~app.rig.output.RigOutput`) are written each tick, first; they
    belong to the caller, who closes them after the runtime. Satisfies :class:`app.bus.RuntimeView`.
    """

    def __init__(
        self,
        source_factory: SourceFactory,
        params: CueingParams,
        *,
        source_label: str = "",
        outputs: Sequence[RigOutput] = (),
        record_csv: str | Path | None = None,
        bus: FrameBus | None = None,
        link_policy: LinkPolicy | None = None,
        record_dir: str | Path = ".",
        log_dir: str | Path | None = None,
        latency_budget_s: float = 0.0,
        compiled_chain: bool = False,
        helper_rt_priority: int | None = None,
    ) -> None:
        """``record_dir``: where the dashboard's recordings go (by file name only); ``log_dir``: the
        folder the dashboard may replay logs from (None: none). ``record_csv``, from the command
        line, is any path. ``latency_budget_s``: a live link's samples are held this long and handed
        to the MPC as its preview (:mod:`cueing.latency`; the cab is then this late); a source that
        knows its future (a scripted flight, a replay) is never held. ``compiled_chain``: run the
        live ticks (the classical washout, ROMA, the MPC with its preview or without) on the
        chain's compiled copy (:class:`cueing.live.LivePipeline`, the same numbers) when numba
        has it cached, loaded here (1-2 s); when it is not cached yet, this run goes on the
        plain-Python chain and a process of its own compiles it for the next
        (:func:`compile_chain_in_background`). ``helper_rt_priority``: ``SCHED_FIFO`` for the CSV
        writer's thread (:mod:`app.priority`; a run whose loop is real-time passes
        :data:`~app.priority.HELPER_RT_PRIORITY`; None: normal priority)."""
        if not (latency_budget_s >= 0.0 and latency_budget_s <= MAX_LATENCY_BUDGET_S):
            raise ValueError(f"the latency budget must be in [0, {MAX_LATENCY_BUDGET_S:g}] s, got {latency_budget_s!r}")
        self.latency_budget_s = float(latency_budget_s)
        self._hold = latency.HoldState()
        self.record_dir = Path(record_dir)
        self.helper_rt_priority = helper_rt_priority
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.link_policy = link_policy if link_policy is not None else LinkPolicy()  # dashboard switches: loopback listen only
        self.sources_refused = 0
        self.params = params
        self.pipeline = live_pipeline(params) if compiled_chain else Pipeline(params)
        self._kinds_loading: set[bool] = set()  # the compiled ticks loaded, or loading, mid-run (by "is the MPC")
        self._compiled_tick_loaded = False  # set by the loading thread, taken up by the loop's
        self._tick_loader: threading.Thread | None = None
        self.mailbox: Mailbox = Mailbox()
        self.bus = bus if bus is not None else FrameBus()
        self.outputs: tuple[RigOutput, ...] = tuple(outputs)
        self._factory = source_factory
        self.source_label = source_label
        self.source: Source = as_source(source_factory())
        self.recorder: CsvRecorder | None = CsvRecorder(record_csv, rt_priority=helper_rt_priority) if record_csv is not None else None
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
        self._closed_source: SourceStatus | None = None  # the source's last status, once closed
        # the run's end: a Stop asked for (the dashboard's), a faulted output; then the parking phase
        self.stop_requested = False
        self.parking = False
        self.faults: dict[int, str] = {}  # output index -> why it faulted (never written again)

    @property
    def motor_sink(self) -> RigOutput | None:
        """The first output (the motor output when there is one), for the views."""
        return self.outputs[0] if self.outputs else None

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
            prepare_for(self.params, command.changes)  # the MPC's QP design, here on the caller's thread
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
            if isinstance(cmd.factory, LogReplay):
                cmd = dataclasses.replace(cmd, factory=cmd.factory.under(self.log_dir))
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
            self._load_compiled_tick()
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
            self._load_compiled_tick()
        elif isinstance(cmd, SetPaused):
            if self.paused and not cmd.paused and isinstance(self.source, DrainedSource):
                self._re_engage()  # a live feed kept running during the pause: the filters restart
            self.paused = cmd.paused
        elif isinstance(cmd, StopRun):
            self.stop_requested = True
        elif isinstance(cmd, Reset):
            self._replace_source(None, self._factory, self.source_label)
        elif isinstance(cmd, _SourceReady):
            self._replace_source(cmd.source, cmd.factory, cmd.label)
        elif isinstance(cmd, StartRecording):
            try:
                path = recording_path(self.record_dir, cmd.path) if cmd.confined else Path(cmd.path)
            except ValueError as exc:
                self._set_error(f"not recording: {exc}")
                return
            self._stop_recording()
            try:
                self.recorder = CsvRecorder(path, exclusive=cmd.confined, rt_priority=self.helper_rt_priority)
            except Exception as exc:
                exists = cmd.confined and path.exists()
                self._set_error(f"cannot record to {path}: " + ("it exists, and a recording never overwrites a file" if exists else str(exc)))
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
        self._re_engage()
        self.run_index = 0
        self._fresh = True
        self.generation += 1
        threading.Thread(target=old.close, name="polarstar-source-close", daemon=True).start()

    def _re_engage(self) -> None:
        """Forget the source's history (the filters restart on the next sample). Without a rig
        output the cab restarts at home; with one, the cab is never moved by a command: it stays
        where it is (angles, rates, motors), the tilt channel takes it over as it is, and the
        limits bring it to the new cueing (or the fade home) within their rate and acceleration
        bounds."""
        old = self.pipeline.state.chain
        self.pipeline.reset()
        self._hold = latency.HoldState()
        if self.outputs and any(old.angles + old.rates):
            fresh = self.pipeline.state
            kept = fresh.chain._replace(angles=old.angles, rates=old.rates, prev_angles=old.prev_angles, motors=old.motors, tilt=tilt_from_cab(old.angles, old.rates))
            self.pipeline.state = fresh._replace(chain=kept)

    def step(self, grid_index: int, t_ns: int | None = None) -> CueFrame | None:
        """One tick at grid slot ``grid_index``: read (the commands posted, then the source),
        update (the cueing chain), write (the rig outputs, then the bus, then the recorder).

        Returns the frame (None while paused: the cab holds, the outputs receive the held frame).
        """
        self._read_commands()
        overrun = self._advance(grid_index)
        inputs = self._read_source()
        frame = self._update(*inputs) if inputs is not None else None
        held = frame if frame is not None else self.last_frame
        if held is None:
            return None
        self._seq += 1
        info = TickInfo(self._seq, grid_index, t_ns if t_ns is not None else grid_index * round(self.params.dt_s * NS_PER_S), overrun, self.paused,
                        self.generation, self.parking, bool(self.faults))
        self._write(info, held)
        return frame

    def _read_commands(self) -> None:
        """Apply what other threads posted since the last tick (while parking: Stop and StopRecording only)."""
        for cmd in self.mailbox.drain():
            if self.parking and not isinstance(cmd, (StopRun, StopRecording)):
                continue  # the run is ending: no new source, parameters or pause
            self._apply(cmd)

    def _advance(self, grid_index: int) -> bool:
        """Run time to slot ``grid_index`` (a paused tick does not advance it; the first tick after
        start or reset is run time 0); True when slots were skipped since the last tick (an overrun)."""
        overrun = self._last_grid is not None and grid_index > self._last_grid + 1
        advance = 0 if self._last_grid is None else grid_index - self._last_grid
        self._last_grid = grid_index
        if self.parking:
            self.run_index += advance
        elif not self.paused:
            if self._fresh:
                self._fresh = False
            else:
                self.run_index += advance
        return overrun

    def _read_source(self) -> tuple[float, Sequence, Sequence] | None:
        """``(t_s, samples, preview)`` for the chain, or None while paused (a live feed's queue is
        still drained, its samples dropped). While parking the source is not polled: the cab fades home."""
        if self.parking:
            return self.t_s, (), ()
        if self.paused:
            if isinstance(self.source, DrainedSource):
                self.source.poll(self.t_s)
            return None
        t_s = self.t_s
        samples = self.source.poll(t_s)
        look = preview_window_s(self.pipeline.params)
        ahead = getattr(self.source, "ahead", None) if look > 0.0 else None  # a live link has none
        if ahead is not None:
            return t_s, samples, ahead(t_s, look)
        budget = self.latency_s
        if budget <= 0.0 and not self._hold.held:
            return t_s, samples, ()  # causal
        self._hold, (released, held) = latency.step(budget, self._hold, t_s, samples)
        return t_s, released, held

    @property
    def latency_s(self) -> float:
        """How late the cab runs behind a live link (s): the latency budget while the MPC (with a
        preview, ``mpc_preview_s > 0``) cues a source that does not know its future, else 0."""
        p = self.pipeline.params
        if self.latency_budget_s <= 0.0 or p.algorithm != "mpc" or p.mpc_preview_s <= 0.0 or hasattr(self.source, "ahead"):
            return 0.0
        return self.latency_budget_s

    def _load_compiled_tick(self) -> None:
        """When the present parameters' compiled tick is not loaded (the algorithm changed to one
        the run did not begin with), load it from numba's cache on a thread of its own
        (:func:`cueing.live.warm`, 0.5-1 s, once per tick kind); the ticks go on in Python (the
        same numbers) and take it up at the first tick after (:meth:`_update`)."""
        pipe = self.pipeline
        chain = getattr(pipe, "chain", None)
        kind = self.params.algorithm == "mpc"
        if chain is None or kind in self._kinds_loading or pipe.compiled:
            return
        self._kinds_loading.add(kind)
        params = self.params

        def work() -> None:
            try:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # not the loop thread's SCHED_FIFO
            except (AttributeError, OSError):
                pass
            from cueing import live

            try:
                loaded = live.warm(chain, params)
            except Exception as exc:  # noqa: BLE001 - the run goes on in Python
                log.warning("the compiled cueing tick did not load (%s: %s); the run goes on in Python", type(exc).__name__, exc)
                loaded = False
            if loaded:
                release_compiler_pages()
                self._compiled_tick_loaded = True

        self._tick_loader = threading.Thread(target=work, name="polarstar-tick-load", daemon=True)
        self._tick_loader.start()

    def _update(self, t_s: float, samples: Sequence, preview: Sequence) -> CueFrame:
        """One step of the cueing chain."""
        if self._compiled_tick_loaded:  # loaded on another thread (_load_compiled_tick): from this tick on
            self._compiled_tick_loaded = False
            self.pipeline.retry_compiled()
        frame = self.pipeline.step(t_s, samples, preview)
        held_s = self.latency_s
        if held_s > 0.0:  # the frame says how late the cab is: the playout buffer's delay plus the hold
            frame = dataclasses.replace(frame, playout_delay_s=frame.playout_delay_s + held_s)
        self.last_frame = frame
        self.frames += 1
        return frame

    def _write(self, info: TickInfo, frame: CueFrame) -> None:
        """The rig outputs first (one that raises or reports a fault is written no more and ends the
        run), then the views' bus, then the recorder."""
        for i, out in enumerate(self.outputs):
            if i in self.faults:
                continue
            try:
                out.write(info, frame)
            except Exception as exc:  # noqa: BLE001 - this output faults; the others are parked
                self._fault(i, f"{type(exc).__name__}: {exc}")
                continue
            if out.fault:  # an output that stopped itself (a device link lost)
                self._fault(i, str(out.fault))
        self.bus.publish(info, frame)
        if self.recorder is not None:
            self.recorder.write(info, frame)

    def _fault(self, index: int, why: str) -> None:
        out = self.outputs[index]
        self.faults[index] = why
        self.stop_requested = True
        self._set_error(f"{out.name} faulted ({why}); the run ends, the other outputs park the cab")
        log.error("%s faulted (%s); parking the cab on the other outputs", out.name, why)
        try:
            out.mark_fault(why)
        except Exception:  # noqa: BLE001 - already faulted
            pass

    # -- the end of a run (loop thread) ---------------------------------------------------
    @property
    def last_grid(self) -> int | None:
        """The grid slot of the last :meth:`step` (None before the first)."""
        return self._last_grid

    def begin_parking(self) -> None:
        """Start the parking phase: from the next :meth:`step` on, the source is no longer polled
        and the pipeline's fade (the stale-feed path, within the platform's rate and acceleration
        limits) brings the cab home; every output sees ``info.parking``. Commands other than Stop
        are ignored from now on."""
        if self.parking:
            return
        self.parking = True
        self.paused = False
        self._fresh = False
        p = self.params
        quick = min(p.stale_timeout_s, 2 * p.dt_s)  # the fade starts two ticks after the last sample
        if quick != p.stale_timeout_s:
            self.pipeline.set_params(p.replace(stale_timeout_s=quick))

    def at_home(self, angle_tol_rad: float = 1e-4, rate_tol_radps: float = 1e-3) -> bool:
        """True when the last frame has the cab at home and at rest (or there was no frame)."""
        f = self.last_frame
        if f is None:
            return True
        return all(abs(a) <= angle_tol_rad for a in f.cab_rad) and all(abs(w) <= rate_tol_radps for w in f.cab_rate_radps)

    def output_status(self, index: int) -> SinkStatus:
        out = self.outputs[index]
        st = out.status()
        why = self.faults.get(index)
        if why is not None and not st.detail.startswith("FAULT"):
            st = dataclasses.replace(st, detail=f"FAULT: {why}")
        return st

    def status(self) -> RuntimeStatus:
        rec = self.recorder
        last = self.last_frame
        outputs = tuple(self.output_status(i) for i in range(len(self.outputs)))
        return RuntimeStatus(
            t_s=self.t_s,
            paused=self.paused,
            params=self.params,
            source=self._closed_source if self._closed_source is not None else self.source.status(),
            source_label=self.source_label,
            stale=bool(last.stale) if last is not None else False,
            recording=str(rec.path) if rec is not None else None,
            csv_rows=(rec.rows if rec is not None else 0) + sum(r.rows for r in self._closed_recorders),
            motor_sent=sum(o.written for o in outputs),
            motor_errors=sum(o.errors for o in outputs),
            mailbox_dropped=self.mailbox.dropped,
            last_error=self.last_error,
            sources_refused=self.sources_refused,
            outputs=outputs,
            latency_s=self.latency_s,
        )

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
            self._closed_recorders.append(self.recorder)
            self.recorder = None
        for rec in self._closed_recorders:
            rec.join(timeout_s=10.0)
        if self._closed_source is None:
            self._closed_source = self.source.status()
        try:
            self.source.close()
        except Exception as exc:
            self._set_error(f"closing the source: {exc}")

