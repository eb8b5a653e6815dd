"""The UDP motor sink, received on loopback."""

from __future__ import annotations

import math
import socket
import struct

import pytest

from app.motor_output import (
    DATAGRAM_SIZE,
    FLAG_LIMIT,
    FLAG_OVERRUN,
    FLAG_STALE,
    MotorUdpSink,
    decode_datagram,
    encode_datagram,
    frame_flags,
    parse_destination,
)
from cueing.types import CueFrame


def _frame(m=(0.1, -2.5, 7.0), speed=(1.0, -0.5, 0.25), cab=(0.3, -0.2, 0.1), stale=False, limit=("", "", "")):
    z = (0.0, 0.0, 0.0)
    return CueFrame(
        t_s=1.23, ref_specific_force_mps2=(0.0, 0.0, -9.80665), ref_omega_radps=z, cab_rad=cab, cab_rate_radps=z,
        cab_accel_radps2=z, motors_rad=m, motor_speed_radps=speed, cab_specific_force_mps2=(0.0, 0.0, -9.80665),
        cab_omega_radps=z, kkt_case=(1, 1, 1), limit_active=limit, stale=stale, rejected_samples=0,
    )


@pytest.fixture
def receiver():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    yield sock
    sock.close()


def test_each_tick_arrives_on_loopback_as_one_96_byte_little_endian_datagram(receiver):
    port = receiver.getsockname()[1]
    with MotorUdpSink(port) as sink:
        assert sink.destination == ("127.0.0.1", port)
        for tick in range(3):
            assert sink.send(tick, tick * 10_000_000, _frame(m=(tick * 1.0, 0.5, -0.5)), flags=FLAG_STALE)
        got = [receiver.recvfrom(1024)[0] for _ in range(3)]
    assert [len(d) for d in got] == [DATAGRAM_SIZE] * 3 == [96] * 3
    decoded = [decode_datagram(d) for d in got]
    assert [d.tick for d in decoded] == [0, 1, 2]
    assert [d.t_ns for d in decoded] == [0, 10_000_000, 20_000_000]
    assert decoded[2].motors_rad == (2.0, 0.5, -0.5)
    assert decoded[0].flags == FLAG_STALE
    # the documented layout, read by hand as a rig controller in C would
    magic, version, flags, tick = struct.unpack_from("<4sHHQ", got[1])
    assert (magic, version, tick) == (b"PSMO", 1, 1)
    assert struct.unpack_from("<3d", got[1], 24) == (1.0, 0.5, -0.5)


def test_motor_angles_speeds_and_cab_pose_survive_the_wire_bit_for_bit():
    f = _frame(m=(math.pi * 7, -1e-300, 12345.678901234567), speed=(0.1, 0.2, 0.3), cab=(2.0, -0.5, 0.5))
    d = decode_datagram(encode_datagram(2**40, -5, f, FLAG_OVERRUN))
    assert d.motors_rad == f.motors_rad
    assert d.motor_speed_radps == f.motor_speed_radps
    assert d.cab_rad == f.cab_rad
    assert (d.tick, d.t_ns, d.flags) == (2**40, -5, FLAG_OVERRUN)


def test_flags_report_stale_feed_and_active_limits():
    assert frame_flags(_frame()) == 0
    assert frame_flags(_frame(stale=True, limit=("", "rate", ""))) == FLAG_STALE | FLAG_LIMIT
    assert frame_flags(_frame(), overrun=True) == FLAG_OVERRUN


def test_a_receiver_that_is_not_listening_never_raises_into_the_loop():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nobody listens there now: ICMP port unreachable comes back
    with MotorUdpSink(port) as sink:
        results = [sink.send(k, 0, _frame()) for k in range(5)]
    assert sink.sent + sink.errors == 5
    assert results.count(True) == sink.sent


def test_garbage_datagrams_are_refused_with_a_reason():
    with pytest.raises(ValueError, match="96 bytes"):
        decode_datagram(b"xx")
    with pytest.raises(ValueError, match="magic"):
        decode_datagram(b"NOPE" + bytes(92))


def test_destinations_default_to_loopback_and_bad_ports_are_refused():
    assert parse_destination("9000") == ("127.0.0.1", 9000)
    assert parse_destination(9000) == ("127.0.0.1", 9000)
    assert parse_destination("10.0.0.5:7000") == ("10.0.0.5", 7000)
    with pytest.raises(ValueError, match="1..65535"):
        parse_destination("70000")
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_destination("rig:abc")
