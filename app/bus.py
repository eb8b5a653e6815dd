"""What travels between the live runtime and its views: commands in, finished frames and status out.

This module is the only thing the dashboard (in this process or its own) knows of the runtime:

- commands (:class:`SetParams`, :class:`UpdateParams`, :class:`SetPaused`, :class:`Reset`,
  :class:`SwitchSource`, :class:`StartRecording`, :class:`StopRecording`): plain values, posted from
  any thread (viser runs GUI callbacks on its own thread pool) into a :class:`Mailbox` and applied
  by the runtime at a tick boundary;
- :class:`TickInfo` and the :class:`FrameBus` carrying finished frames to readers on other threads;
- :class:`RuntimeStatus` (with :class:`SourceStatus`, :class:`SinkStatus`): a snapshot for the status panel;
- :class:`RuntimeView` and :class:`MonitorView`: what a view may read and post. The live runtime
  (``app.runtime.LiveRuntime``) and the dashboard process's stand-in
  (``app.dashboard.process.RemoteRuntime``) both satisfy them.
"""

from __future__ import annotations

import collections
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Generic, Protocol, TypeVar

from cueing.params import CueingParams
from cueing.types import CueFrame

from .loop import LoopStats

#: builds a source (see ``app.sources.as_source``); called on a helper thread, never the loop's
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
class StopRun:
    """End the run (the dashboard's Stop): the cab is parked at home, then the outputs stop."""


@dataclass(frozen=True)
class Reset:
    """Back to run time 0: a fresh source from the current factory (built on a helper thread, like
    :class:`SwitchSource`), the pipeline at home."""


@dataclass(frozen=True)
class SwitchSource:
    """A new source factory; the source is built by the runtime's helper thread, not the loop.

    A factory with a ``link_spec()`` method (a MAVLink link, ``aircraft.mavlink.receiver.MavlinkFactory``)
    is checked against the runtime's ``link_policy`` first: refused, nothing is opened.
    """

    factory: SourceFactory
    label: str = ""


@dataclass(frozen=True)
class StartRecording:
    """Record to ``path``. From the dashboard (``confined``) it is a plain file name, created in the
    runtime's record folder and never over an existing file (:func:`recording_path`)."""

    path: str
    confined: bool = True


def recording_path(record_dir: str | Path, name: str) -> Path:
    """Where a recording named ``name`` goes: a plain file name in ``record_dir`` (``.csv`` added
    when missing). ValueError for a name with a folder part, ``..``, an absolute path or nothing."""
    name = name.strip()
    if not name or "\x00" in name:
        raise ValueError("a recording needs a file name")
    if any(c in name for c in ("/", "\\", os.sep, os.altsep or "/")) or name in (".", "..") or Path(name).is_absolute():
        raise ValueError(f"a recording is a plain file name in the record folder, not a path: {name!r}")
    if not name.lower().endswith(".csv"):
        name += ".csv"
    return Path(record_dir) / name


@dataclass(frozen=True)
class StopRecording:
    pass


# --------------------------------------------------------------------------------------------
# Mailbox: other threads enqueue, the runtime applies at tick boundaries
# --------------------------------------------------------------------------------------------

T = TypeVar("T")


class Mailbox(Generic[T]):
    """A thread-safe, bounded FIFO of updates (the commands above) that the runtime drains at the
    start of a tick, so that a tick always sees one consistent set of parameters.

    ``post`` never blocks: when ``capacity`` updates are already waiting, the oldest one is
    dropped and counted in ``dropped`` (a GUI slider dragged faster than the loop runs only needs
    its latest value). ``drain`` returns everything waiting, oldest first.
    """

    def __init__(self, capacity: int = 256) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be > 0, got {capacity!r}")
        self._q: collections.deque[T] = collections.deque()
        self._capacity = int(capacity)
        self._lock = threading.Lock()
        self.dropped = 0

    def post(self, update: T) -> None:
        with self._lock:
            if len(self._q) >= self._capacity:
                self._q.popleft()
                self.dropped += 1
            self._q.append(update)

    def drain(self) -> list[T]:
        with self._lock:
            out = list(self._q)
            self._q.clear()
        return out


# --------------------------------------------------------------------------------------------
# Frames and status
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
    parking: bool = False  # the run is ending: the cab is brought home (outputs flag it)
    fault: bool = False  # an output faulted: the others are parked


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


@dataclass(frozen=True, slots=True)
class SourceStatus:
    """What a source has done so far: ``rate_hz`` is the recent sample rate (source clock)."""

    name: str
    samples: int = 0
    rejected: int = 0
    rate_hz: float = 0.0
    finished: bool = False
    detail: str = ""


@dataclass(frozen=True, slots=True)
class SinkStatus:
    """What an output has done so far: ticks written (datagrams sent, rows queued) and failures."""

    name: str
    written: int = 0
    errors: int = 0
    detail: str = ""


@dataclass(frozen=True, slots=True)
class RuntimeStatus:
    """A snapshot for the dashboard's status panel.

    ``motor_sent`` / ``motor_errors`` sum the outputs (``outputs``: one status each, motor UDP first)."""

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
    outputs: tuple[SinkStatus, ...] = ()
    sources_refused: int = 0  # source switches the link policy refused
    latency_s: float = 0.0  # the latency budget in use: the cab runs this late behind a live link


# --------------------------------------------------------------------------------------------
# What a view sees
# --------------------------------------------------------------------------------------------


class NamedSource(Protocol):
    name: str


class RuntimeView(Protocol):
    """What the dashboard may read and post. ``status()`` is the consistent snapshot; the attributes
    are the runtime's current values (read for the first draw and for labels)."""

    bus: FrameBus
    params: CueingParams
    source_label: str
    paused: bool
    generation: int  # bumps on reset / source switch
    record_dir: Path | str  # where the dashboard's recordings go (by plain file name)
    log_dir: Path | str | None  # the folder the dashboard may replay logs from (None: no log field)

    @property
    def source(self) -> NamedSource: ...

    @property
    def motor_sink(self) -> object | None: ...  # not None when a motor output is attached

    def post(self, command: Any) -> None: ...

    def status(self) -> RuntimeStatus: ...


class MonitorView(Protocol):
    """The loop monitor's figures: whole-run :class:`~app.loop.LoopStats` and windowed ``recent()``."""

    def stats(self) -> LoopStats: ...

    def recent(self) -> dict[str, float]: ...
