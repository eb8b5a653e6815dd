"""The live runtime's outputs behind one small interface: ``write(info, frame)`` each tick, ``close()``.

The runtime writes its outputs (the motor UDP datagrams, any other rig output) first, then
publishes the frame to the :class:`~app.bus.FrameBus`, then the CSV recorder. A new output is one
class with the three methods of :class:`Sink`, handed to ``run_live(..., outputs=[...])``.

- ``app.motor_output.MotorUdpSink``: one datagram of motor angles per tick;
- :class:`CsvRecorder`: every tick that ran, to a cue CSV, on a writer thread.

``write`` is called on the loop thread: it must never block (queue, send non-blocking, count the
failures) and never raise into the loop.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path
from typing import Protocol

from cueing.types import CueFrame

from .bus import SinkStatus, TickInfo
from .cuecsv import FrameCsvWriter


class Sink(Protocol):
    """An output of the live runtime. ``write`` gets every tick's frame (the held one while paused,
    ``info.paused`` set)."""

    name: str

    def write(self, info: TickInfo, frame: CueFrame) -> None: ...

    def status(self) -> SinkStatus: ...

    def close(self) -> None: ...


class CsvRecorder:
    """Writes frames with ``app.cuecsv.FrameCsvWriter`` on its own thread (bounded queue, drops counted).

    A :class:`Sink`: :meth:`write` records the ticks that ran (a paused tick's held frame is not a
    new row)."""

    name = "CSV"

    def __init__(self, path: str | Path, capacity: int = 60_000) -> None:
        self.path = Path(path)
        self._writer = FrameCsvWriter(self.path)
        self._q: queue.Queue = queue.Queue(maxsize=capacity)
        self.rows = 0
        self.dropped = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="polarstar-csv", daemon=True)
        self._thread.start()

    def write(self, info: TickInfo, frame: CueFrame) -> None:
        if info.paused:
            return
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

    def join(self, timeout_s: float = 10.0) -> None:
        """Wait for the writer thread (after :meth:`close`, e.g. one started on another thread)."""
        self._thread.join(timeout=timeout_s)

    def status(self) -> SinkStatus:
        return SinkStatus(self.name, self.rows, self.dropped, self.error or "")
