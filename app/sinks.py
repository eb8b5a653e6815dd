"""The live runtime's outputs behind one small interface: ``write(info, frame)`` each tick, ``close()``.

The runtime writes its outputs (the motor UDP datagrams, any other rig output) first, then
publishes the frame to the :class:`~app.bus.FrameBus`, then the CSV recorder.

- ``app.motor_output.MotorUdpSink``: one datagram of motor angles per tick;
- :class:`CsvRecorder`: every tick that ran, to a cue CSV, on a writer thread.

A new rig output is one module with a class that has the three methods of :class:`Sink`: hand a
factory of it to ``run_live(..., outputs=[...])``, and give the live commands a flag for it with
one :class:`OutputOption` row in :data:`OUTPUT_OPTIONS`.

``write`` is called on the loop thread: it must never block (queue, send non-blocking, count the
failures) and never raise into the loop.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

from cueing.types import CueFrame

from .bus import SinkStatus, TickInfo
from .cuecsv import FrameCsvWriter
from .motor_output import MotorUdpSink, parse_destination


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

    def __init__(self, path: str | Path, capacity: int = 60_000, *, exclusive: bool = False) -> None:
        self.path = Path(path)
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


# --------------------------------------------------------------------------------------------
# Outputs the live commands can switch on
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SubOption:
    """A flag that tunes an output (``--yawvr-rate HZ``): ``parse(text)`` (ValueError on a bad
    value) gives the keyword ``keyword`` of the output's ``open``."""

    flag: str
    metavar: str
    help: str
    keyword: str
    parse: Callable[[str], object]

    @property
    def dest(self) -> str:
        return self.flag.lstrip("-").replace("-", "_")


@dataclass(frozen=True)
class OutputOption:
    """A flag of the live commands (fly, connect, replay) that adds an output: ``flag VALUE``.

    ``check(value)`` raises ValueError on a bad value before anything opens; ``open(value, **kw)``
    builds the output when the run starts (``run_live`` closes it at the end), ``kw`` from the
    ``options`` given. ``device``: the output drives a rig, so the run is paced in real time
    (never "as fast as possible")."""

    flag: str
    metavar: str
    help: str
    check: Callable[[str], object]
    open: Callable[..., Sink]
    device: bool = True
    options: tuple[SubOption, ...] = ()

    @property
    def dest(self) -> str:
        """The option's name in the parsed arguments (``--motor-udp`` -> ``motor_udp``)."""
        return self.flag.lstrip("-").replace("-", "_")


def _rate_hz(text: str) -> float:
    try:
        rate = float(text)
    except ValueError:
        raise ValueError(f"--yawvr-rate must be a number of Hz, got {text!r}") from None
    if not (rate >= 50.0 and rate < float("inf")):
        raise ValueError(f"--yawvr-rate must be at least 50 Hz, got {text}")
    return rate


def _yawvr_check(value: str) -> object:
    from .yawvr import parse_target

    return parse_target(value)  # UsageError is a ValueError


def _yawvr_open(value: str, **options) -> Sink:
    from .yawvr import open_yawvr

    return open_yawvr(value, **options)


def _yawvr_convention(text: str):
    from .yawvr import parse_convention

    return parse_convention(text)


OUTPUT_OPTIONS: tuple[OutputOption, ...] = (
    OutputOption(
        "--motor-udp", "[HOST:]PORT",
        "send motor angles each tick as UDP datagrams (docs/dashboard.md); off by default, host 127.0.0.1",
        parse_destination, MotorUdpSink.to,
    ),
    OutputOption(
        "--yawvr", "HOST[:PORT]|discover",
        "drive a Yaw VR (docs/yawvr.md): discovery to HOST (UDP port 50010 unless given), or 'discover' "
        "to broadcast it on the local network (the only way to broadcast)",
        _yawvr_check, _yawvr_open,
        options=(
            SubOption("--yawvr-rate", "HZ", "Yaw VR motion stream rate (>= 50 Hz; default: every 10 ms tick)", "rate_hz", _rate_hz),
            SubOption("--yawvr-signs", "SIGNS",
                      "Yaw VR sign convention: three signs for yaw, pitch, roll (default +++), and 'signed' to send pitch "
                      "and roll as signed degrees instead of wrapped into [0, 360), e.g. '+-+,signed'",
                      "convention", _yawvr_convention),
        ),
    ),
)  # fmt: skip
