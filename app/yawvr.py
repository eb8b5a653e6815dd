"""Yaw VR device output: the network protocol as pure codec functions, and a thin device sink.

The Yaw VR (and Yaw2) is a consumer 3-DOF rotational simulator: unlimited yaw, pitch and roll,
the same kinematic chain as polarstar's cab attitude (yaw outermost). What is known of its
protocol comes from public client code, not an official specification (docs/yawvr.md):

- discovery: UDP ``YAW_CALLING`` to port 50010 of the device, which answers
  ``YAWDEVICE;<id>;<name>;<tcpPort>;<status>`` (status ``AVAILABLE`` or ``RESERVED``);
- session over TCP to ``tcpPort``: one-byte commands the device echoes, ``CHECK_IN`` (0x30) with
  the client's UDP port (4 bytes, big-endian) and the game's name, answered by 0x31 and
  ``AVAILABLE...`` (or a reason it is reserved); ``START`` 0xA1, ``STOP`` 0xA2, ``EXIT`` 0xA3;
- motion: UDP ``Y[<yaw>]P[<pitch>]R[<roll>]`` in degrees, three decimals, to port 50010.

:class:`YawVrSink` follows the device-output interface of :class:`app.motor_output.MotorUdpSink`
(``open``, ``send(tick, t_ns, frame, flags)`` per tick, ``sent``/``errors``/``fault``, ``close``):
every wait has a timeout, a RESERVED device or a refused check-in is a clear :class:`YawVrError`,
and a TCP link lost mid-run stops the output and sets ``fault`` instead of raising into the loop.

Discovery is sent to one given host. Broadcasting it is possible only when asked for explicitly
(``broadcast=True``, the ``discover`` target).
"""

from __future__ import annotations

import argparse
import math
import socket
import sys
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

from cueing.types import CueFrame

from .errors import UsageError

DEVICE_UDP_PORT = 50010  #: discovery and motion datagrams go to this UDP port of the device
DISCOVERY_REQUEST = b"YAW_CALLING"
DISCOVERY_ANSWER_PREFIX = "YAWDEVICE"
BROADCAST_ADDRESS = "255.255.255.255"

CMD_CHECK_IN = 0x30
ANSWER_CHECK_IN = 0x31
CMD_SET_TILT_LIMITS = 0x40  # known code, payload not known: not sent
CMD_SET_YAW_LIMIT = 0x70  # known code, payload not known: not sent
CMD_START = 0xA1
CMD_STOP = 0xA2
CMD_EXIT = 0xA3
MSG_ERROR = 0xA5  #: sent by the device
COMMAND_NAMES = {CMD_CHECK_IN: "CHECK_IN", CMD_START: "START", CMD_STOP: "STOP", CMD_EXIT: "EXIT"}

MIN_RATE_HZ = 50.0  #: the slowest motion stream this sink accepts
DEFAULT_TIMEOUT_S = 2.0
_QUIET_S = 0.1  #: a refused check-in's reason is complete when the link is quiet this long


class YawVrError(UsageError):
    """The device could not be used (no answer, reserved, refused, link lost): one clear line
    (the command line reports it like bad input, exit status 2)."""


# --------------------------------------------------------------------------------------------
# Codec (pure)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class YawDevice:
    """A device that answered discovery; ``host`` is the answer's sender address."""

    device_id: str
    name: str
    host: str
    tcp_port: int
    status: str

    @property
    def available(self) -> bool:
        return self.status.upper() == "AVAILABLE"

    def describe(self) -> str:
        return f"{self.name} ({self.device_id}) at {self.host}, TCP port {self.tcp_port}, {self.status}"


def discovery_datagram() -> bytes:
    """The discovery request, ASCII ``YAW_CALLING``."""
    return DISCOVERY_REQUEST


def parse_discovery_answer(data: bytes, host: str) -> YawDevice:
    """``YAWDEVICE;<id>;<name>;<tcpPort>;<status>`` from ``host`` -> :class:`YawDevice`.

    Tolerant of surrounding whitespace and NUL padding; ValueError names what is wrong.
    """
    text = bytes(data).decode("utf-8", errors="replace").strip().strip("\x00").strip()
    parts = text.split(";")
    if len(parts) < 5 or parts[0] != DISCOVERY_ANSWER_PREFIX:
        raise ValueError(f"not a Yaw VR discovery answer: {text[:60]!r}")
    device_id, name, port_s, status = parts[1], parts[2], parts[3].strip(), ";".join(parts[4:]).strip()
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"Yaw VR discovery answer has no TCP port: {port_s!r}") from None
    if not 1 <= port <= 65535:
        raise ValueError(f"Yaw VR discovery answer has TCP port {port} outside 1..65535")
    return YawDevice(device_id, name, host, port, status)


def discovery_answer(device_id: str, name: str, tcp_port: int, status: str) -> bytes:
    """The answer a device gives (what a stand-in device sends)."""
    return f"{DISCOVERY_ANSWER_PREFIX};{device_id};{name};{int(tcp_port)};{status}".encode()


def check_in_payload(udp_port: int, game_name: str) -> bytes:
    """``CHECK_IN``: 0x30, the client's UDP port as 4 bytes big-endian, the game's name in UTF-8."""
    if not 0 <= int(udp_port) <= 65535:
        raise ValueError(f"UDP port must be in 0..65535, got {udp_port}")
    return bytes([CMD_CHECK_IN]) + int(udp_port).to_bytes(4, "big") + game_name.encode("utf-8")


def parse_check_in(data: bytes) -> tuple[int, str]:
    """A ``CHECK_IN`` payload -> ``(udp_port, game_name)`` (the device's side of :func:`check_in_payload`)."""
    data = bytes(data)
    if len(data) < 5 or data[0] != CMD_CHECK_IN:
        raise ValueError(f"not a CHECK_IN payload: {data[:16]!r}")
    return int.from_bytes(data[1:5], "big"), data[5:].decode("utf-8", errors="replace")


def parse_check_in_answer(data: bytes) -> tuple[bool, str]:
    """0x31 then ``AVAILABLE...`` or a reason -> ``(available, text)``."""
    data = bytes(data)
    if not data or data[0] != ANSWER_CHECK_IN:
        raise ValueError(f"not a CHECK_IN answer: {data[:16]!r}")
    text = data[1:].decode("utf-8", errors="replace").strip().strip("\x00").strip()
    return text.upper().startswith("AVAILABLE"), text


def command(code: int) -> bytes:
    """A one-byte command (START, STOP, EXIT)."""
    if code not in (CMD_START, CMD_STOP, CMD_EXIT):
        raise ValueError(f"0x{code:02X} is not a payload-free Yaw VR command")
    return bytes([code])


def is_echo(data: bytes, code: int) -> bool:
    """True when ``data`` holds the device's echo of ``code``."""
    return code in bytes(data)


@dataclass(frozen=True, slots=True)
class YawVrConvention:
    """How polarstar's cab attitude maps to the device's angles.

    polarstar: XYZ fixed angles ``R_world_cab = Rz(yaw) Ry(pitch) Rx(roll)``, world NED, cab FRD:
    yaw > 0 turns the nose right (clockwise seen from above), pitch > 0 nose up, roll > 0 right side
    down. The device's angles are taken to mean the same by default (every sign +1); the public
    client code does not state its signs, so flip an axis here if a unit turns the other way.

    ``wrap_tilt``: pitch and roll wrapped into [0, 360) like yaw (what the vendor's SDK sends;
    -5 deg goes out as 355.000); False sends them signed (-5.000), as other client code does.
    """

    yaw_sign: int = 1
    pitch_sign: int = 1
    roll_sign: int = 1
    wrap_tilt: bool = True

    def __post_init__(self) -> None:
        for name in ("yaw_sign", "pitch_sign", "roll_sign"):
            if getattr(self, name) not in (1, -1):
                raise ValueError(f"{name} must be +1 or -1, got {getattr(self, name)!r}")


def wrap_deg(angle_deg: float) -> float:
    """``angle_deg`` rounded to three decimals and wrapped into [0, 360) (never "360.000", never "-0.000")."""
    return round(round(angle_deg, 3) % 360.0, 3) % 360.0 + 0.0


def _signed_deg(angle_deg: float) -> float:
    return round(angle_deg, 3) + 0.0  # + 0.0: no "-0.000"


def device_angles_deg(cab_rad: Sequence[float], convention: YawVrConvention = YawVrConvention()) -> tuple[float, float, float]:
    """Cab attitude (yaw, pitch, roll) rad -> the device's (yaw, pitch, roll) deg, three decimals:
    signs applied, yaw wrapped into [0, 360), pitch and roll too when ``convention.wrap_tilt``."""
    yaw, pitch, roll = (math.degrees(a) * s for a, s in zip(cab_rad, (convention.yaw_sign, convention.pitch_sign, convention.roll_sign)))
    tilt = wrap_deg if convention.wrap_tilt else _signed_deg
    return wrap_deg(yaw), tilt(pitch), tilt(roll)


def motion_datagram(yaw_deg: float, pitch_deg: float, roll_deg: float) -> bytes:
    """``Y[yaw]P[pitch]R[roll]`` with three decimals (angles as given: see :func:`device_angles_deg`)."""
    for a in (yaw_deg, pitch_deg, roll_deg):
        if not math.isfinite(a):
            raise ValueError(f"Yaw VR angles must be finite, got {a}")
    return f"Y[{yaw_deg:.3f}]P[{pitch_deg:.3f}]R[{roll_deg:.3f}]".encode("ascii")


def parse_motion_datagram(data: bytes) -> tuple[float, float, float]:
    """``Y[..]P[..]R[..]`` -> (yaw, pitch, roll) deg; ValueError when it is not one."""
    text = bytes(data).decode("ascii", errors="replace").strip()
    out = []
    rest = text
    for key in "YPR":
        if not rest.startswith(key + "[") or "]" not in rest:
            raise ValueError(f"not a Yaw VR motion datagram: {text[:60]!r}")
        value, rest = rest[2:].split("]", 1)
        try:
            out.append(float(value))
        except ValueError:
            raise ValueError(f"Yaw VR motion datagram has a bad {key} value {value!r}") from None
    if rest:
        raise ValueError(f"Yaw VR motion datagram has trailing data {rest[:20]!r}")
    return out[0], out[1], out[2]


def stream_due(next_ns: int | None, t_ns: int, period_ns: int) -> tuple[bool, int | None]:
    """Rate decimation: is a datagram due at ``t_ns``, and when is the next one?

    ``period_ns`` 0 sends every tick. After a stall longer than a period the schedule restarts
    from ``t_ns`` (no burst of catch-up datagrams).
    """
    if period_ns <= 0:
        return True, None
    if next_ns is None or t_ns - next_ns >= period_ns or t_ns < next_ns - period_ns:
        return True, t_ns + period_ns
    if t_ns >= next_ns:
        return True, next_ns + period_ns
    return False, next_ns


# --------------------------------------------------------------------------------------------
# Discovery and the device sink (thin shells)
# --------------------------------------------------------------------------------------------


def _refuse_broadcast(address: str, broadcast: bool) -> None:
    if not broadcast and address.strip() in (BROADCAST_ADDRESS, "<broadcast>"):
        raise ValueError("broadcast discovery must be asked for explicitly (the 'discover' target)")


def discover_devices(
    address: str | None = None,
    *,
    port: int = DEVICE_UDP_PORT,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    broadcast: bool = False,
    sock: socket.socket | None = None,
) -> list[YawDevice]:
    """Send ``YAW_CALLING`` to ``address:port`` and collect the answers.

    To one host (the default): returns at its first answer, or an empty list after ``timeout_s``.
    With ``broadcast=True`` (and ``address`` None: 255.255.255.255) it waits the whole
    ``timeout_s`` and returns every device that answered. ``sock``: an unconnected UDP socket to
    send from (its port is the one a later check-in names); a new one otherwise.
    """
    if address is None:
        if not broadcast:
            raise ValueError("a Yaw VR host is needed (or broadcast=True to search the local network)")
        address = BROADCAST_ADDRESS
    _refuse_broadcast(address, broadcast)
    own = sock is None
    if own:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("", 0))
    found: list[YawDevice] = []
    try:
        if broadcast:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        try:
            sock.sendto(discovery_datagram(), (address, int(port)))
        except OSError as exc:
            raise YawVrError(f"cannot send Yaw VR discovery to {address}:{port}: {exc}") from None
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            sock.settimeout(remaining)
            try:
                data, (host, _) = sock.recvfrom(2048)[:2]
            except socket.timeout:
                break
            except ConnectionRefusedError:  # ICMP port unreachable: nothing listens there
                if broadcast:
                    continue
                raise YawVrError(f"nothing listens on {address}:{port} (port unreachable): no Yaw VR there") from None
            except OSError as exc:
                raise YawVrError(f"Yaw VR discovery failed: {exc}") from None
            try:
                found.append(parse_discovery_answer(data, host))
            except ValueError:
                continue  # some other datagram on our port: not an answer
            if not broadcast:
                break
    finally:
        if own:
            sock.close()
        else:
            sock.settimeout(None)
    return found


class _Link:
    """The TCP session: a buffer and waits with deadlines."""

    def __init__(self, sock: socket.socket, timeout_s: float, where: str) -> None:
        self.sock = sock
        self.timeout_s = timeout_s
        self.where = where
        self.buf = bytearray()

    def _fill(self, deadline: float, what: str, *, quiet_ok: bool = False) -> bool:
        """Read more bytes; False on the deadline when ``quiet_ok`` (else YawVrError)."""
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            if quiet_ok:
                return False
            raise YawVrError(f"Yaw VR at {self.where} gave no answer to {what} within {self.timeout_s:g} s")
        self.sock.settimeout(remaining)
        try:
            data = self.sock.recv(4096)
        except socket.timeout:
            if quiet_ok:
                return False
            raise YawVrError(f"Yaw VR at {self.where} gave no answer to {what} within {self.timeout_s:g} s") from None
        except OSError as exc:
            raise YawVrError(f"Yaw VR at {self.where}: TCP link lost waiting for {what}: {exc}") from None
        if not data:
            raise YawVrError(f"Yaw VR at {self.where} closed the TCP link waiting for {what}")
        self.buf += data
        return True

    def _check_error(self, what: str) -> None:
        if MSG_ERROR in self.buf:
            raise YawVrError(f"Yaw VR at {self.where} answered {what} with ERROR (0xA5)")

    def send(self, data: bytes, what: str) -> None:
        self.sock.settimeout(self.timeout_s)
        try:
            self.sock.sendall(data)
        except OSError as exc:
            raise YawVrError(f"Yaw VR at {self.where}: cannot send {what}: {exc}") from None

    def expect_echo(self, code: int) -> None:
        what = COMMAND_NAMES.get(code, f"0x{code:02X}")
        deadline = time.monotonic() + self.timeout_s
        while code not in self.buf:
            self._check_error(what)
            self._fill(deadline, what)
        self._check_error(what)
        del self.buf[: self.buf.index(code) + 1]

    def check_in_answer(self) -> tuple[bool, str]:
        deadline = time.monotonic() + self.timeout_s
        while ANSWER_CHECK_IN not in self.buf:
            self._check_error("CHECK_IN")
            self._fill(deadline, "CHECK_IN")
        del self.buf[: self.buf.index(ANSWER_CHECK_IN)]
        while True:  # the text after 0x31 may come in pieces: AVAILABLE, or a reason until quiet
            available, text = parse_check_in_answer(self.buf)
            if available:
                break
            if not self._fill(min(deadline, time.monotonic() + _QUIET_S), "CHECK_IN", quiet_ok=True):
                break
        self.buf.clear()  # the rest of the answer's text: no commands in it
        return available, text

    def poll(self) -> str | None:
        """Non-blocking look at the link mid-run: None while all is well, else what went wrong."""
        if self.sock.gettimeout() != 0.0:
            self.sock.setblocking(False)  # waits (send, _fill) set their own timeouts again
        try:
            data = self.sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as exc:
            return f"Yaw VR at {self.where}: TCP link lost mid-run ({exc})"
        if not data:
            return f"Yaw VR at {self.where} closed the TCP link mid-run"
        if MSG_ERROR in data:
            return f"Yaw VR at {self.where} reported ERROR (0xA5) mid-run"
        return None  # echoes or anything else: nothing to act on

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


class YawVrSink:
    """A Yaw VR as a device output (same interface as :class:`app.motor_output.MotorUdpSink`).

    - ``host``: the device's address (discovery goes there); None with ``broadcast=True`` searches
      the local network and takes the first AVAILABLE device.
    - ``udp_port``: the device's discovery and motion port (50010).
    - ``tcp_port``: skip discovery and check in at this TCP port of ``host``.
    - ``rate_hz``: None streams every tick the loop gives; else at this rate (>= 50 Hz).
    - ``convention``: signs and tilt wrapping (:class:`YawVrConvention`).
    - ``timeout_s``: the bound on every wait (discovery, connect, check-in, each echo).

    :meth:`open` discovers, checks in and STARTs (raising :class:`YawVrError` on any failure);
    :meth:`send` streams a frame's cab attitude; :meth:`park` streams a given trajectory then STOPs;
    :meth:`close` STOPs (if still running), EXITs and closes, never raising (``fault`` says why it
    could not). The frame flags are not used: the device has no notion of them.
    """

    name = "Yaw VR"

    def __init__(
        self,
        host: str | None,
        *,
        udp_port: int = DEVICE_UDP_PORT,
        tcp_port: int | None = None,
        game_name: str = "polarstar",
        rate_hz: float | None = None,
        convention: YawVrConvention = YawVrConvention(),
        timeout_s: float = DEFAULT_TIMEOUT_S,
        broadcast: bool = False,
    ) -> None:
        if host is None and not broadcast:
            raise ValueError("a Yaw VR host is needed (or broadcast discovery, the 'discover' target)")
        if host is not None:
            _refuse_broadcast(host, broadcast)
        if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz >= MIN_RATE_HZ):
            raise ValueError(f"Yaw VR stream rate must be at least {MIN_RATE_HZ:g} Hz, got {rate_hz}")
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.host = host
        self.udp_port = int(udp_port)
        self.tcp_port = tcp_port
        self.game_name = game_name
        self.rate_hz = rate_hz
        self.period_ns = round(1e9 / rate_hz) if rate_hz else 0
        self.convention = convention
        self.timeout_s = float(timeout_s)
        self.broadcast = broadcast
        self.device: YawDevice | None = None
        self.sent = 0
        self.errors = 0
        self._fault: str | None = None
        self._udp: socket.socket | None = None
        self._link: _Link | None = None
        self._motion_addr: tuple[str, int] | None = None
        self._streaming = False
        self._parking = False
        self._stopped = False
        self._next_ns: int | None = None

    # -- setup ---------------------------------------------------------------------------
    @property
    def fault(self) -> str | None:
        """None, or one line saying why the output stopped (link lost, device error)."""
        return self._fault

    @property
    def streaming(self) -> bool:
        return self._streaming

    @property
    def local_udp_port(self) -> int | None:
        return self._udp.getsockname()[1] if self._udp is not None else None

    def open(self) -> "YawVrSink":
        """Discover the device, check in, START. Raises :class:`YawVrError` (all sockets closed)."""
        try:
            self._open()
        except BaseException:
            self._close_sockets()
            raise
        return self

    def _open(self) -> None:
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind(("", 0))
        if self.tcp_port is not None and self.host is not None:
            device = YawDevice("", "", self.host, int(self.tcp_port), "AVAILABLE")
        else:
            where = f"{self.host}:{self.udp_port}" if self.host else f"the local network (broadcast, port {self.udp_port})"
            found = discover_devices(self.host, port=self.udp_port, timeout_s=self.timeout_s, broadcast=self.broadcast, sock=self._udp)
            if not found:
                raise YawVrError(f"no Yaw VR answered discovery at {where} within {self.timeout_s:g} s")
            free = [d for d in found if d.available]
            if not free:
                raise YawVrError(f"Yaw VR {found[0].describe()}: RESERVED by another program, not available")
            device = free[0]
        self.device = device
        where = f"{device.host}:{device.tcp_port}"
        try:
            tcp = socket.create_connection((device.host, device.tcp_port), timeout=self.timeout_s)
        except OSError as exc:
            raise YawVrError(f"cannot connect to Yaw VR at {where}: {exc}") from None
        tcp.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._link = _Link(tcp, self.timeout_s, where)
        self._link.send(check_in_payload(self.local_udp_port, self.game_name), "CHECK_IN")
        available, text = self._link.check_in_answer()
        if not available:
            raise YawVrError(f"Yaw VR at {where} refused the check-in: {text or 'no reason given'}")
        self._link.send(command(CMD_START), "START")
        self._link.expect_echo(CMD_START)
        self._udp.setblocking(False)
        self._motion_addr = (device.host, self.udp_port)
        self._streaming = True
        self._next_ns = None

    # -- the loop ------------------------------------------------------------------------
    def _stop_with_fault(self, text: str) -> None:
        self._fault = text
        self._streaming = False
        if self._link is not None:
            self._link.close()
            self._link = None

    def send_pose(self, cab_rad: Sequence[float]) -> bool:
        """Send one attitude (yaw, pitch, roll, rad) now; False when it could not go out."""
        if not self._streaming:
            self.errors += 1
            return False
        problem = self._link.poll()
        if problem is not None:
            self._stop_with_fault(problem)
            self.errors += 1
            return False
        try:
            data = motion_datagram(*device_angles_deg(cab_rad, self.convention))
        except ValueError:  # a non-finite attitude: never sent
            self.errors += 1
            return False
        try:
            self._udp.sendto(data, self._motion_addr)
        except OSError:  # buffer full, port unreachable: this datagram dropped, the next one tries
            self.errors += 1
            return False
        self.sent += 1
        return True

    def send(self, tick: int, t_ns: int, frame: CueFrame, flags: int = 0) -> bool:
        """One tick (never blocks, never raises): the frame's cab attitude when the stream rate
        makes one due. True when sent or not due; False when it failed or the output stopped."""
        if not self._streaming:
            self.errors += 1
            return False
        due, self._next_ns = stream_due(self._next_ns, t_ns, self.period_ns)
        return self.send_pose(frame.cab_rad) if due else True

    def write(self, info, frame: CueFrame) -> None:
        """One tick of the live runtime (``app.sinks.Sink``): :meth:`send` of the tick's frame
        (the parking phase's frames too: the device follows the cab home, then :meth:`close`
        STOPs it)."""
        self._parking = bool(getattr(info, "parking", False))
        self.send(info.grid_index, info.t_ns, frame)

    def mark_fault(self, why: str) -> None:
        """The runtime saw this output fail (an exception in :meth:`write`): stop streaming."""
        self._fault = self._fault or why
        self._streaming = False

    @property
    def state(self) -> str:
        """One word or line for the dashboard: idle, streaming, parking, stopped, or FAULT: why."""
        if self._fault:
            return f"FAULT: {self._fault}"
        if self._streaming:
            return "parking" if self._parking else "streaming"
        return "stopped" if self._stopped else "idle"

    def status(self):
        """What the output has done (``app.bus.SinkStatus``; ``detail`` is :attr:`state` and the device)."""
        from app.bus import SinkStatus

        where = f" ({self.device.host}:{self.udp_port})" if self.device is not None else ""
        return SinkStatus(self.name, self.sent, self.errors, self.state + where)

    def park(self, poses_rad: Iterable[Sequence[float]], *, period_s: float | None = None, sleep: Callable[[float], None] = time.sleep) -> int:
        """Stream the caller's parking trajectory (attitudes, rad), one pose per ``period_s``
        (default: the stream period, or 10 ms at the loop rate), then STOP. Returns the poses sent.
        Raises :class:`YawVrError` when the output had stopped or STOP is not echoed."""
        period = period_s if period_s is not None else (self.period_ns / 1e9 if self.period_ns else 0.01)
        sent = 0
        for k, pose in enumerate(poses_rad):
            if k:
                sleep(period)
            if not self.send_pose(pose):
                if not self._streaming:
                    raise YawVrError(self._fault or "Yaw VR output is not running")
                continue
            sent += 1
        self.stop()
        return sent

    def stop(self) -> None:
        """STOP the motion (the device holds); raises :class:`YawVrError` without an echo."""
        if self._link is None:
            raise YawVrError(self._fault or "Yaw VR output is not open")
        self._streaming = False
        self._parking = False
        try:
            self._link.send(command(CMD_STOP), "STOP")
            self._link.expect_echo(CMD_STOP)
            self._stopped = True
        except YawVrError as exc:
            self._stop_with_fault(str(exc))
            raise

    def close(self) -> None:
        """STOP if not yet stopped, EXIT, close. Never raises; a failure is left in ``fault``."""
        try:
            if self._link is not None:
                if not self._stopped:
                    self.stop()
                self._link.send(command(CMD_EXIT), "EXIT")
                self._link.expect_echo(CMD_EXIT)
        except YawVrError as exc:
            self._fault = self._fault or str(exc)
        finally:
            self._streaming = False
            self._close_sockets()

    def _close_sockets(self) -> None:
        if self._link is not None:
            self._link.close()
            self._link = None
        if self._udp is not None:
            self._udp.close()
            self._udp = None

    def __enter__(self) -> "YawVrSink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# Entry point (the CLI's --yawvr will call these)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class YawVrTarget:
    """Where to find the device: a host (and its UDP port), or broadcast discovery."""

    host: str | None
    udp_port: int = DEVICE_UDP_PORT

    @property
    def broadcast(self) -> bool:
        return self.host is None


def parse_target(text: str) -> YawVrTarget:
    """``discover`` (broadcast discovery), ``HOST`` or ``HOST:PORT`` -> :class:`YawVrTarget`;
    :class:`~app.errors.UsageError` names the problem."""
    s = str(text).strip()
    if s.lower() == "discover":
        return YawVrTarget(None)
    host, sep, port_s = s.rpartition(":")
    if not sep:
        host, port_s = s, str(DEVICE_UDP_PORT)
    host = host.strip("[]")
    if not host:
        raise UsageError(f"Yaw VR target must be 'discover', HOST or HOST:PORT, got {text!r}")
    if host in (BROADCAST_ADDRESS, "<broadcast>"):
        raise UsageError("to search the local network for a Yaw VR, use the target 'discover'")
    try:
        port = int(port_s)
    except ValueError:
        raise UsageError(f"Yaw VR target must be 'discover', HOST or HOST:PORT, got {text!r}") from None
    if not 1 <= port <= 65535:
        raise UsageError(f"Yaw VR UDP port must be in 1..65535, got {port}")
    return YawVrTarget(host, port)


def parse_convention(text: str) -> YawVrConvention:
    """``+++`` (yaw, pitch, roll signs), optionally ``,signed`` or ``,wrapped`` (the tilt angles'
    form) -> :class:`YawVrConvention`; ValueError names the problem."""
    parts = [p.strip().lower() for p in str(text).split(",")]
    signs, rest = parts[0], parts[1:]
    if len(signs) != 3 or any(c not in "+-" for c in signs) or len(rest) > 1 or (rest and rest[0] not in ("signed", "wrapped")):
        raise ValueError(f"Yaw VR signs must be three of + or - (yaw, pitch, roll), then optionally ',signed' or ',wrapped'; got {text!r}")
    y, p, r = (1 if c == "+" else -1 for c in signs)
    return YawVrConvention(y, p, r, wrap_tilt=not (rest and rest[0] == "signed"))


def open_yawvr(target: str, **options) -> YawVrSink:
    """Parse ``target`` (:func:`parse_target`), build a :class:`YawVrSink` with ``options`` and open
    it: the one call a runtime needs. UsageError for a bad target or option, YawVrError when the
    device cannot be used."""
    t = parse_target(target)
    try:
        sink = YawVrSink(t.host, udp_port=t.udp_port, broadcast=t.broadcast, **options)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return sink.open()


def main(argv: Sequence[str] | None = None, out=sys.stdout) -> int:
    """``python -m app.yawvr TARGET``: list the Yaw VR devices that answer discovery.

    Exit 0 when one answered, 1 when none did (or the device failed), 2 for bad input.
    """
    parser = argparse.ArgumentParser(prog="python -m app.yawvr", description="Find a Yaw VR: discovery to one host, or 'discover' to broadcast it on the local network.")
    parser.add_argument("target", help="'discover', HOST or HOST:PORT (UDP port, default 50010)")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="seconds to wait for answers (default 2)")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        t = parse_target(args.target)
        if not args.timeout > 0:
            raise UsageError(f"--timeout must be > 0, got {args.timeout}")
        found = discover_devices(t.host, port=t.udp_port, timeout_s=args.timeout, broadcast=t.broadcast)
    except UsageError as exc:
        print(f"polarstar yawvr: {exc}", file=sys.stderr)
        return 2
    except YawVrError as exc:
        print(f"polarstar yawvr: {exc}", file=out)
        return 1
    for d in found:
        print(d.describe(), file=out)
    if not found:
        print(f"polarstar yawvr: no Yaw VR answered within {args.timeout:g} s", file=out)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
