"""The dashboard in a process of its own, so that it never holds the loop's GIL.

The viser server, its websocket serialisation and the 40 Hz refresh cost several percent of a core
in Python. In the loop's process that work holds the GIL in slices, and on a busy machine a thread
holding the GIL can be descheduled while the loop thread waits for it: late ticks. Here the
:class:`~app.dashboard.Dashboard` runs unchanged in a child process (``python -m
app.dashboard FD NICE``, talking over a socket pair; not ``multiprocessing``'s spawn, which
would re-run the caller's main script) against a
:class:`RemoteRuntime` that looks like the live runtime to it; the loop's process keeps only a
light *bridge* thread that every 25 ms forwards the new finished frames and (every 100 ms) a status
snapshot over a pipe, and turns the child's commands back into :meth:`LiveRuntime.post` calls.

If the child dies, the bridge stops and says so; the loop goes on.
"""

from __future__ import annotations

import dataclasses
import io
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection

from ..bus import FrameBus, MonitorView, RuntimeStatus, RuntimeView, SinkStatus, SourceStatus
from ..loop import LoopStats
from ..priority import try_fifo
from .panel import Dashboard

BRIDGE_PERIOD_S = 0.025
STATUS_EVERY = 4  # bridge periods
START_TIMEOUT_S = 60.0
#: niceness of the dashboard process (and every thread it starts: viser's server, its pool, the
#: refresh): on a small machine the loop, at nice 0, then wins the CPU whenever it wants it
DASHBOARD_NICE = 10


@dataclass(frozen=True)
class _Hello:
    params: object
    source_label: str
    source_name: str
    motor: bool
    generation: int
    paused: bool
    log_dir: str | None = None  # the dashboard shows a log field only when the loop allows one
    record_dir: str = "."


def _snapshot(runtime: RuntimeView, monitor: MonitorView):
    return ("status", runtime.status(), monitor.stats(), monitor.recent(), runtime.generation, runtime.source.name)


class RemoteMonitor:
    """The loop monitor's figures as last received."""

    def __init__(self) -> None:
        self._stats = LoopStats(0, 0, 0, 0, 0, 0, 0, 0)
        self._recent = {"rate_hz": 0.0, "jitter_p99_ms": 0.0, "jitter_max_ms": 0.0}

    def stats(self) -> LoopStats:
        return self._stats

    def recent(self) -> dict:
        return dict(self._recent)


class RemoteRuntime:
    """What the Dashboard needs of a LiveRuntime (:class:`app.bus.RuntimeView`), fed from the loop's
    process over a pipe. ``source`` is a :class:`~app.bus.SourceStatus` naming the source and
    ``motor_sink`` the first output's :class:`~app.bus.SinkStatus` (None without an output)."""

    def __init__(self, conn, hello: _Hello, send_lock: threading.Lock) -> None:
        self._conn = conn
        self._send_lock = send_lock
        self.bus = FrameBus()
        self.params = hello.params
        self.source_label = hello.source_label
        self.source = SourceStatus(hello.source_name)
        self.motor_sink: SinkStatus | None = SinkStatus("motor UDP") if hello.motor else None  # the first output's status
        self.generation = hello.generation
        self.paused = hello.paused
        self.log_dir = hello.log_dir
        self.record_dir = hello.record_dir
        self._status: RuntimeStatus | None = None
        self.local_error = ""

    def status(self) -> RuntimeStatus:
        if self._status is None:
            return RuntimeStatus(0.0, self.paused, self.params, SourceStatus(self.source.name), self.source_label, False, None, 0, 0, 0, 0, "")
        return self._status

    def post(self, command) -> None:
        try:
            with self._send_lock:
                self._conn.send(("cmd", command))
        except (OSError, EOFError, ValueError):
            pass  # the loop's process is gone
        except Exception as exc:  # noqa: BLE001 - e.g. a factory that cannot be pickled
            self.local_error = f"cannot send {type(command).__name__} to the loop: {exc}"

    def apply(self, msg, monitor: RemoteMonitor) -> None:
        kind = msg[0]
        if kind == "frames":
            for info, frame in msg[1]:
                self.bus.publish(info, frame)
        elif kind == "status":
            _, status, stats, recent, generation, source_name = msg
            self._status = status
            self.params = status.params
            self.paused = status.paused
            self.source_label = status.source_label
            self.generation = generation
            self.source = SourceStatus(source_name)
            self.motor_sink = status.outputs[0] if status.outputs else None
            if self.local_error and not status.last_error:
                status = dataclasses.replace(status, last_error=self.local_error)
                self._status = status
            monitor._stats, monitor._recent = stats, recent


def _child_main(conn, host: str, port: int, hello: _Hello, options: dict) -> None:
    """The dashboard process: build the Dashboard, then relay messages until told to stop."""
    send_lock = threading.Lock()
    runtime = RemoteRuntime(conn, hello, send_lock)
    monitor = RemoteMonitor()
    out = io.StringIO()
    try:
        dash = Dashboard(runtime, monitor, host=host, port=port, out=out, **options)
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which raises it
        with send_lock:
            conn.send(("error", f"{exc}", type(exc).__name__))
        return
    with send_lock:
        conn.send(("ready", dash.url, dash.port, out.getvalue()))
    last_stats = time.monotonic()
    try:
        while True:
            if conn.poll(0.5):
                msg = conn.recv()
                if msg[0] == "stop":
                    break
                runtime.apply(msg, monitor)
            now = time.monotonic()
            if now - last_stats >= 0.5:
                last_stats = now
                with send_lock:
                    conn.send(("refresh", dash.refresh_count, dash.mean_refresh_hz(), dash.refresh_hz()))
    except (EOFError, OSError):
        pass  # the loop's process went away
    finally:
        try:
            with send_lock:
                conn.send(("refresh", dash.refresh_count, dash.mean_refresh_hz(), dash.refresh_hz()))
        except (OSError, EOFError, ValueError):
            pass
        dash.close()


class DashboardProcess:
    """Runs the dashboard in a child process; same face as :class:`~app.dashboard.Dashboard` to ``run_live``."""

    def __init__(
        self,
        runtime: RuntimeView,
        monitor: MonitorView,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        out=sys.stdout,
        bridge_rt_priority: int | None = None,
        nice: int = DASHBOARD_NICE,
        **options,
    ) -> None:
        """``bridge_rt_priority``: SCHED_FIFO for the bridge thread (set it just below the loop's, so a
        bridge holding the GIL is never preempted by other programs while the loop waits for it).
        ``nice``: niceness of the dashboard process (default :data:`DASHBOARD_NICE`; 0 keeps the caller's)."""
        self.bridge_rt_priority = bridge_rt_priority
        self.runtime = runtime
        self.monitor = monitor
        self.out = out
        self._refresh = (0, 0.0, 0.0)
        self.ended: str | None = None
        hello = _Hello(runtime.params, runtime.source_label, runtime.source.name, runtime.motor_sink is not None, runtime.generation, runtime.paused,
                       str(runtime.log_dir) if runtime.log_dir is not None else None, str(runtime.record_dir))
        parent_sock, child_sock = socket.socketpair()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "app.dashboard", str(child_sock.fileno()), str(int(nice))], pass_fds=[child_sock.fileno()], env=env
            )
        finally:
            child_sock.close()
        self._conn = Connection(parent_sock.detach())
        self._conn.send((host, port, hello, options))
        if not self._conn.poll(START_TIMEOUT_S):
            self._kill()
            raise RuntimeError(f"the dashboard process did not start within {START_TIMEOUT_S:g} s")
        try:
            msg = self._conn.recv()
        except EOFError:
            self._kill()
            raise RuntimeError("the dashboard process ended while starting (see its output above)") from None
        if msg[0] == "error":
            self._kill()
            raise (ValueError if msg[2] == "ValueError" else RuntimeError)(msg[1])
        _, self.url, self.port, printed = msg
        if printed:
            out.write(printed)
            out.flush()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._bridge, name="polarstar-dashboard-bridge", daemon=True)
        self._thread.start()

    def _bridge(self) -> None:
        try_fifo(self.bridge_rt_priority)  # refused: the loop's own request reports it
        rt, conn = self.runtime, self._conn
        seq, n = 0, 0
        try:
            while not self._stop.is_set():
                new = rt.bus.since(seq)
                if new:
                    seq = new[-1][0].seq
                    conn.send(("frames", new))
                if n % STATUS_EVERY == 0:
                    conn.send(_snapshot(rt, self.monitor))
                while conn.poll():
                    self._handle(conn.recv())
                n += 1
                self._stop.wait(BRIDGE_PERIOD_S)
        except (EOFError, OSError, BrokenPipeError) as exc:
            self.ended = f"the dashboard process ended ({type(exc).__name__}); the loop goes on"
            print(f"polarstar: {self.ended}", file=self.out, flush=True)

    def _handle(self, msg) -> None:
        if msg[0] == "cmd":
            self.runtime.post(msg[1])
        elif msg[0] == "refresh":
            self._refresh = (msg[1], msg[2], msg[3])

    def mean_refresh_hz(self) -> float:
        return self._refresh[1]

    def refresh_hz(self) -> float:
        return self._refresh[2]

    def _kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        try:
            self._conn.send(("stop",))
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and self.proc.poll() is None:
                if self._conn.poll(0.2):
                    self._handle(self._conn.recv())
        except (EOFError, OSError, BrokenPipeError):
            pass
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._kill()
        self._conn.close()


def _lower_priority(nice: int) -> None:
    """Make this process yield to the loop's. Linux niceness is per thread and new threads inherit
    their creator's: so every thread there is now (numpy's BLAS pool starts at import) is lowered,
    before viser starts its own."""
    if nice <= 0:
        return
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, max(os.getpriority(os.PRIO_PROCESS, tid), nice))
        except (AttributeError, OSError):
            pass


def _main(argv: list[str]) -> int:
    # Ctrl-C in a terminal reaches the whole process group: the loop's process owns the end of the
    # run (it sends "stop", or its pipe closes), so the dashboard ignores SIGINT instead of dying
    # mid-message with a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _lower_priority(int(argv[2]) if len(argv) > 2 else DASHBOARD_NICE)
    conn = Connection(int(argv[1]))
    try:
        host, port, hello, options = conn.recv()
    except EOFError:
        return 1
    _child_main(conn, host, port, hello, options)
    conn.close()
    return 0

