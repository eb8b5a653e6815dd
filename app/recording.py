"""Recording a run's frames to a cue CSV: :class:`CsvRecorder`.

A recorder is not a rig output (``app.rig.output.RigOutput``): it keeps what the cueing produced,
commands nothing, and is written last in each tick, after the rig outputs and the views. The
runtime holds at most one at a time; ``--output`` on the command line and the dashboard's Record
button start one. ``write`` is called on the loop thread and never blocks: the rows go to a
writer thread through a bounded queue (a full queue drops the frame and counts it).
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path

from cueing.types import CueFrame

from .bus import SinkStatus, TickInfo
from .cuecsv import FrameCsvWriter
from .priority import try_fifo


class CsvRecorder:
    """Writes frames with ``app.cuecsv.FrameCsvWriter`` on its own thread (bounded queue, drops counted).

    :meth:`write` records the ticks that ran (a paused tick's held frame is not a new row)."""

    name = "CSV"

    def __init__(self, path: str | Path, capacity: int = 60_000, *, exclusive: bool = False, rt_priority: int | None = None) -> None:
        """``rt_priority``: ``SCHED_FIFO`` for the writer thread (:func:`app.priority.try_fifo`; a
        live run at real-time priority passes :data:`app.priority.HELPER_RT_PRIORITY`), so that
        other programs never preempt it while it holds the loop's GIL. None: normal priority."""
        self.path = Path(path)
        self.rt_priority = rt_priority
        self._writer = FrameCsvWriter(self.path, exclusive=exclusive)
        self._q: queue.Queue = queue.Queue(maxsize=capacity)
        self.rows = 0
        self.dropped = 0
        self.error: str | None = None
        self._closed = threading.Event()  # set once the file is complete and closed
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
        try_fifo(self.rt_priority)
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
        finally:
            self._closed.set()

    def join(self, timeout_s: float = 10.0) -> None:
        """Wait until the file is complete and closed (a :meth:`close` running on another thread)."""
        self._closed.wait(timeout_s)

    def status(self) -> SinkStatus:
        return SinkStatus(self.name, self.rows, self.dropped, self.error or "")
