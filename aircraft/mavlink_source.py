"""Live aircraft motion from a PX4 or ArduPilot autopilot over MAVLink (pymavlink).

Two layers:

- :class:`MavlinkDecoder` is pure bookkeeping: it takes pymavlink message objects (from a socket,
  a ``.tlog`` or a test) and returns :class:`cueing.types.MotionSample` s in SI units, body FRD,
  stamped with the autopilot's own clock (``time_usec`` / ``time_boot_ms``, never arrival time).
  It picks the best acceleration source available, converts milli-g and millirad/s once, and
  judges every stream's time stamps with :mod:`aircraft.timestamps` (the one trustworthy-clock
  stage of every reader): duplicates and late messages are dropped, a stamp far off the stream's
  time line (one packet an hour ahead, a second vehicle with the same ids and another clock) is
  refused and counted, a new epoch starts only when the following messages confirm the boot clock
  went back (a reboot). It follows one vehicle: the first autopilot heard (or the system and
  component ids it is given); everything else is counted and ignored. No sockets, threads or clocks: arrival times are passed in.
- :class:`MavlinkSource` is the thin live part: one receiving thread around a link opened by
  :func:`aircraft.mavlink_link.open_link` (never ``mavutil.mavlink_connection``, which executes
  some paths), which sends our GCS HEARTBEAT, waits for the autopilot's, asks for the streams it
  needs (``MAV_CMD_SET_MESSAGE_INTERVAL``, plus ``REQUEST_DATA_STREAM`` for ArduPilot), re-asserts
  them periodically, reopens a TCP or serial link that drops, and hands samples to the 10 ms loop
  through :meth:`MavlinkSource.drain`.

MAVLink 2 is the default: ``MAVLINK20`` is set before pymavlink's ``mavutil`` is imported.
"""

from __future__ import annotations

import logging
import math
import os
import select
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

from aircraft import timestamps as ts
from aircraft.mavlink_link import LinkDropped, LinkError, LinkPolicy, LinkSpec, open_link, parse_link
from aircraft.rates import RateMeter
from cueing.types import MotionSample
from kinematics import G_MPS2

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (must follow MAVLINK20)

DIALECT = "ardupilotmega"  # a superset of common.xml: PX4 and ArduPilot messages alike
mavutil.set_dialect(DIALECT)

log = logging.getLogger(__name__)

#: Unit conversions at the boundary (ArduPilot RAW_IMU / SCALED_IMU*: milli-g, millirad/s).
MILLI_G_TO_MPS2 = G_MPS2 * 1e-3
MILLIRAD_TO_RAD = 1e-3

# MAVLink constants used here (numbers from common.xml, so this module reads without the dialect)
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_DATA_STREAM_RAW_SENSORS = 1
MAV_DATA_STREAM_EXTRA1 = 10
MAV_TYPE_GCS = 6
MAV_COMP_ID_MISSIONPLANNER = 190
MSG_ID = {"HIGHRES_IMU": 105, "ATTITUDE": 30, "RAW_IMU": 27, "SCALED_IMU": 26, "SCALED_IMU2": 116, "SCALED_IMU3": 129}
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}

#: IMU messages in order of preference (best first). ArduPilot's RAW_IMU is its IMU 0 in
#: milli-g / millirad/s; PX4's RAW_IMU is raw ADC counts and is never used.
IMU_PRIORITY: tuple[str, ...] = ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU", "SCALED_IMU2", "SCALED_IMU3")
_HIGHRES_ACCEL_BITS = 0b000111
_HIGHRES_GYRO_BITS = 0b111000

#: Time stamps of one stream going back by more than this start a new epoch (autopilot reboot).
EPOCH_RESET_S = 1.0
#: ... once the new time line has gone on for this long (source time) without returning to the old.
EPOCH_CONFIRM_S = 0.5
#: A live source whose streams had at least this many stamps off their time line within the last
#: RATE_WINDOW_S (arrival time) flags a clock conflict (a second sender with the same ids?).
CLOCK_CONFLICT_COUNT = 5
#: A message type not heard for this long (arrival time) reports no rate: its feed is stale.
STALE_RATE_S = 0.5
#: An IMU source silent (arrival time) for this long lets a lower-priority one take over.
IMU_FALLBACK_S = 1.0
#: ATTITUDE rates are used for an IMU message without gyro only if at most this old (source time).
ATTITUDE_RATES_MAX_AGE_S = 0.1
#: UDP receive buffer asked for (the kernel caps it at net.core.rmem_max).
UDP_RECEIVE_BUFFER_BYTES = 1 << 20
#: Message rates are measured over this window of arrival times.
RATE_WINDOW_S = 5.0
#: Our GCS HEARTBEAT goes out this often, from the start (an autopilot on udpout: waits for it).
GCS_HEARTBEAT_PERIOD_S = 1.0
#: A dropped TCP or serial link is reopened this often until it comes back.
REOPEN_PERIOD_S = 1.0


def autopilot_name(autopilot: int | None) -> str:
    """'px4', 'ardupilot', 'generic' or 'unknown' for a HEARTBEAT ``autopilot`` field."""
    return {MAV_AUTOPILOT_PX4: "px4", MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", MAV_AUTOPILOT_GENERIC: "generic"}.get(
        autopilot, "unknown"
    )


@dataclass(frozen=True, slots=True)
class MessageRate:
    """How often one message type arrived: ``count`` in all, ``rate_hz`` recently (arrival clock),
    ``mean_rate_hz`` over the whole run from the message's own time stamps (None if it has none)."""

    name: str
    count: int
    rate_hz: float
    mean_rate_hz: float | None


@dataclass(frozen=True, slots=True)
class DecoderCounters:
    """What the decoder saw and did, as running counts."""

    messages: int = 0
    samples: int = 0
    rejected_samples: int = 0  # MotionSample refused the values (NaN, absurd magnitude)
    bad_data: int = 0  # BAD_DATA / unparseable bytes
    duplicates: int = 0  # same stream, same time stamp
    reordered: int = 0  # older than the newest of its stream: dropped
    lost_packets: int = 0  # gaps in the MAVLink sequence numbers
    epochs: int = 0  # boot-clock epochs seen (1 after the first message, +1 per reset)
    clock_resets: int = 0  # time jumped back by more than EPOCH_RESET_S, confirmed by what followed
    time_outliers: int = 0  # stamps refused: far ahead of their stream's time line, non-finite, absurd
    unused_imu: int = 0  # IMU messages of a lower-priority source while a better one is live
    other_system: int = 0  # messages from systems other than the autopilot we locked on
    other_component: int = 0  # messages from other components of that system
    no_accel: int = 0  # IMU messages without usable acceleration


@dataclass(frozen=True, slots=True)
class StreamRequest:
    """One thing we asked the autopilot for, how often we (re)asked, and its last COMMAND_ACK."""

    what: str  # e.g. "HIGHRES_IMU (105)" or "REQUEST_DATA_STREAM RAW_SENSORS"
    rate_hz: float
    times_sent: int
    last_result: str | None  # "ACCEPTED", "UNSUPPORTED"... or None (no ack, or none expected)


@dataclass(frozen=True, slots=True)
class MavlinkStats:
    """A snapshot of a live source (or a decoded log): what was asked, what arrives, what was dropped."""

    url: str
    autopilot: str  # 'px4', 'ardupilot', ... or 'none' before a HEARTBEAT
    system_id: int | None
    component_id: int | None
    imu_source: str | None  # the message the samples come from now
    requests: tuple[StreamRequest, ...]
    messages: tuple[MessageRate, ...]
    counters: DecoderCounters
    receive_errors: int = 0
    last_error: str | None = None
    link_state: str = "up"  # "up", "waiting for a TCP client", "down: reopening every 1 s"
    link_drops: int = 0  # times a TCP or serial link dropped
    link_reopens: int = 0  # times it was reopened
    clock_conflicts: int = 0  # stamps off their stream's time line in the last RATE_WINDOW_S

    @property
    def clock_conflict(self) -> bool:
        """True while stamps keep arriving off the time line (another sender with the same ids?)."""
        return self.clock_conflicts >= CLOCK_CONFLICT_COUNT

    def __str__(self) -> str:
        """One line for a status panel: who, from what, at what rate (stale: none), what was dropped."""
        rates = {m.name: m.rate_hz for m in self.messages}
        src = self.imu_source
        rate = ""
        if src in rates:
            rate = f" {rates[src]:.1f} Hz" if rates[src] > 0 else " stale"
        c = self.counters
        line = (
            f"{self.autopilot} {src or 'no IMU yet'}{rate}; {c.samples} samples, {c.rejected_samples} rejected, "
            f"{c.bad_data} bad data, {c.lost_packets} lost, {c.reordered} reordered, {c.clock_resets} clock resets"
        )
        if c.time_outliers:
            line += f", {c.time_outliers} bad time stamps"
        others = c.other_system + c.other_component
        if others:
            line += f"; {others} msgs from other vehicles ignored"
        if self.clock_conflict:
            line += f"; CLOCK CONFLICT: {self.clock_conflicts} stamps off the time line (a second sender with the same ids?)"
        return line

    @property
    def rejected(self) -> int:
        """Samples refused for their values (what the runtime's status shows as rejected)."""
        return self.counters.rejected_samples


class _Rate:
    """Count and rates of one message type: recent arrivals (windowed), mean on its own clock."""

    __slots__ = ("count", "arrivals", "clock", "steps", "span_s", "skipped")

    def __init__(self) -> None:
        self.count = 0
        self.arrivals = RateMeter(None, window=RATE_WINDOW_S)
        self.clock = ts.ClockState()  # the message's own stamps, judged like the samples' ones
        self.steps = 0
        self.span_s = 0.0  # source time covered by steps along a trusted time line
        self.skipped = 0  # outliers since the last accepted stamp (holes in the line)

    def add(self, arrival_s: float | None, t_src_s: float | None) -> None:
        self.count += 1
        if arrival_s is not None:
            self.arrivals.add(arrival_s)
        if t_src_s is not None:
            last = self.clock.last_s
            self.clock, v = ts.step(ts.DEFAULT_CLOCK, self.clock, t_src_s)
            if v.reason == ts.ACCEPT and last is not None:
                self.steps += 1 + self.skipped
                self.span_s += t_src_s - last
            if v.accepted:
                self.skipped = 0
            elif v.reason in ts.OUTLIERS:
                self.skipped += 1

    def snapshot(self, name: str, now_s: float | None) -> MessageRate:
        latest = self.arrivals.latest
        fresh = now_s is None or (latest is not None and now_s - latest <= STALE_RATE_S)
        rate = self.arrivals.rate_hz(now_s) if fresh else 0.0  # a stale feed has no rate
        mean = self.steps / self.span_s if self.steps >= 1 and self.span_s > 0 else None
        return MessageRate(name, self.count, rate, mean)


def _msg_time_s(msg: Any) -> float | None:
    """The message's own time stamp in seconds (time_usec or time_boot_ms), or None."""
    d = msg.__dict__
    if "time_usec" in d:
        return float(d["time_usec"]) * 1e-6
    if "time_boot_ms" in d:
        return float(d["time_boot_ms"]) * 1e-3
    return None


class MavlinkDecoder:
    """pymavlink messages in, :class:`MotionSample` s out; pure bookkeeping (see the module doc).

    ``feed(msg, arrival_s)`` returns the samples that message completes (usually zero or one).
    ``offline=True`` (a log read whole) also keeps the IMU records held on a candidate time line
    that the records after them confirm (returned with the confirming one) and reports through
    :meth:`pop_retracted` samples of a first record that turned out to be the outlier. ``arrival_s``
    is only used to measure rates, to notice a silent IMU source and to bridge a reboot; samples
    are always stamped with the autopilot's clock, shifted by a constant per epoch so that the
    output time keeps increasing across reboots.
    """

    def __init__(
        self,
        *,
        epoch_reset_s: float = EPOCH_RESET_S,
        epoch_confirm_s: float = EPOCH_CONFIRM_S,
        imu_fallback_s: float = IMU_FALLBACK_S,
        system_id: int | None = None,
        component_id: int | None = None,
        offline: bool = False,
    ) -> None:
        if not epoch_reset_s > 0:
            raise ValueError(f"epoch_reset_s must be > 0, got {epoch_reset_s!r}")
        if not epoch_confirm_s >= 0:
            raise ValueError(f"epoch_confirm_s must be >= 0, got {epoch_confirm_s!r}")
        self._epoch_confirm_s = float(epoch_confirm_s)
        if not imu_fallback_s > 0:
            raise ValueError(f"imu_fallback_s must be > 0, got {imu_fallback_s!r}")
        self._epoch_reset_s = float(epoch_reset_s)
        self._imu_fallback_s = float(imu_fallback_s)
        for name, v in (("system_id", system_id), ("component_id", component_id)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 255):
                raise ValueError(f"{name} must be an integer in [1, 255], got {v!r}")
        self.wanted_system_id = system_id
        self.wanted_component_id = component_id
        self._clock = ts.ClockParams(reorder_s=self._epoch_reset_s, confirm_s=self._epoch_confirm_s)
        self._conflict_arrivals: deque[float] = deque()  # arrival times of stamps off their time line
        # offline (a log read whole): IMU records held while their time line is unconfirmed, so
        # that a confirmed one loses nothing, and samples withdrawn when a first record was the outlier
        self._offline = bool(offline)
        self._held: dict[float, list[tuple[str, tuple]]] = {}  # by candidate line
        self._line: list[tuple[float, float]] = []  # (raw, output) times of the current line's first samples
        self._line_before: float | None = None  # the output time before the current line
        self._retracted: list[float] = []
        self._c: dict[str, int] = {f: 0 for f in DecoderCounters.__dataclass_fields__}
        self.system_id: int | None = None
        self.component_id: int | None = None
        self.autopilot: int | None = None
        self._rates: dict[str, _Rate] = {}
        self._last_seq: dict[tuple[int, int], int] = {}
        self._clocks: dict[str, ts.ClockState] = {}  # each stream's time line, current epoch
        self._imu_seen_arrival: dict[str, float | None] = {}
        self.imu_source: str | None = None
        self._offset_s = 0.0  # output time = raw time + offset (per epoch)
        self._last_out_t: float | None = None
        self._last_out_arrival: float | None = None
        self._attitude: tuple[float, float, float] | None = None
        self._attitude_rates: tuple[float, float, float] | None = None
        self._attitude_t: float | None = None  # raw time of the latest ATTITUDE
        self._position: tuple[float, float, float] | None = None  # LOCAL_POSITION_NED, for the view
        self._velocity: tuple[float, float, float] | None = None
        self.last_arrival_s: float | None = None

    # ----------------------------------------------------------------------------------------
    @property
    def counters(self) -> DecoderCounters:
        return DecoderCounters(**self._c)

    def message_rates(self, now_s: float | None = None) -> tuple[MessageRate, ...]:
        return tuple(r.snapshot(name, now_s) for name, r in sorted(self._rates.items()))

    def clock_conflicts(self, now_s: float | None) -> int:
        """Stamps off their stream's time line within the last RATE_WINDOW_S before ``now_s``."""
        if now_s is None:
            return len(self._conflict_arrivals)
        return sum(1 for a in self._conflict_arrivals if a >= now_s - RATE_WINDOW_S)

    @property
    def autopilot_kind(self) -> str:
        return "none" if self.autopilot is None else autopilot_name(self.autopilot)

    # ----------------------------------------------------------------------------------------
    def feed(self, msg: Any, arrival_s: float | None = None) -> list[MotionSample]:
        """Take one pymavlink message; return the samples it completes (possibly none)."""
        try:
            mtype = msg.get_type()
        except Exception:  # not a message at all
            self._c["bad_data"] += 1
            return []
        self._c["messages"] += 1
        if arrival_s is not None:
            self.last_arrival_s = arrival_s
        if mtype in ("BAD_DATA", "UNKNOWN") or mtype.startswith("UNKNOWN_"):
            self._c["bad_data"] += 1
            return []
        try:
            src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        except Exception:
            src = (0, 0)
        self._rates.setdefault(mtype, _Rate()).add(arrival_s, _msg_time_s(msg))
        if mtype == "HEARTBEAT":
            self._heartbeat(msg, src)
        system = self.system_id if self.system_id is not None else self.wanted_system_id
        if system is not None and src[0] != system:
            self._c["other_system"] += 1
            return []
        if self.component_id is not None and src[1] != self.component_id:
            self._c["other_component"] += 1
            return []
        self._sequence(msg, src)
        if mtype == "ATTITUDE":
            self._attitude_msg(msg, arrival_s)
            return []
        if mtype == "LOCAL_POSITION_NED":
            self._position_msg(msg, arrival_s)
            return []
        if mtype in IMU_PRIORITY:
            if mtype == "RAW_IMU" and self.autopilot == MAV_AUTOPILOT_PX4:
                return []  # PX4's RAW_IMU is raw sensor counts
            return self._imu_msg(mtype, msg, arrival_s)
        return []

    # ----------------------------------------------------------------------------------------
    def _heartbeat(self, msg: Any, src: tuple[int, int]) -> None:
        ap = getattr(msg, "autopilot", MAV_AUTOPILOT_INVALID)
        if ap == MAV_AUTOPILOT_INVALID:  # a GCS, a companion, a gimbal...
            return
        if self.wanted_system_id is not None and src[0] != self.wanted_system_id:
            return
        if self.wanted_component_id is not None and src[1] != self.wanted_component_id:
            return
        if self.system_id is None:
            self.system_id, self.component_id = src
        if src[0] == self.system_id and (self.autopilot is None or src[1] == self.component_id):
            self.autopilot = ap
            self.component_id = src[1]

    def _sequence(self, msg: Any, src: tuple[int, int]) -> None:
        try:
            seq = int(msg.get_seq())
        except Exception:
            return
        last = self._last_seq.get(src)
        if last is None:
            self._last_seq[src] = seq
            return
        d = (seq - last) % 256
        if d == 0:
            return  # a repeated packet: the stream check counts it
        if d < 128:
            self._c["lost_packets"] += d - 1
            self._last_seq[src] = seq
        # else: an older packet arriving late; the stream check drops it

    def _stream_time(self, mtype: str, t_raw: float, arrival_s: float | None) -> bool:
        """:meth:`_stream_verdict` for a stream whose messages are kept, not output (attitude...)."""
        return self._stream_verdict(mtype, t_raw, arrival_s).accepted

    def _stream_verdict(self, mtype: str, t_raw: float, arrival_s: float | None) -> ts.Verdict:
        """The stream's clock check (:func:`aircraft.timestamps.step`); False if the message must
        be dropped. May start an epoch.

        A time stamp more than ``epoch_reset_s`` behind the stream's newest is a reboot only once the
        stream has moved on along the new time line by ``epoch_confirm_s`` without coming back to the
        old one; until then those messages are dropped as reordered (real SITL logs hold blocks of
        late, old messages). A stamp far ahead (one packet an hour ahead, a second sender with the
        same ids and a later clock) is refused and counted as a time outlier, never a new epoch,
        unless the stream goes on from there (a genuine gap).
        """
        st, v = ts.step(self._clock, self._clocks.get(mtype, ts.ClockState()), t_raw)
        self._clocks[mtype] = st
        r = v.reason
        if r == ts.DUPLICATE:
            self._c["duplicates"] += 1
        elif r in (ts.REORDERED, ts.PENDING_BACK):
            self._c["reordered"] += 1
            if r == ts.PENDING_BACK:
                self._conflict(arrival_s)
        elif not v.accepted:  # far ahead, non-finite, absurd
            self._c["time_outliers"] += 1
            self._conflict(arrival_s)
        else:
            if self._c["epochs"] == 0:
                self._c["epochs"] = 1
            if r == ts.EPOCH:
                self._new_epoch(t_raw, arrival_s)
                self._clocks[mtype] = st
        return v

    def _conflict(self, arrival_s: float | None) -> None:
        if arrival_s is None:
            return
        self._conflict_arrivals.append(arrival_s)
        while self._conflict_arrivals and self._conflict_arrivals[0] < arrival_s - RATE_WINDOW_S:
            self._conflict_arrivals.popleft()

    def _new_epoch(self, t_raw: float, arrival_s: float | None) -> None:
        """The autopilot's clock went back: output time is shifted to keep increasing across the
        reboot (by the IMU path, from the first sample kept on the new time line)."""
        self._c["clock_resets"] += 1
        self._c["epochs"] += 1
        self._clocks.clear()
        self._attitude = self._attitude_rates = self._attitude_t = None
        self._position = self._velocity = None
        self._shift_epoch(t_raw, arrival_s)

    def _shift_epoch(self, t_raw: float, arrival_s: float | None) -> None:
        """Output time = raw time + offset: the offset that makes ``t_raw`` follow the last output."""
        if self._last_out_t is not None:
            gap = 0.01
            if arrival_s is not None and self._last_out_arrival is not None:
                gap = max(arrival_s - self._last_out_arrival, 1e-3)
            self._offset_s = self._last_out_t + gap - t_raw

    def _attitude_msg(self, msg: Any, arrival_s: float | None) -> None:
        t_raw = _msg_time_s(msg)
        if t_raw is None or not self._stream_time("ATTITUDE", t_raw, arrival_s):
            return
        self._attitude = (float(msg.yaw), float(msg.pitch), float(msg.roll))  # MotionSample's order
        self._attitude_rates = (float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed))
        self._attitude_t = t_raw

    def _position_msg(self, msg: Any, arrival_s: float | None) -> None:
        """LOCAL_POSITION_NED, for the view's trail only (attached to the samples that follow)."""
        t_raw = _msg_time_s(msg)
        if t_raw is None or not self._stream_time("LOCAL_POSITION_NED", t_raw, arrival_s):
            return
        try:
            pos = (float(msg.x), float(msg.y), float(msg.z))
            vel = (float(msg.vx), float(msg.vy), float(msg.vz))
        except (AttributeError, TypeError, ValueError):
            return
        ok = all(math.isfinite(v) for v in pos + vel)
        self._position, self._velocity = (pos, vel) if ok else (None, None)

    def _active_imu(self, mtype: str, arrival_s: float | None) -> bool:
        """Is ``mtype`` the best IMU source now? A better one that is known yields only after it
        has been silent for ``imu_fallback_s`` while this one kept arriving (after a common gap in
        the feed, the better one is simply waited for)."""
        prev = self._imu_seen_arrival.get(mtype)
        self._imu_seen_arrival[mtype] = arrival_s
        rank = IMU_PRIORITY.index(mtype)
        for better in IMU_PRIORITY[:rank]:
            if better not in self._imu_seen_arrival:
                continue
            seen = self._imu_seen_arrival[better]
            if arrival_s is None or seen is None or arrival_s - seen <= self._imu_fallback_s:
                return False
            if prev is None or prev <= seen:  # this one was silent too: a gap, not a dead source
                return False
        self.imu_source = mtype
        return True

    def _imu_msg(self, mtype: str, msg: Any, arrival_s: float | None) -> list[MotionSample]:
        # HIGHRES_IMU / RAW_IMU carry an ``id`` field (IMU number; the class attribute ``id`` is the
        # message id, hence __dict__): use the first IMU only
        if mtype in ("HIGHRES_IMU", "RAW_IMU") and int(msg.__dict__.get("id", 0) or 0) != 0:
            self._c["unused_imu"] += 1
            return []
        if not self._active_imu(mtype, arrival_s):
            self._c["unused_imu"] += 1
            return []
        t_raw = _msg_time_s(msg)
        if t_raw is None:
            return []
        v = self._stream_verdict(mtype, t_raw, arrival_s)
        pending = v.reason in (ts.PENDING_JUMP, ts.PENDING_BACK)
        if not v.accepted and not (pending and self._offline):
            return []
        try:
            if mtype == "HIGHRES_IMU":
                bits = int(getattr(msg, "fields_updated", 0))
                if bits and (bits & _HIGHRES_ACCEL_BITS) != _HIGHRES_ACCEL_BITS:
                    self._c["no_accel"] += not pending
                    return []
                f = (float(msg.xacc), float(msg.yacc), float(msg.zacc))
                w: tuple[float, float, float] | None = (float(msg.xgyro), float(msg.ygyro), float(msg.zgyro))
                if bits and (bits & _HIGHRES_GYRO_BITS) != _HIGHRES_GYRO_BITS:
                    w = None
            else:  # milli-g and millirad/s
                f = (msg.xacc * MILLI_G_TO_MPS2, msg.yacc * MILLI_G_TO_MPS2, msg.zacc * MILLI_G_TO_MPS2)
                w = (msg.xgyro * MILLIRAD_TO_RAD, msg.ygyro * MILLIRAD_TO_RAD, msg.zgyro * MILLIRAD_TO_RAD)
        except (AttributeError, TypeError, ValueError):
            self._c["no_accel"] += not pending
            return []
        if w is None:
            if self._attitude_rates is None or self._attitude_t is None or abs(t_raw - self._attitude_t) > ATTITUDE_RATES_MAX_AGE_S:
                self._c["no_accel"] += not pending
                return []
            w = self._attitude_rates
        rec = (t_raw, f, w, self._attitude, self._position, self._velocity)
        if pending:  # offline: held, in case the records that follow confirm its time line
            if len(self._held) > ts.MAX_CANDIDATES:  # forget evicted candidates
                alive = {c[0] for c in self._clocks[mtype].cands}
                self._held = {k: h for k, h in self._held.items() if k in alive}
            self._held.setdefault(v.line_s, []).append((v.reason, rec))
            return []
        out: list[MotionSample] = []
        if v.reason != ts.ACCEPT:  # a new time line starts here
            held = self._held.get(v.line_s, [])
            adopted = held[-v.adopt:] if (self._offline and v.adopt) else []
            self._held = {}
            if v.reason == ts.REPLACE and self._offline:  # withdraw the young line's outliers
                first_new = adopted[0][1][0] if adopted else t_raw
                bound = ts.jump_bound_s(self._clock, self._clocks[mtype])
                keep_line = []
                for raw, t_out in self._line:
                    if 0 < first_new - raw <= bound:
                        keep_line.append(t_out)
                    else:
                        self._retracted.append(t_out)
                        self._c["time_outliers"] += 1
                        self._c["samples"] -= 1
                self._last_out_t = keep_line[-1] if keep_line else self._line_before
            elif v.reason == ts.REPLACE:
                self._c["time_outliers"] += v.retract
            first_raw = adopted[0][1][0] if adopted else t_raw
            if self._last_out_t is not None and first_raw + self._offset_s <= self._last_out_t:
                self._shift_epoch(first_raw, arrival_s)
            self._line_before = self._last_out_t
            self._line = []
            for reason, held in adopted:
                self._c["time_outliers" if reason == ts.PENDING_JUMP else "reordered"] -= 1
                out += self._emit(held, arrival_s)
        out += self._emit(rec, arrival_s)
        return out

    def _emit(self, rec: tuple, arrival_s: float | None) -> list[MotionSample]:
        t_raw, f, w, attitude, position, velocity = rec
        t_out = t_raw + self._offset_s
        if self._last_out_t is not None and t_out <= self._last_out_t:
            self._c["reordered"] += 1  # a source switch that would go back in time
            return []
        try:
            sample = MotionSample(
                t_s=t_out,
                specific_force_body_mps2=f,
                omega_body_radps=w,
                attitude_rad=attitude,
                position_ned_m=position,
                velocity_ned_mps=velocity,
            )
        except ValueError:
            self._c["rejected_samples"] += 1
            return []
        self._last_out_t = t_out
        self._last_out_arrival = arrival_s
        self._c["samples"] += 1
        if len(self._line) < self._clock.confirm_n:
            self._line.append((t_raw, t_out))
        return [sample]

    def pop_retracted(self) -> list[float]:
        """Offline only: output times of samples already returned that turned out to be time
        outliers (a first record far off the stream that followed); the caller drops them."""
        out, self._retracted = self._retracted, []
        return out


# ============================================================================================
# The live part: one thread around a pymavlink connection.
# ============================================================================================


def _default_clock() -> float:
    return time.monotonic()


class MavlinkSource:
    """Receive an autopilot's MAVLink stream on a thread of its own; drain samples from the loop.

    ``link`` is a connection string parsed by :func:`aircraft.mavlink_link.parse_link` (or a
    :class:`~aircraft.mavlink_link.LinkSpec`): ``udpin:127.0.0.1:14550`` (listen: PX4 SITL and
    ``sim_vehicle.py --out udp:127.0.0.1:14550`` send here), ``udpout:HOST:PORT`` (send to a
    listening autopilot), ``tcp:HOST:PORT`` (ArduPilot SITL's ``tcp:127.0.0.1:5760``),
    ``tcpin:HOST:PORT``, a serial device ``/dev/ttyACM0`` (``baud``). Port 0 on a listening link
    picks a free port (see :attr:`local_address`). A bad string or a link that cannot be opened
    raises :class:`~aircraft.mavlink_link.LinkError` (a ValueError) with one line.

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

    def __enter__(self) -> "MavlinkSource":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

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
        with self._lock:
            self._link_drops += 1
            self._last_error = str(exc)
        log.warning("MAVLink %s: %s; %s", self.url, exc, "waiting for it to connect again" if exc.listening else f"reopening every {self.reopen_s:g} s")
        if exc.listening:  # a tcpin server: the listening socket is still there
            self._last_request_s = None  # ask for the streams again as soon as the client is back
            return
        self._link_up = False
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
    :class:`~aircraft.mavlink_link.LinkPolicy` *before* anything is opened.
    """

    text: str
    rate_hz: float = 50.0

    def link_spec(self) -> LinkSpec:
        return parse_link(self.text)

    def __call__(self) -> MavlinkSource:
        return MavlinkSource(self.link_spec(), rate_hz=self.rate_hz)


def format_stats(stats: MavlinkStats, *, mean_rates: bool = False) -> str:
    """Human-readable lines: what was asked, what arrives at what rate, what was dropped."""
    lines = []
    who = stats.autopilot if stats.system_id is None else f"{stats.autopilot} (system {stats.system_id}, component {stats.component_id})"
    lines.append(f"MAVLink {stats.url}: autopilot {who}; samples from {stats.imu_source or 'nothing yet'}")
    for r in stats.requests:
        ack = f", ack {r.last_result}" if r.last_result and not r.last_result.startswith("n/a") else (", no ack yet" if not r.last_result else "")
        lines.append(f"  asked  {r.what} at {r.rate_hz:g} Hz (sent {r.times_sent}x{ack})")
    for m in stats.messages:
        rate = m.mean_rate_hz if mean_rates else m.rate_hz
        rate_txt = "-" if rate is None else f"{rate:.1f} Hz"
        lines.append(f"  arrive {m.name:<28s} {rate_txt:>9s}  ({m.count} msgs)")
    c = stats.counters
    lines.append(
        "  samples {s}, rejected {r}, bad data {b}, duplicates {d}, reordered {o}, lost packets {l}, "
        "epochs {e} ({cr} clock resets), bad time stamps {to}, unused IMU msgs {u}, other systems {os}, "
        "other components {oc}".format(
            s=c.samples, r=c.rejected_samples, b=c.bad_data, d=c.duplicates, o=c.reordered, l=c.lost_packets,
            e=c.epochs, cr=c.clock_resets, to=c.time_outliers, u=c.unused_imu, os=c.other_system,
            oc=c.other_component,
        )
    )
    if stats.clock_conflict:
        lines.append(
            f"  CLOCK CONFLICT: {stats.clock_conflicts} stamps off the time line in the last {RATE_WINDOW_S:g} s "
            "(a second sender with the same system and component ids?); they are ignored"
        )
    if stats.link_drops or stats.link_state != "up":
        lines.append(f"  link {stats.link_state}; dropped {stats.link_drops}x, reopened {stats.link_reopens}x")
    if stats.receive_errors:
        lines.append(f"  receive errors {stats.receive_errors} (last: {stats.last_error})")
    return "\n".join(lines)


__all__ = [
    "DIALECT",
    "IMU_PRIORITY",
    "MILLI_G_TO_MPS2",
    "MILLIRAD_TO_RAD",
    "DecoderCounters",
    "LinkError",
    "LinkPolicy",
    "LinkSpec",
    "MavlinkFactory",
    "MavlinkDecoder",
    "MavlinkSource",
    "MavlinkStats",
    "MessageRate",
    "StreamRequest",
    "autopilot_name",
    "format_stats",
]
