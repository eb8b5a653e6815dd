"""MavlinkDecoder: pymavlink messages in, MotionSamples out; no sockets, no clocks."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aircraft.mavlink.decoder import MILLI_G_TO_MPS2, MavlinkDecoder
from aircraft.mavlink.dialect import mavutil

MAV = mavutil.mavlink
from kinematics import G_MPS2 as G0


class Wire:
    """One MAVLink system/component: encodes messages to bytes and decodes them back (with seq)."""

    def __init__(self, system_id: int = 1, component_id: int = 1) -> None:
        self.mav = MAV.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def __call__(self, name: str, *fields, skip_seq: int = 0, **extensions):
        self.mav.seq = (self.mav.seq + skip_seq) % 256
        msg = getattr(self.mav, f"{name.lower()}_encode")(*fields, **extensions)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return self.mav.decode(bytearray(buf))

    def heartbeat(self, autopilot: int = MAV.MAV_AUTOPILOT_PX4):
        return self("HEARTBEAT", MAV.MAV_TYPE_FIXED_WING, autopilot, 0, 0, MAV.MAV_STATE_ACTIVE)

    def highres(self, t_s: float, f=(0.0, 0.0, -G0), w=(0.0, 0.0, 0.0), fields=0x3F, **kw):
        return self("HIGHRES_IMU", int(round(t_s * 1e6)), *f, *w, 0, 0, 0, 1013.0, 0, 0, 20.0, fields, **kw)

    def raw_imu(self, t_s: float, acc_mg=(0, 0, -1000), gyro_mrad=(0, 0, 0), **kw):
        return self("RAW_IMU", int(round(t_s * 1e6)), *acc_mg, *gyro_mrad, 0, 0, 0, **kw)

    def scaled_imu2(self, t_s: float, acc_mg=(0, 0, -1000), gyro_mrad=(0, 0, 0)):
        return self("SCALED_IMU2", int(round(t_s * 1e3)), *acc_mg, *gyro_mrad, 0, 0, 0)

    def attitude(self, t_s: float, rpy=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
        return self("ATTITUDE", int(round(t_s * 1e3)), *rpy, *rates)


def feed_all(decoder: MavlinkDecoder, msgs, arrivals=None):
    out = []
    for i, m in enumerate(msgs):
        out += decoder.feed(m, None if arrivals is None else arrivals[i])
    return out


def test_highres_imu_is_taken_in_si_units_on_the_autopilot_clock():
    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire.heartbeat())
    (s,) = dec.feed(wire.highres(12.5, f=(1.5, -0.5, -9.0), w=(0.1, -0.2, 0.3)), arrival_s=999.0)
    assert s.t_s == pytest.approx(12.5)
    assert s.specific_force_body_mps2 == pytest.approx((1.5, -0.5, -9.0))
    assert s.omega_body_radps == pytest.approx((0.1, -0.2, 0.3))
    assert dec.autopilot_kind == "px4" and dec.imu_source == "HIGHRES_IMU"


def test_ardupilot_raw_imu_milli_g_and_millirad_become_si_once():
    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire.heartbeat(MAV.MAV_AUTOPILOT_ARDUPILOTMEGA))
    (s,) = dec.feed(wire.raw_imu(3.0, acc_mg=(500, -250, -1000), gyro_mrad=(100, -2000, 31)))
    assert s.specific_force_body_mps2 == pytest.approx((0.5 * G0, -0.25 * G0, -G0))
    assert s.omega_body_radps == pytest.approx((0.1, -2.0, 0.031))
    assert MILLI_G_TO_MPS2 == pytest.approx(G0 / 1000)


def test_px4_raw_imu_counts_are_never_used_as_motion():
    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire.heartbeat(MAV.MAV_AUTOPILOT_PX4))
    assert dec.feed(wire.raw_imu(1.0, acc_mg=(2000, 0, 0))) == []


def test_highres_imu_wins_over_raw_imu_while_both_arrive_and_raw_takes_over_when_it_stops():
    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire.heartbeat(MAV.MAV_AUTOPILOT_ARDUPILOTMEGA), 0.0)
    out = []
    for k in range(10):  # both at 10 Hz for 1 s
        t = 0.1 * k
        out += dec.feed(wire.highres(t, f=(1.0, 0.0, -G0)), t)
        out += dec.feed(wire.raw_imu(t + 0.05, acc_mg=(0, 0, -1000)), t + 0.05)
    assert len(out) == 10 and all(s.specific_force_body_mps2[0] == 1.0 for s in out)
    assert dec.counters.unused_imu == 10
    later = []
    for k in range(30):  # HIGHRES_IMU has stopped: RAW_IMU takes over after the fallback delay
        t = 1.0 + 0.1 * k
        later += dec.feed(wire.raw_imu(t, acc_mg=(0, 0, -1000)), t)
    assert later and dec.imu_source == "RAW_IMU"
    assert all(s.t_s > out[-1].t_s for s in later)


def test_a_repeated_packet_is_dropped_and_counted_as_a_duplicate():
    wire, dec = Wire(), MavlinkDecoder()
    m = wire.highres(1.0)
    assert len(dec.feed(m)) == 1
    assert dec.feed(m) == []
    assert dec.counters.duplicates == 1 and dec.counters.samples == 1


def test_a_late_older_message_is_dropped_so_sample_time_only_moves_forward():
    wire, dec = Wire(), MavlinkDecoder()
    a, b, c = wire.highres(1.00), wire.highres(1.02), wire.highres(1.04)
    out = feed_all(dec, [a, c, b])
    assert [s.t_s for s in out] == pytest.approx([1.00, 1.04])
    assert dec.counters.reordered == 1


def test_gaps_in_sequence_numbers_count_lost_packets():
    wire, dec = Wire(), MavlinkDecoder()
    feed_all(dec, [wire.highres(1.0), wire.highres(1.1, skip_seq=3), wire.highres(1.2)])
    assert dec.counters.lost_packets == 3


def test_a_reboot_starts_a_new_epoch_and_output_time_keeps_increasing():
    wire, dec = Wire(), MavlinkDecoder()
    times = [100.0 + 0.02 * k for k in range(50)] + [0.5 + 0.02 * k for k in range(60)]
    arrivals = [0.02 * k for k in range(len(times))]
    out = feed_all(dec, [wire.highres(t) for t in times], arrivals)
    ts = [s.t_s for s in out]
    assert all(b > a for a, b in zip(ts, ts[1:]))
    assert dec.counters.clock_resets == 1 and dec.counters.epochs == 2
    # the new epoch is confirmed after EPOCH_CONFIRM_S of new time line (0.5 s = 25 messages here)
    assert 60 - 30 <= len(out) - 50 <= 60
    # the bridge across the reboot is about the arrival gap, not the boot-clock jump
    jump = [b - a for a, b in zip(ts, ts[1:])]
    assert max(jump) < 1.0


def test_a_lone_block_of_stale_messages_far_in_the_past_is_not_a_reboot():
    # Seen in the shared ArduPilot SITL tlog: 611.94 s, then 610.54 s, 610.78 s (late), then 612.04 s.
    wire, dec = Wire(), MavlinkDecoder()
    times = [611.5, 611.74, 611.94, 610.54, 610.78, 612.04, 612.24]
    out = feed_all(dec, [wire.highres(t) for t in times])
    assert [s.t_s for s in out] == pytest.approx([611.5, 611.74, 611.94, 612.04, 612.24])
    assert dec.counters.clock_resets == 0 and dec.counters.reordered == 2


def test_bad_data_is_counted_and_gives_no_sample():
    dec = MavlinkDecoder()
    bad = MAV.MAVLink_bad_data(bytearray(b"\xfd\x01garbage"), "junk")
    assert dec.feed(bad) == []
    assert dec.feed(object()) == []  # not even a message
    assert dec.counters.bad_data == 2


def test_absurd_values_are_rejected_and_counted_not_raised():
    wire, dec = Wire(), MavlinkDecoder()
    assert dec.feed(wire.highres(1.0, f=(float("nan"), 0.0, -G0))) == []
    assert dec.feed(wire.highres(1.1, f=(1e6, 0.0, -G0))) == []
    assert dec.counters.rejected_samples == 2
    assert len(dec.feed(wire.highres(1.2))) == 1


def test_a_ground_station_heartbeat_does_not_lock_and_other_systems_are_ignored():
    gcs, ap, other = Wire(255, 190), Wire(1, 1), Wire(2, 1)
    dec = MavlinkDecoder()
    dec.feed(gcs.heartbeat(MAV.MAV_AUTOPILOT_INVALID))
    assert dec.system_id is None
    dec.feed(ap.heartbeat(MAV.MAV_AUTOPILOT_PX4))
    assert dec.system_id == 1
    assert dec.feed(other.highres(1.0, f=(5.0, 0.0, -G0))) == []
    assert dec.counters.other_system == 1
    (s,) = dec.feed(ap.highres(1.0))
    assert s.specific_force_body_mps2[0] == 0.0


def test_highres_imu_without_gyro_takes_body_rates_from_attitude():
    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire.attitude(2.0, rpy=(0.1, 0.2, 0.3), rates=(0.4, -0.5, 0.6)))
    (s,) = dec.feed(wire.highres(2.01, w=(9.0, 9.0, 9.0), fields=0b000111))
    assert s.omega_body_radps == pytest.approx((0.4, -0.5, 0.6), abs=1e-6)
    assert s.attitude_rad == pytest.approx((0.3, 0.2, 0.1), abs=1e-6)  # ATTITUDE's roll, pitch, yaw as yaw, pitch, roll


def test_message_rates_are_measured_on_arrival_and_on_the_message_clock():
    wire, dec = Wire(), MavlinkDecoder()
    for k in range(41):  # 4 Hz on the autopilot clock, bursty arrival
        dec.feed(wire.scaled_imu2(10.0 + 0.25 * k), 100.0 + 0.25 * k + (0.2 if k % 2 else 0.0))
    (r,) = dec.message_rates(now_s=110.2)
    assert r.name == "SCALED_IMU2" and r.count == 41
    assert r.mean_rate_hz == pytest.approx(4.0, rel=1e-6)
    assert r.rate_hz == pytest.approx(4.0, rel=0.1)


def test_decoder_parameters_are_validated():
    with pytest.raises(ValueError, match="epoch_reset_s"):
        MavlinkDecoder(epoch_reset_s=0.0)
    with pytest.raises(ValueError, match="imu_fallback_s"):
        MavlinkDecoder(imu_fallback_s=-1.0)
    assert math.isfinite(MILLI_G_TO_MPS2)


def test_local_position_rides_along_with_the_samples_for_the_view():
    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire("LOCAL_POSITION_NED", 1000, 10.0, -5.0, -30.0, 20.0, 0.5, -1.0))
    (s,) = dec.feed(wire.highres(1.01))
    assert s.position_ned_m == pytest.approx((10.0, -5.0, -30.0))
    assert s.velocity_ned_mps == pytest.approx((20.0, 0.5, -1.0))


def test_only_the_first_imu_of_several_is_used():
    wire, dec = Wire(), MavlinkDecoder()
    assert len(dec.feed(wire.highres(1.0, f=(1.0, 0.0, -G0)))) == 1
    assert dec.feed(wire.highres(1.005, f=(7.0, 0.0, -G0), id=1)) == []  # IMU 2
    assert dec.counters.unused_imu == 1


def test_after_a_gap_in_the_whole_feed_the_better_imu_is_waited_for_not_replaced():
    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire.heartbeat(MAV.MAV_AUTOPILOT_ARDUPILOTMEGA), 0.0)
    out = dec.feed(wire.raw_imu(0.0, acc_mg=(0, 0, -1000)), 0.0)
    for t in (0.25, 0.5, 3.5, 3.75):  # a 3 s gap in the telemetry after 0.5 s
        out += dec.feed(wire.scaled_imu2(t, acc_mg=(100, 0, -1000)), t)  # IMU 2 comes first in each burst
        out += dec.feed(wire.raw_imu(t, acc_mg=(0, 0, -1000)), t + 0.001)
    assert [s.specific_force_body_mps2[0] for s in out] == [0.0] * 5  # all from RAW_IMU (IMU 1)


def test_scaled_imu2_alone_is_used_in_milli_g():
    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire.heartbeat(MAV.MAV_AUTOPILOT_ARDUPILOTMEGA))
    (s,) = dec.feed(wire.scaled_imu2(2.0, acc_mg=(-200, 300, -1000), gyro_mrad=(5, 6, 7)))
    assert s.specific_force_body_mps2 == pytest.approx((-0.2 * G0, 0.3 * G0, -G0))
    assert s.omega_body_radps == pytest.approx((0.005, 0.006, 0.007))
    assert dec.imu_source == "SCALED_IMU2"


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(min_value=1, max_value=60),
    swaps=st.lists(st.integers(min_value=0, max_value=59), max_size=20),
    dups=st.lists(st.integers(min_value=0, max_value=59), max_size=10),
    drops=st.lists(st.integers(min_value=0, max_value=59), max_size=10),
)
def test_any_mix_of_reordering_duplicates_and_losses_gives_increasing_times_and_true_values(n, swaps, dups, drops):
    wire, dec = Wire(), MavlinkDecoder()
    sent = [wire.highres(10.0 + 0.02 * k, f=(0.01 * k, 0.0, -G0)) for k in range(n)]  # fx tags the message
    stream = [m for k, m in enumerate(sent) if k not in set(drops)]
    for i in swaps:  # neighbours swapped: late packets
        if i + 1 < len(stream):
            stream[i], stream[i + 1] = stream[i + 1], stream[i]
    for i in dups:
        if i < len(stream):
            stream.insert(i, stream[i])
    out = feed_all(dec, stream)
    ts = [s.t_s for s in out]
    assert all(b > a for a, b in zip(ts, ts[1:]))
    for s in out:  # every sample is one that was sent, with its own values
        k = round((s.t_s - 10.0) / 0.02)
        assert s.specific_force_body_mps2[0] == pytest.approx(0.01 * k, abs=1e-6)
    c = dec.counters
    assert c.samples + c.duplicates + c.reordered == len(stream)


# ---------------------------------------------------------------------------------------------
# Time integrity (aircraft.timestamps in the decoder) and one vehicle per run
# ---------------------------------------------------------------------------------------------
def test_one_packet_an_hour_ahead_is_refused_and_the_real_data_after_it_is_kept():
    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire.heartbeat(), 0.0)
    times = [10.0 + 0.02 * k for k in range(100)]
    msgs = [wire.highres(t + (3600.0 if k == 40 else 0.0)) for k, t in enumerate(times)]
    out = feed_all(dec, msgs, [0.02 * k for k in range(100)])
    assert [s.t_s for s in out] == pytest.approx([t for k, t in enumerate(times) if k != 40])
    c = dec.counters
    assert c.time_outliers == 1 and c.clock_resets == 0 and c.reordered == 0


def test_an_absurd_time_stamp_is_refused_without_overflow():
    wire, dec = Wire(), MavlinkDecoder()
    msgs = [wire.highres(1.0), wire("HIGHRES_IMU", 2**64 - 1, 0.0, 0.0, -G0, 0, 0, 0, 0, 0, 0, 1013.0, 0, 0, 20.0, 0x3F), wire.highres(1.02)]
    out = feed_all(dec, msgs)
    assert [s.t_s for s in out] == pytest.approx([1.0, 1.02])
    assert dec.counters.time_outliers == 1


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(["HIGHRES_IMU", "RAW_IMU"]),
    offline=st.booleans(),
    spikes=st.lists(st.tuples(st.integers(0, 199), st.integers(30 * 10**6, 2**63)), min_size=1, max_size=5),
)
def test_generated_far_future_stamps_are_the_only_losses_and_never_a_clock_reset(kind, offline, spikes):
    wire, dec = Wire(), MavlinkDecoder(offline=offline)
    dec.feed(wire.heartbeat(MAV.MAV_AUTOPILOT_ARDUPILOTMEGA), 0.0)
    hit: dict[int, int] = {}
    for i, d in spikes:
        # live, a first record cannot be taken back once delivered (see the offline test below); two
        # spiked stamps that agree with each other (within 1 s) are not isolated outliers but a second
        # time line, which the decoder may count as a duplicate instead; two about 1 s apart sit on
        # the epoch rule's edge (EPOCH_RESET_S), where one may count as reordered: keep the spikes
        # independent, at least 2 s apart
        far = lambda k, dk: 20_000 * k + dk  # noqa: E731
        if all(abs(i - j) >= 2 and abs(far(i, d) - far(j, dj)) > 2_000_000 for j, dj in hit.items()) and (offline or i > 0):
            hit[i] = d
    msgs = []
    for k in range(200):
        t_us = 5_000_000 + 20_000 * k + hit.get(k, 0)
        t_us = min(t_us, 2**64 - 1)
        if kind == "HIGHRES_IMU":
            msgs.append(wire("HIGHRES_IMU", t_us, 0.0, 0.0, -G0, 0, 0, 0, 0, 0, 0, 1013.0, 0, 0, 20.0, 0x3F))
        else:
            msgs.append(wire("RAW_IMU", t_us, 0, 0, -1000, 0, 0, 0, 0, 0, 0))
    out = []
    for k, m in enumerate(msgs):
        out += dec.feed(m, 0.02 * k)
        gone = set(dec.pop_retracted())
        out = [s for s in out if s.t_s not in gone]
    want = [5.0 + 0.02 * k for k in range(200) if k not in hit]
    assert [s.t_s for s in out] == pytest.approx(want)
    assert dec.counters.time_outliers == len(hit) and dec.counters.clock_resets == 0
    (rate,) = [r for r in dec.message_rates() if r.name == kind]
    assert rate.mean_rate_hz == pytest.approx(50.0, rel=0.01)  # the spikes do not stretch the span


def test_offline_a_first_record_far_ahead_is_withdrawn_and_the_stream_after_it_kept_whole():
    wire = Wire()
    for offline in (True, False):
        dec = MavlinkDecoder(offline=offline)
        dec.feed(wire.heartbeat(), 0.0)
        times = [3600.0] + [0.02 * k for k in range(1, 100)]
        out = []
        for k, t in enumerate(times):
            out += dec.feed(wire.highres(t), 0.02 * k)
            gone = set(dec.pop_retracted())
            out = [s for s in out if s.t_s not in gone]
        ts_out = [s.t_s for s in out]
        assert all(b > a for a, b in zip(ts_out, ts_out[1:]))
        if offline:
            assert ts_out == pytest.approx(times[1:])
        else:  # live: the first record was delivered; the stream goes on after it, 4 records held back lost
            assert len(ts_out) == 1 + 99 - 4 and ts_out[0] == pytest.approx(3600.0)
        assert dec.counters.clock_resets == 0


def test_a_second_sender_with_the_same_ids_and_a_later_clock_never_takes_over_and_is_flagged():
    ours, theirs, dec = Wire(1, 1), Wire(1, 1), MavlinkDecoder()
    dec.feed(ours.heartbeat(), 0.0)
    out = []
    for k in range(100):
        out += dec.feed(ours.highres(10.0 + 0.02 * k, f=(1.0, 0.0, -G0)), 0.02 * k)
        out += dec.feed(theirs.highres(500.0 + 0.02 * k, f=(-3.0, 0.0, -G0)), 0.02 * k + 0.001)
    assert len(out) == 100 and all(s.specific_force_body_mps2[0] == 1.0 for s in out)
    assert out[-1].t_s == pytest.approx(10.0 + 0.02 * 99)
    assert dec.counters.time_outliers == 100 and dec.counters.clock_resets == 0
    assert dec.clock_conflicts(now_s=2.0) >= 100


def test_the_decoder_follows_the_system_and_component_it_is_told_and_counts_the_others():
    one, two, gimbal = Wire(1, 1), Wire(2, 1), Wire(2, 154)
    dec = MavlinkDecoder(system_id=2)
    dec.feed(one.heartbeat(), 0.0)  # heard first, but not the one asked for
    dec.feed(two.heartbeat(MAV.MAV_AUTOPILOT_ARDUPILOTMEGA), 0.01)
    out = feed_all(dec, [one.highres(1.0, f=(5.0, 0, -G0)), two.highres(1.0, f=(1.0, 0, -G0)), gimbal.highres(1.01, f=(7.0, 0, -G0))])
    assert [s.specific_force_body_mps2[0] for s in out] == [1.0]
    assert (dec.system_id, dec.component_id) == (2, 1) and dec.autopilot_kind == "ardupilot"
    c = dec.counters
    assert c.other_system == 2 and c.other_component == 1  # one's HEARTBEAT and IMU; the gimbal's IMU
    with pytest.raises(ValueError, match="system_id"):
        MavlinkDecoder(system_id=0)
    with pytest.raises(ValueError, match="component_id"):
        MavlinkDecoder(component_id=2.5)


def test_a_silent_feed_reports_no_rate_and_the_status_line_says_stale():
    from aircraft.mavlink.stats import STALE_RATE_S, MavlinkStats

    wire, dec = Wire(), MavlinkDecoder()
    dec.feed(wire.heartbeat(), 0.0)
    for k in range(50):
        dec.feed(wire.highres(1.0 + 0.02 * k), 0.02 * k)

    def status(now):
        return MavlinkStats("test", dec.autopilot_kind, 1, 1, dec.imu_source, (), dec.message_rates(now), dec.counters)

    fresh = status(0.98 + 0.01)
    assert {m.name: m.rate_hz for m in fresh.messages}["HIGHRES_IMU"] == pytest.approx(50.0, rel=0.05)
    assert "50.0 Hz" in str(fresh) or "49." in str(fresh)
    stale = status(0.98 + STALE_RATE_S + 0.01)
    assert {m.name: m.rate_hz for m in stale.messages}["HIGHRES_IMU"] == 0.0
    assert "HIGHRES_IMU stale" in str(stale) and " Hz" not in str(stale)
