"""Optional UDP motor output for a real rig: one datagram of motor angles per 10 ms tick, and a
heartbeat while there is no command to send.

Off by default. Destination ``127.0.0.1:PORT`` unless another host is given. The datagram is a
little-endian C struct of 104 bytes (format :data:`DATAGRAM_FORMAT`, version 2, documented in
``docs/dashboard.md``):

=======  ======  =========================================================================
offset   type    field
=======  ======  =========================================================================
0        4s      magic ``b"PSMO"`` (polarstar motor output)
4        u16     version (2)
6        u16     status flags (:data:`FLAG_STALE`, :data:`FLAG_LIMIT`, :data:`FLAG_OVERRUN`,
                 :data:`FLAG_PAUSED`, :data:`FLAG_ENGAGED`, :data:`FLAG_PARKING`,
                 :data:`FLAG_FAULT`, :data:`FLAG_HEARTBEAT`)
8        u64     tick counter (grid index since the run started; gaps = skipped ticks)
16       i64     tick time, ns since the run started (loop clock)
24       3 f64   motor angles m1, m2, m3, rad (continuous, not wrapped)
48       3 f64   motor speeds, rad/s
72       3 f64   commanded cab attitude yaw, pitch, roll, rad (XYZ fixed angles)
96       u32     sequence number: every datagram this sender sent, heartbeats included (wraps)
100      u32     CRC-32 (``zlib.crc32``, the IEEE 802.3 polynomial) of bytes 0..99
=======  ======  =========================================================================

A heartbeat (:data:`FLAG_HEARTBEAT` set) is not a command: it says the sender is alive while it
has no new command (idle before the first frame, paused). It is sent when no datagram went out
for :data:`HEARTBEAT_PERIOD_NS` (10 Hz) and repeats the last command's angles and attitude with
zero speeds (NaN before any command was sent).

Sending never blocks and never raises into the loop: a full socket buffer or an unreachable
receiver is counted (``errors``) and the datagram dropped; the next tick sends a fresh one.
"""

from __future__ import annotations

import math
import socket
import struct
import zlib
from dataclasses import dataclass
from typing import Protocol

from cueing.types import CueFrame

from .bus import SinkStatus, TickInfo

MAGIC = b"PSMO"
VERSION = 2
DATAGRAM_FORMAT = "<4sHHQq3d3d3dII"
DATAGRAM_SIZE = struct.calcsize(DATAGRAM_FORMAT)  # 104
_BODY_FORMAT = DATAGRAM_FORMAT[:-1]  # everything the CRC covers
_BODY_SIZE = struct.calcsize(_BODY_FORMAT)  # 100

FLAG_STALE = 1 << 0  #: the source went quiet; the cab is fading home
FLAG_LIMIT = 1 << 1  #: a platform limit shaped the command on some axis this tick
FLAG_OVERRUN = 1 << 2  #: the loop skipped at least one tick just before this one
FLAG_PAUSED = 1 << 3  #: the run is paused (the command is held)
FLAG_ENGAGED = 1 << 4  #: the sender commands the rig: a controller follows these angles
FLAG_PARKING = 1 << 5  #: the angles are a parking trajectory (the run is ending, the cab goes home)
FLAG_FAULT = 1 << 6  #: the sender detected a fault: a controller brings the rig to a safe stop itself
FLAG_HEARTBEAT = 1 << 7  #: not a command: the sender is alive with nothing new to command
KNOWN_FLAGS = (1 << 8) - 1  #: bits 8..15 are reserved (sent as zero)

HEARTBEAT_PERIOD_NS = 100_000_000  #: 10 Hz: the longest gap between two datagrams of a live sender
#: What docs/dashboard.md advises a controller: no valid datagram for this long = the sender is gone.
RECEIVER_TIMEOUT_NS = 3 * HEARTBEAT_PERIOD_NS

_NAN3 = (math.nan, math.nan, math.nan)
_ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class MotorDatagram:
    """One decoded motor datagram (see the module docstring for the wire layout)."""

    version: int
    flags: int
    tick: int
    t_ns: int
    motors_rad: tuple[float, float, float]
    motor_speed_radps: tuple[float, float, float]
    cab_rad: tuple[float, float, float]
    seq: int = 0

    @property
    def heartbeat(self) -> bool:
        return bool(self.flags & FLAG_HEARTBEAT)


def _pack(tick: int, t_ns: int, flags: int, motors, speeds, cab, seq: int) -> bytes:
    body = struct.pack(_BODY_FORMAT, MAGIC, VERSION, flags & 0xFFFF, tick, t_ns, *motors, *speeds, *cab, seq & 0xFFFFFFFF)
    return body + struct.pack("<I", zlib.crc32(body))


def encode_datagram(tick: int, t_ns: int, frame: CueFrame, flags: int = 0, seq: int = 0) -> bytes:
    """The wire bytes for one tick's frame (a command)."""
    return _pack(tick, t_ns, flags & ~FLAG_HEARTBEAT, frame.motors_rad, frame.motor_speed_radps, frame.cab_rad, seq)


def encode_heartbeat(tick: int, t_ns: int, last: CueFrame | None, flags: int = 0, seq: int = 0) -> bytes:
    """A heartbeat: :data:`FLAG_HEARTBEAT` set, the last command's angles and attitude (NaN when
    there was none) with zero speeds; ``tick``/``t_ns`` are the sender's current ones."""
    motors, cab = (last.motors_rad, last.cab_rad) if last is not None else (_NAN3, _NAN3)
    return _pack(tick, t_ns, flags | FLAG_HEARTBEAT, motors, _ZERO3 if last is not None else _NAN3, cab, seq)


def decode_datagram(data: bytes) -> MotorDatagram:
    """Parse and check a datagram (the reference decoder for a rig controller).

    Raises ValueError naming the problem: not a polarstar datagram (magic), another version, a
    wrong size, or a CRC mismatch (a corrupted datagram: drop it, never act on it).
    """
    data = bytes(data)
    if len(data) < 8 or data[:4] != MAGIC:
        raise ValueError(f"not a polarstar motor datagram (magic {data[:4]!r})")
    (version,) = struct.unpack_from("<H", data, 4)
    if version != VERSION:
        raise ValueError(f"unsupported motor datagram version {version} (this decoder reads version {VERSION})")
    if len(data) != DATAGRAM_SIZE:
        raise ValueError(f"motor datagram version {VERSION} must be {DATAGRAM_SIZE} bytes, got {len(data)}")
    (crc,) = struct.unpack_from("<I", data, _BODY_SIZE)
    if zlib.crc32(data[:_BODY_SIZE]) != crc:
        raise ValueError("motor datagram CRC-32 mismatch (corrupted in transit)")
    _, _, flags, tick, t_ns, *v, seq = struct.unpack(_BODY_FORMAT, data[:_BODY_SIZE])
    return MotorDatagram(version, flags, tick, t_ns, tuple(v[0:3]), tuple(v[3:6]), tuple(v[6:9]), seq)


def frame_flags(
    frame: CueFrame, *, overrun: bool = False, paused: bool = False, engaged: bool = False, parking: bool = False, fault: bool = False
) -> int:
    """Status flags of a frame and of the run around it."""
    flags = 0
    if frame.stale:
        flags |= FLAG_STALE
    if any(frame.limit_active):
        flags |= FLAG_LIMIT
    return flags | run_flags(overrun=overrun, paused=paused, engaged=engaged, parking=parking, fault=fault)


def run_flags(*, overrun: bool = False, paused: bool = False, engaged: bool = False, parking: bool = False, fault: bool = False) -> int:
    """The flags that describe the run rather than a frame (also what a heartbeat carries)."""
    return (
        (FLAG_OVERRUN if overrun else 0)
        | (FLAG_PAUSED if paused else 0)
        | (FLAG_ENGAGED if engaged else 0)
        | (FLAG_PARKING if parking else 0)
        | (FLAG_FAULT if fault else 0)
    )


def parse_destination(text: str | int, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``"PORT"``, ``PORT`` or ``"HOST:PORT"`` -> ``(host, port)``; ValueError names the problem."""
    s = str(text).strip()
    host, sep, port_s = s.rpartition(":")
    if not sep:
        host, port_s = default_host, s
    host = host.strip("[]") or default_host
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"motor UDP destination must be PORT or HOST:PORT, got {text!r}") from None
    if not 1 <= port <= 65535:
        raise ValueError(f"motor UDP port must be in 1..65535, got {port}")
    return host, port


class DeviceOutput(Protocol):
    """What the live runtime needs of a device output (this UDP sink, ``app.yawvr.YawVrSink``).

    ``open()`` before the first tick (may raise a clear error: the run does not start);
    ``send(tick, t_ns, frame, flags)`` once per tick on the loop thread, never blocking, never
    raising, False when it failed (counted in ``errors``; an output with a slower stream rate
    returns True for a tick it skips on purpose); ``sent``/``errors`` counters; ``fault``: None, or
    one line saying why the output stopped for good; ``close()`` at the end (never raises).
    """

    sent: int
    errors: int

    @property
    def fault(self) -> str | None: ...

    def open(self) -> "DeviceOutput": ...

    def send(self, tick: int, t_ns: int, frame: CueFrame, flags: int = 0) -> bool: ...

    def close(self) -> None: ...


class MotorUdpSink:
    """Sends one :func:`encode_datagram` per tick to ``(host, port)`` without ever blocking, and
    heartbeats (:meth:`idle`) while there is nothing to command.

    An output of the live runtime (``app.sinks.Sink``): :meth:`write` each tick, the held frame
    while paused (flagged)."""

    name = "motor UDP"

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.destination = (host, int(port))
        infos = socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)
        if not infos:
            raise ValueError(f"cannot resolve motor UDP host {host!r}")
        family, _, _, _, addr = infos[0]
        self._addr = addr
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.sent = 0
        self.errors = 0
        self.heartbeats = 0
        self._seq = 0
        self._last_frame: CueFrame | None = None
        self._last_sent_ns: int | None = None
        self._last_tick = (0, 0)
        self._released = False
        self._state = "idle"

    @property
    def fault(self) -> str | None:
        return None  # a datagram that cannot go out is counted; the next tick tries again

    def open(self) -> "MotorUdpSink":
        return self  # the socket is made in the constructor; nothing to negotiate

    def _emit(self, data: bytes, t_ns: int) -> bool:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        self._last_sent_ns = t_ns  # a failed send still counts as an attempt: no burst of retries
        try:
            self._sock.sendto(data, self._addr)
        except OSError:  # buffer full, ICMP port unreachable from an earlier datagram, no route
            self.errors += 1
            return False
        self.sent += 1
        return True

    def send(self, tick: int, t_ns: int, frame: CueFrame, flags: int = 0) -> bool:
        """Send one tick's command; False (and ``errors`` counted) when it could not be sent."""
        self._last_frame = frame
        self._last_tick = (tick, t_ns)
        return self._emit(encode_datagram(tick, t_ns, frame, flags, self._seq + 1), t_ns)

    def heartbeat_due(self, t_ns: int) -> bool:
        """True when no datagram went out for :data:`HEARTBEAT_PERIOD_NS` (or none ever, or the
        clock restarted)."""
        if self._last_sent_ns is None:
            return True
        gap_ns = t_ns - self._last_sent_ns
        return gap_ns < 0 or gap_ns >= HEARTBEAT_PERIOD_NS

    def heartbeat(self, tick: int, t_ns: int, flags: int = 0) -> bool:
        """Send a heartbeat now (:func:`encode_heartbeat` of the last command)."""
        ok = self._emit(encode_heartbeat(tick, t_ns, self._last_frame, flags, self._seq + 1), t_ns)
        self.heartbeats += ok
        return ok

    def idle(self, tick: int, t_ns: int, flags: int = 0) -> bool:
        """Call each tick that has no command to send (idle, paused): a heartbeat when one is due.
        True when one went out."""
        return self.heartbeat(tick, t_ns, flags) if self.heartbeat_due(t_ns) else False

    def write(self, info: TickInfo, frame: CueFrame) -> None:
        """One tick of the live runtime: a command flagged :data:`FLAG_ENGAGED` (and
        :data:`FLAG_PARKING` / :data:`FLAG_FAULT` as the run says) while the run commands the rig;
        while paused, no command (the held one is not sent again) but heartbeats (:meth:`idle`)."""
        parking, fault = bool(getattr(info, "parking", False)), bool(getattr(info, "fault", False))
        self._state = "parking" if parking else ("paused" if info.paused else "engaged")
        if info.paused and not parking:
            self._last_frame = self._last_frame or frame
            self.idle(info.grid_index, info.t_ns, frame_flags(frame, overrun=info.overrun, paused=True, engaged=True, fault=fault))
            return
        self.send(info.grid_index, info.t_ns, frame, frame_flags(frame, overrun=info.overrun, engaged=True, parking=parking, fault=fault))

    def release(self) -> bool:
        """The end of a run: one last command, the last frame's angles with :data:`FLAG_ENGAGED`
        clear (the rig is parked, a controller may hold or power down); heartbeats stop after it.
        False when there was no command to follow (nothing sent) or it could not go out."""
        if self._last_frame is None or self._released:
            return False
        self._released = True
        self._state = "released"
        tick, t_ns = self._last_tick
        frame = self._last_frame
        return self._emit(encode_datagram(tick + 1, t_ns + 1, frame, frame_flags(frame), self._seq + 1), t_ns + 1)

    def status(self) -> SinkStatus:
        return SinkStatus(self.name, self.sent, self.errors, f"{self._state} to {self.destination[0]}:{self.destination[1]}")

    @classmethod
    def to(cls, destination: str | int) -> "MotorUdpSink":
        """A sink for ``PORT`` or ``HOST:PORT`` (:func:`parse_destination`; ValueError on a bad one)."""
        host, port = parse_destination(destination)
        return cls(port, host)

    def close(self) -> None:
        """:meth:`release` (the final, not-engaged datagram), then close: no more heartbeats."""
        try:
            self.release()
        finally:
            self._sock.close()

    def __enter__(self) -> "MotorUdpSink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
