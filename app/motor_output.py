"""Optional UDP motor output for a real rig: one datagram of motor angles per 10 ms tick.

Off by default. Destination ``127.0.0.1:PORT`` unless another host is given. The datagram is a
little-endian C struct of 96 bytes (format :data:`DATAGRAM_FORMAT`, documented in
``docs/dashboard.md``):

=======  ======  =========================================================================
offset   type    field
=======  ======  =========================================================================
0        4s      magic ``b"PSMO"`` (polarstar motor output)
4        u16     version (1)
6        u16     status flags (:data:`FLAG_STALE`, :data:`FLAG_LIMIT`, :data:`FLAG_OVERRUN`,
                 :data:`FLAG_PAUSED`)
8        u64     tick counter (grid index since the run started; gaps = skipped ticks)
16       i64     tick time, ns since the run started (loop clock)
24       3 f64   motor angles m1, m2, m3, rad (continuous, not wrapped)
48       3 f64   motor speeds, rad/s
72       3 f64   commanded cab attitude yaw, pitch, roll, rad (XYZ fixed angles)
=======  ======  =========================================================================

Sending never blocks and never raises into the loop: a full socket buffer or an unreachable
receiver is counted (``errors``) and the datagram dropped; the next tick sends a fresh one.
"""

from __future__ import annotations

import socket
import struct
from dataclasses import dataclass

from cueing.types import CueFrame

from .bus import SinkStatus, TickInfo

MAGIC = b"PSMO"
VERSION = 1
DATAGRAM_FORMAT = "<4sHHQq3d3d3d"
DATAGRAM_SIZE = struct.calcsize(DATAGRAM_FORMAT)  # 96

FLAG_STALE = 1 << 0  #: the source went quiet; the cab is fading home
FLAG_LIMIT = 1 << 1  #: a platform limit shaped the command on some axis this tick
FLAG_OVERRUN = 1 << 2  #: the loop skipped at least one tick just before this one
FLAG_PAUSED = 1 << 3  #: the run is paused (the command is held)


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


def encode_datagram(tick: int, t_ns: int, frame: CueFrame, flags: int = 0) -> bytes:
    """The wire bytes for one tick's frame."""
    return struct.pack(
        DATAGRAM_FORMAT, MAGIC, VERSION, flags & 0xFFFF, tick, t_ns, *frame.motors_rad, *frame.motor_speed_radps, *frame.cab_rad
    )


def decode_datagram(data: bytes) -> MotorDatagram:
    """Parse a datagram; raises ValueError on a wrong size, magic or version."""
    if len(data) != DATAGRAM_SIZE:
        raise ValueError(f"motor datagram must be {DATAGRAM_SIZE} bytes, got {len(data)}")
    magic, version, flags, tick, t_ns, *v = struct.unpack(DATAGRAM_FORMAT, data)
    if magic != MAGIC:
        raise ValueError(f"not a polarstar motor datagram (magic {magic!r})")
    if version != VERSION:
        raise ValueError(f"unsupported motor datagram version {version}")
    return MotorDatagram(version, flags, tick, t_ns, tuple(v[0:3]), tuple(v[3:6]), tuple(v[6:9]))


def frame_flags(frame: CueFrame, *, overrun: bool = False, paused: bool = False) -> int:
    """Status flags of a frame."""
    flags = 0
    if frame.stale:
        flags |= FLAG_STALE
    if any(frame.limit_active):
        flags |= FLAG_LIMIT
    if overrun:
        flags |= FLAG_OVERRUN
    if paused:
        flags |= FLAG_PAUSED
    return flags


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


class MotorUdpSink:
    """Sends one :func:`encode_datagram` per tick to ``(host, port)`` without ever blocking.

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

    def send(self, tick: int, t_ns: int, frame: CueFrame, flags: int = 0) -> bool:
        """Send one tick; False (and ``errors`` counted) when the datagram could not be sent."""
        try:
            self._sock.sendto(encode_datagram(tick, t_ns, frame, flags), self._addr)
        except OSError:  # buffer full, ICMP port unreachable from an earlier datagram, no route
            self.errors += 1
            return False
        self.sent += 1
        return True

    def write(self, info: TickInfo, frame: CueFrame) -> None:
        self.send(info.grid_index, info.t_ns, frame, frame_flags(frame, overrun=info.overrun, paused=info.paused))

    def status(self) -> SinkStatus:
        return SinkStatus(self.name, self.sent, self.errors, f"to {self.destination[0]}:{self.destination[1]}")

    @classmethod
    def to(cls, destination: str | int) -> "MotorUdpSink":
        """A sink for ``PORT`` or ``HOST:PORT`` (:func:`parse_destination`; ValueError on a bad one)."""
        host, port = parse_destination(destination)
        return cls(port, host)

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> "MotorUdpSink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
