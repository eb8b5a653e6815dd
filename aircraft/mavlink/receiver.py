"""Live aircraft motion from a PX4 or ArduPilot autopilot over MAVLink: :class:`MavlinkSource`.

The thin live part around :class:`aircraft.mavlink.decoder.MavlinkDecoder`: one receiving thread
around a link opened by :func:`aircraft.mavlink.connection.open_link` (never
``mavutil.mavlink_connection``, which executes some paths), which sends our GCS HEARTBEAT, waits
for the autopilot's, asks for the streams it needs (``MAV_CMD_SET_MESSAGE_INTERVAL``, plus
``REQUEST_DATA_STREAM`` for ArduPilot), re-asserts them periodically, reopens a TCP or serial link
that drops, and hands samples to the 10 ms loop through :meth:`MavlinkSource.drain`.
:class:`MavlinkFactory` is the picklable factory the dashboard's MAVLink field posts.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

from aircraft.mavlink.decoder import MavlinkDecoder
from aircraft.mavlink.dialect import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_COMP_ID_MISSIONPLANNER,
    MAV_DATA_STREAM_EXTRA1,
    MAV_DATA_STREAM_RAW_SENSORS,
    MAV_RESULT_NAMES,
    MAV_TYPE_GCS,
    MSG_ID,
    mavutil,
)
from aircraft.mavlink.connection import LinkDropped, open_link
from aircraft.mavlink.link import LinkError, LinkSpec, parse_link
from aircraft.mavlink.stats import MavlinkStats, StreamRequest
from cueing.types import MotionSample
from aircraft.closing import Closing

log = logging.getLogger(__name__)

#: UDP receive buffer asked for (the kernel caps it at net.core.rmem_max).
UDP_RECEIVE_BUFFER_BYTES = 1 << 20
#: Our GCS HEARTBEAT goes out this often, from the start (an autopilot on udpout: waits for it).
GCS_HEARTBEAT_PERIOD_S = 1.0
#: A dropped TCP or serial link is reopened this often until it comes back.
REOPEN_PERIOD_S = 1.0


def _default_clock() -> float:
    return time.monotonic()


class MavlinkSource(Closing):
    """Receive an autopilot's MAVLink stream on a thread of its own; drain samples from the loop.

    ``link`` is a connection string parsed by :func:`aircraft.mavlink.link.parse_link` (or a
    :class:`~aircraft.mavlink.link.LinkSpec`): ``udpin:127.0.0.1:14550`` (listen: PX4 SITL and
    ``sim_vehicle.py --out udp:127.0.0.1:14550`` send here), ``udpout:HOST:PORT`` (send to a
    listening autopilot), ``tcp:HOST:PORT`` (ArduPilot SITL's ``tcp:127.0.0.1:5760``),
    ``tcpin:HOST:PORT``, a serial device ``/dev/ttyACM0`` (``baud``). Port 0 on a listening link
    picks a free port (see :attr:`local_address`). A bad string or a link that cannot be opened
    raises :class:`~aircraft.mavlink.link.LinkError` (a ValueError) with one line.

    From the start the source sends its GCS HEARTBEAT once a second (an autopilot on ``udpout:``
    learns where we are from it). Once the autopilot's HEARTBEAT is seen, it asks for HIGHRES_IMU
    and ATTITUDE (and, for ArduPilot, RAW_IMU) at ``rate_hz`` with ``MAV_CMD_SET_MESSAGE_INTERVAL``;
    for ArduPilot also ``REQUEST_DATA_STREAM`` RAW_SENSORS and EXTRA1. It re-asserts every
    ``reassert_s`` (a MAVProxy in between resets stream rates).

    A feed that stops simply stops delivering: the pipeline fades the cab home after its stale
    timeout. One vehicle per run: the first autopilot heard, or the one with ``system_id`` /
    ``component_id``; messages of any other are counted and ignored. A second sender with the same
    ids but another clock cannot take over (its stamps are off the time line): it is counted and
    flagged in :meth:`stats` (:attr:`MavlinkStats.clock_conflict`). A TCP or serial link that drops is reopened every ``reopen_s`` (counted in
    :meth:`stats`, the streams asked for again). Garbage on the link is counted (BAD_DATA) and
    never stops the stream.
    """

    def __init__(
        self,
        link: str | LinkSpec = "udpin:127.0.0.1:14550",
        *,
        baud: int | None = None,
        rate_hz: float = 50.0,
        reassert_s: float = 5.0,
        source_system: int = 255,
        source_component: int = MAV_COMP_ID_MISSIONPLANNER,
        send_heartbeat: bool = True,
        max_queue: int = 10_000,
        reopen_s: float = REOPEN_PERIOD_S,
        clock: Callable[[], float] = _default_clock,
        system_id: int | None = None,
        component_id: int | None = None,
    ) -> None:
        if not (0 < rate_hz <= 1000):
            raise ValueError(f"rate_hz must be in (0, 1000], got {rate_hz!r}")
        if not reassert_s > 0:
            raise ValueError(f"reassert_s must be > 0, got {reassert_s!r}")
        if not reopen_s > 0:
            raise ValueError(f"reopen_s must be > 0, got {reopen_s!r}")
        self.spec = link if isinstance(link, LinkSpec) else parse_link(link, baud=baud)
        self.url = str(self.spec)
        self.rate_hz = float(rate_hz)
        self.reassert_s = float(reassert_s)
        self.reopen_s = float(reopen_s)
        self._ids = {"source_system": source_system, "source_component": source_component}
        self._send_heartbeat = send_heartbeat
        self._clock = clock
        self._decoder = MavlinkDecoder(system_id=system_id, component_id=component_id)
        self._lock = threading.Lock()
        self._queue: deque[MotionSample] = deque(maxlen=max_queue)
        self._stop = threading.Event()
        self._heartbeat_seen = threading.Event()
        self._requests: dict[str, list] = {}  # what -> [rate_hz, times_sent, last_result]
        self._awaiting_ack: deque[str] = deque()  # SET_MESSAGE_INTERVAL requests, in the order sent
        self._last_request_s: float | None = None
        self._resets_seen = 0
        self._last_heartbeat_sent_s: float | None = None
        self.heartbeats_sent = 0
        self._receive_errors = 0
        self._last_error: str | None = None
        self._link_up = True
        self._link_drops = 0
        self._link_reopens = 0
        self._next_reopen_s: float | None = None
        self._conn = self._open()  # LinkError (one line) when it cannot be opened
        self._thread = threading.Thread(target=self._run, name=f"mavlink-{self.url}", daemon=True)
        self._thread.start()

    def _open(self):
        conn = open_link(self.spec, udp_timeout_s=10.0, **self._ids)  # udpin: forget senders silent for 10 s
        log.debug("opened MAVLink %s with pymavlink's %s", self.spec, type(conn).__mro__[1].__name__)
        if self.spec.scheme in ("udpin", "udpout"):  # room for bursts while the thread waits for the CPU
            try:
                conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)
            except OSError:
                pass
        return conn

    # ------------------------------------------------------------------ the loop's side
    def drain(self) -> list[MotionSample]:
        """All samples received since the last call, oldest first (thread-safe)."""
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    @property
    def heartbeat_seen(self) -> bool:
        """True once the autopilot's HEARTBEAT has arrived."""
        return self._heartbeat_seen.is_set()

    def wait_heartbeat(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` for the autopilot's HEARTBEAT; True if it came."""
        return self._heartbeat_seen.wait(timeout_s)

    @property
    def local_address(self) -> tuple[str, int] | None:
        """(host, port) the link's socket is bound to (UDP, TCP), None for serial."""
        conn = self._conn
        sock = getattr(conn, "listen", None) or getattr(conn, "port", None)
        try:
            return sock.getsockname()  # type: ignore[union-attr]
        except Exception:
            return None

    def _link_state(self) -> str:
        if not self._link_up:
            return f"down: reopening every {self.reopen_s:g} s"
        if self.spec.scheme == "tcpin" and getattr(self._conn, "port", None) is None:
            return "waiting for a TCP client"
        return "up"

    def stats(self) -> MavlinkStats:
        """A consistent snapshot of what was asked and what arrives, at what rate."""
        with self._lock:
            d = self._decoder
            return MavlinkStats(
                url=self.url,
                autopilot=d.autopilot_kind,
                system_id=d.system_id,
                component_id=d.component_id,
                imu_source=d.imu_source,
                requests=tuple(StreamRequest(k, v[0], v[1], v[2]) for k, v in self._requests.items()),
                messages=d.message_rates(self._clock()),
                counters=d.counters,
                receive_errors=self._receive_errors,
                last_error=self._last_error,
                link_state=self._link_state(),
                link_drops=self._link_drops,
                link_reopens=self._link_reopens,
                clock_conflicts=d.clock_conflicts(self._clock()),
            )

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread and close the connection (idempotent)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)
        self._close_conn()

    def _close_conn(self) -> None:
        try:
            self._conn.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                if not self._link_up:
                    self._try_reopen()
                    continue
                got = self._receive_some()
                self._periodic()
                if not got:
                    self._wait_readable(0.02)
            except LinkDropped as exc:
                self._dropped(exc)
            except Exception as exc:  # never let one bad datagram or a socket hiccup end the stream
                with self._lock:
                    self._receive_errors += 1
                    self._last_error = f"{type(exc).__name__}: {exc}"
                if self._stop.wait(0.01):
                    break

    def _wait_readable(self, timeout_s: float) -> None:
        """Until the link has bytes, or ``timeout_s`` (returns as soon as a datagram is there)."""
        conn = self._conn
        fd = getattr(conn, "fd", None)
        if fd is None:  # pyserial without a file descriptor
            self._stop.wait(timeout_s)
            return
        try:
            select.select([fd], [], [], timeout_s)
        except (OSError, ValueError):
            self._stop.wait(timeout_s)

    def _dropped(self, exc: LinkDropped) -> None:
        with self._lock:  # the drop counted and the link down together: stats never show one without the other
            self._link_drops += 1
            self._last_error = str(exc)
            if not exc.listening:
                self._link_up = False
        log.warning("MAVLink %s: %s; %s", self.url, exc, "waiting for it to connect again" if exc.listening else f"reopening every {self.reopen_s:g} s")
        if exc.listening:  # a tcpin server: the listening socket is still there
            self._last_request_s = None  # ask for the streams again as soon as the client is back
            return
        self._close_conn()
        self._next_reopen_s = self._clock()

    def _try_reopen(self) -> None:
        now = self._clock()
        if self._next_reopen_s is not None and now < self._next_reopen_s:
            self._stop.wait(min(0.05, self._next_reopen_s - now))
            return
        self._next_reopen_s = now + self.reopen_s
        try:
            conn = self._open()
        except LinkError as exc:
            with self._lock:
                self._last_error = str(exc)
            return
        self._conn = conn
        with self._lock:
            self._link_reopens += 1
            self._link_up = True
        self._last_request_s = None  # the autopilot may have forgotten our requests
        self._last_heartbeat_sent_s = None
        log.info("MAVLink %s: reopened", self.url)

    def _receive_some(self) -> bool:
        got = False
        for _ in range(200):
            try:
                msgs = self._next_messages()
            except LinkDropped:
                raise
            except Exception as exc:
                with self._lock:
                    self._decoder._c["bad_data"] += 1
                    self._last_error = f"{type(exc).__name__}: {exc}"
                got = True
                continue
            if msgs is None:
                break
            got = True
            now = self._clock()
            with self._lock:
                for msg in msgs:
                    self._queue.extend(self._decoder.feed(msg, now))
                    if msg.get_type() == "COMMAND_ACK":
                        self._on_ack(msg)
            if self._decoder.autopilot is not None and not self._heartbeat_seen.is_set():
                self._heartbeat_seen.set()
                self._request_streams(now)
            resets = self._decoder._c["clock_resets"]
            if resets != self._resets_seen:  # the autopilot rebooted: it forgot our stream requests
                self._resets_seen = resets
                self._request_streams(now)
        return got

    def _next_messages(self) -> list | None:
        """The messages of the next datagram (UDP) or of the bytes waiting (streams); None if idle.

        On UDP a MAVLink frame never spans datagrams, so the parser is reset after each one: a
        garbage datagram that looks like the start of a frame cannot swallow the next real one.
        On a stream link frames span reads; the parser keeps its partial frame.
        """
        conn = self._conn
        mav = conn.mav
        if self.spec.is_stream:
            data = conn.read_some()  # LinkDropped when the link went away
            if not data:
                return None
            if conn.first_byte:
                conn.auto_mavlink_version(data)
            msgs = mav.parse_buffer(data) or []
            for m in msgs:
                conn.post_message(m)
            return msgs
        data = conn.read_datagram()
        if not data:
            return None
        if conn.first_byte:
            conn.auto_mavlink_version(data)
        msgs = []
        m = mav.parse_char(data)
        while m is not None:
            msgs.append(m)
            m = mav.parse_char(b"")
        if mav.buf_len() > 0:  # an incomplete frame: garbage
            with self._lock:
                self._decoder._c["bad_data"] += 1
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavutil.mavlink.HEADER_LEN_V1 + 2
        for m in msgs:
            conn.post_message(m)
        return msgs

    def _periodic(self) -> None:
        now = self._clock()
        if self._send_heartbeat and (self._last_heartbeat_sent_s is None or now - self._last_heartbeat_sent_s >= GCS_HEARTBEAT_PERIOD_S):
            self._last_heartbeat_sent_s = now
            self._conn.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.heartbeats_sent += 1
        if self._decoder.autopilot is None:
            return
        if self._last_request_s is None or now - self._last_request_s >= self.reassert_s:
            self._request_streams(now)

    def _wanted(self) -> list[str]:
        names = ["HIGHRES_IMU", "ATTITUDE"]
        if self._decoder.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
            names.append("RAW_IMU")
        return names

    def _request_streams(self, now: float) -> None:
        self._last_request_s = now
        sysid = self._decoder.system_id or 1
        compid = self._decoder.component_id or 1
        interval_us = int(round(1e6 / self.rate_hz))
        mav = self._conn.mav
        with self._lock:
            self._awaiting_ack.clear()  # acks lost since the last round stay as they were
        for name in self._wanted():
            key = f"{name} ({MSG_ID[name]})"
            with self._lock:
                self._awaiting_ack.append(key)
            mav.command_long_send(sysid, compid, MAV_CMD_SET_MESSAGE_INTERVAL, 0, MSG_ID[name], interval_us, 0, 0, 0, 0, 0)
            self._count_request(key, None)
        if self._decoder.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
            rate = max(1, int(round(self.rate_hz)))
            for stream, label in ((MAV_DATA_STREAM_RAW_SENSORS, "RAW_SENSORS"), (MAV_DATA_STREAM_EXTRA1, "EXTRA1")):
                mav.request_data_stream_send(sysid, compid, stream, rate, 1)
                self._count_request(f"REQUEST_DATA_STREAM {label}", "n/a (the protocol has no ack)")

    def _count_request(self, key: str, result: str | None) -> None:
        with self._lock:
            entry = self._requests.setdefault(key, [self.rate_hz, 0, result])
            entry[1] += 1

    def _on_ack(self, msg: Any) -> None:
        """A COMMAND_ACK for SET_MESSAGE_INTERVAL answers the oldest request awaiting one (lock held).

        The ack does not name the message; autopilots answer commands in order, and every round
        of requests starts a fresh queue, so a lost ack cannot shift later answers for long.
        """
        if getattr(msg, "command", None) != MAV_CMD_SET_MESSAGE_INTERVAL or not self._awaiting_ack:
            return
        result = MAV_RESULT_NAMES.get(getattr(msg, "result", -1), str(getattr(msg, "result", "?")))
        key = self._awaiting_ack.popleft()
        if key in self._requests:
            self._requests[key][2] = result


@dataclass(frozen=True, slots=True)
class MavlinkFactory:
    """A picklable source factory for a connection string typed into the dashboard.

    :meth:`link_spec` parses it (LinkError for anything polarstar does not open), so that whoever
    applies the switch (``app.runtime.LiveRuntime``) can check the link against its
    :class:`~aircraft.mavlink.link.LinkPolicy` *before* anything is opened.
    """

    text: str
    rate_hz: float = 50.0

    def link_spec(self) -> LinkSpec:
        return parse_link(self.text)

    def __call__(self) -> MavlinkSource:
        return MavlinkSource(self.link_spec(), rate_hz=self.rate_hz)

