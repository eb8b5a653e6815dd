"""Soft start and park on a fake clock: every way a live run ends brings the cab home within the
platform limits, ticks still paced by the loop and flagged ``parking``, before the outputs close."""

from __future__ import annotations

import math
import socket
import threading

import numpy as np
import pytest

from app.bus import SetPaused, SinkStatus, StopRun, TickInfo
from app.loop import FakeClock
from app.rig.motor_datagram import FLAG_ENGAGED, FLAG_FAULT, FLAG_HEARTBEAT, FLAG_PARKING, FLAG_PAUSED, decode_datagram
from app.rig.motor_udp import MotorUdpOutput
from app.run import RunConfig, park_bound_s, run_live
from app.sources import IteratorSource
from cueing.params import DEFAULT_PARAMS
from cueing.types import MotionSample

from kinematics import G_MPS2 as G
from signals import pushed_and_turning
P = DEFAULT_PARAMS
RATE_BOUNDS = (P.yaw_rate_bound_radps, P.pitch_rate_bound_radps, P.roll_rate_bound_radps)
ACCEL_BOUNDS = (P.yaw_accel_bound_radps2, P.pitch_accel_bound_radps2, P.roll_accel_bound_radps2)
PERIOD_NS = 10_000_000




class Recorder:
    """A test output: what it was given, in order, and when it was closed."""

    def __init__(self, name="recorder", fail_at=None) -> None:
        self.name = name
        self.fail_at = fail_at
        self.ticks: list[tuple[TickInfo, object]] = []
        self.closed_after = None

    def write(self, info, frame) -> None:
        if self.fail_at is not None and len(self.ticks) == self.fail_at:
            raise RuntimeError("output exploded")
        self.ticks.append((info, frame))

    fault = None

    def mark_fault(self, why) -> None:
        self.marked = why

    def status(self) -> SinkStatus:
        return SinkStatus(self.name, len(self.ticks))

    def close(self) -> None:
        self.closed_after = len(self.ticks)


def _run(n_ticks=None, *, sinks=(), samples=None, on_frame=None, stop_event=None, **kw):
    clock = FakeClock()
    made = list(sinks)
    stats = run_live(lambda: IteratorSource(samples or pushed_and_turning()), P, RunConfig(view=False, outputs=[(lambda s=s: s) for s in made], duration_s=None if n_ticks is None else n_ticks * 0.01 - 0.005, stop_when_finished=False, **kw),
                     clock=clock, on_frame=on_frame, stop_event=stop_event)
    return stats, clock


def _assert_realised_within_bounds(frames, start: int, stop: int) -> None:
    """The motion the rig makes from ``frames[start]`` to ``frames[stop - 1]``: the realised angles'
    XYZ rates within 1.02x and their second differences within 1.05x the cab's bounds."""
    x = np.array([f.cab_rad for f in frames])
    v = np.diff(x, axis=0) / P.dt_s
    a = np.diff(v, axis=0) / P.dt_s
    lo = max(start, 2)
    assert np.all(np.abs(v[lo - 1 : stop - 1]) <= 1.02 * np.array(RATE_BOUNDS))
    assert np.all(np.abs(a[lo - 2 : stop - 2]) <= 1.05 * np.array(ACCEL_BOUNDS))


def _assert_parked_within_limits(rec: Recorder, clock: FakeClock):
    parking = [(i, f) for i, f in rec.ticks if i.parking]
    assert parking, "no parking phase"
    first = rec.ticks.index(parking[0])
    assert all(i.parking for i, _ in rec.ticks[first:])  # parking is the end of the run, never interrupted
    frames = [f for _, f in rec.ticks]
    moved = max(abs(a) for a in frames[first].cab_rad)
    assert moved > math.radians(1.0)  # the cab was away from home when the run ended
    end = frames[-1]
    assert all(abs(a) <= 1e-4 for a in end.cab_rad) and all(abs(w) <= 1e-3 for w in end.cab_rate_radps)
    for f in frames[first:]:
        assert all(abs(w) <= b * (1 + 1e-9) for w, b in zip(f.cab_cmd_rate_radps, RATE_BOUNDS))
        assert all(abs(a) <= b * (1 + 1e-9) for a, b in zip(f.cab_cmd_accel_radps2, ACCEL_BOUNDS))
    _assert_realised_within_bounds(frames, first, len(frames))  # and the motion the motors make
    # paced by the loop: one tick per 10 ms slot of the fake clock, no tick faster than real time
    t_ns = [i.t_ns for i, _ in rec.ticks[first:]]
    assert all(b - a == PERIOD_NS for a, b in zip(t_ns, t_ns[1:]))
    assert 0 < t_ns[0] - rec.ticks[first - 1][0].t_ns <= 2 * PERIOD_NS  # the next slot (a failed tick leaves one out)
    assert rec.closed_after == len(rec.ticks)  # closed after the last parking tick
    return parking


def test_a_run_that_reaches_its_duration_parks_the_cab_at_home_within_the_limits_before_closing_the_outputs():
    rec = Recorder()
    stats, clock = _run(300, sinks=[rec])
    parking = _assert_parked_within_limits(rec, clock)
    assert len(rec.ticks) == 300 + len(parking)
    assert stats.loop.ticks == len(rec.ticks) and stats.frames == len(rec.ticks)
    last = rec.ticks[299][1]
    assert len(parking) * 0.01 <= park_bound_s(P, last.cab_rad, last.cab_rate_radps) - 1.0  # home with the margin to spare


def test_ctrl_c_during_the_run_parks_the_cab_before_the_run_ends():
    rec = Recorder()
    n = [0]

    def on_frame(_f):
        n[0] += 1
        if n[0] == 250:
            raise KeyboardInterrupt

    _run(None, sinks=[rec], on_frame=on_frame)
    assert len([i for i, _ in rec.ticks if not i.parking]) == 250
    _assert_parked_within_limits(rec, None)


def test_sigterm_and_the_dashboards_stop_end_the_run_with_a_parking_phase():
    for how in ("stop_event", "StopRun"):
        rec = Recorder()
        stop = threading.Event()
        holder = {}

        def on_frame(f, how=how):
            if len([1 for i, _ in rec.ticks if not i.parking]) == 200 and "done" not in holder:
                holder["done"] = True
                if how == "stop_event":
                    stop.set()  # what the SIGTERM handler does
                else:
                    holder["rt"].post(StopRun())

        import app.run as run_module

        orig = run_module.LiveRuntime

        class Capturing(orig):
            def __init__(self, *a, **k):
                super().__init__(*a, **k)
                holder["rt"] = self

        run_module.LiveRuntime = Capturing
        try:
            _run(None, sinks=[rec], on_frame=on_frame, stop_event=stop)
        finally:
            run_module.LiveRuntime = orig
        running = [i for i, _ in rec.ticks if not i.parking]
        assert 200 <= len(running) <= 202, how
        _assert_parked_within_limits(rec, None)


def test_an_exception_in_one_output_faults_it_and_the_others_park_the_cab():
    bad, good = Recorder("bad", fail_at=150), Recorder("good")
    stats, _ = _run(None, sinks=[bad, good])
    assert len(bad.ticks) == 150 and bad.closed_after == 150  # never written again, still closed
    parking = _assert_parked_within_limits(good, None)
    assert all(i.fault for i, _ in parking)
    assert stats.outputs[0].detail.startswith("FAULT: RuntimeError: output exploded")
    assert stats.outputs[1].detail == ""


def test_an_exception_in_the_source_parks_the_cab_and_is_raised_afterwards():
    rec = Recorder()

    class Exploding(IteratorSource):
        def poll(self, t_s):
            if t_s > 2.0:
                raise OSError("link gone")
            return super().poll(t_s)

    clock = FakeClock()
    with pytest.raises(OSError, match="link gone"):
        run_live(lambda: Exploding(pushed_and_turning()), P, RunConfig(view=False, outputs=[lambda: rec], stop_when_finished=False), clock=clock)
    _assert_parked_within_limits(rec, clock)


def test_the_source_finishing_ends_a_headless_run_with_the_cab_parked():
    rec = Recorder()
    clock = FakeClock()
    run_live(lambda: IteratorSource(pushed_and_turning(duration_s=2.0)), P, RunConfig(view=False, outputs=[lambda: rec]), clock=clock)
    _assert_parked_within_limits(rec, clock)


def test_parking_is_bounded_in_time_even_when_home_is_far():
    rec = Recorder()
    _run(300, sinks=[rec], park_timeout_s=0.25)
    parking = [f for i, f in rec.ticks if i.parking]
    assert 25 <= len(parking) <= 26
    assert max(abs(a) for a in parking[-1].cab_rad) > 1e-3  # not home: cut short at the bound
    assert rec.closed_after == len(rec.ticks)


def test_every_run_engages_from_home_and_a_re_engage_after_a_stale_feed_is_ramped_within_the_limits():
    gap = [s for s in pushed_and_turning(duration_s=12.0) if not 3.0 < s.t_s < 9.0]  # 6 s without samples: stale, home
    rec = Recorder()
    _run(1100, sinks=[rec], samples=gap)
    frames = [f for i, f in rec.ticks if not i.parking]
    assert all(abs(a) < 1e-12 for a in frames[0].cab_rad)  # the first tick is at home
    stale = [k for k, f in enumerate(frames) if f.stale]
    back = next(k for k in range(stale[-1], len(frames)) if not frames[k].stale and k > 400)
    assert all(abs(a) <= 1e-4 for a in frames[back - 1].cab_rad)  # home before the feed came back
    for f in frames[:back + 150]:
        assert all(abs(w) <= b * (1 + 1e-9) for w, b in zip(f.cab_cmd_rate_radps, RATE_BOUNDS))
        assert all(abs(a) <= b * (1 + 1e-9) for a, b in zip(f.cab_cmd_accel_radps2, ACCEL_BOUNDS))
    _assert_realised_within_bounds(frames, 0, back + 150)  # the motion the motors make, from home
    assert max(abs(a) for a in frames[back + 150].cab_rad) > math.radians(1.0)  # and it did cue again


@pytest.fixture
def receiver():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(5)
    yield s
    s.close()


def _drain(sock):
    got = []
    sock.settimeout(0.5)
    try:
        while True:
            got.append(decode_datagram(sock.recvfrom(256)[0]))
    except socket.timeout:
        pass
    return got


def test_motor_udp_is_engaged_while_running_flagged_parking_at_the_end_then_released_not_engaged(receiver):
    receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # room for the whole run
    sink = MotorUdpOutput(receiver.getsockname()[1])
    stats, _ = _run(300, sinks=[sink])
    got = _drain(receiver)
    assert len(got) == stats.motor_sent
    running, rest = got[:300], got[300:]
    assert all(d.flags & FLAG_ENGAGED and not d.flags & FLAG_PARKING for d in running)
    assert len(rest) >= 2 and all(d.flags & FLAG_ENGAGED and d.flags & FLAG_PARKING for d in rest[:-1])
    last = rest[-1]
    assert not last.flags & (FLAG_ENGAGED | FLAG_PARKING | FLAG_HEARTBEAT)  # released: parked, no longer commanding
    assert all(abs(a) <= 1e-4 for a in last.cab_rad) and last.tick == rest[-2].tick + 1
    assert max(abs(a) for a in rest[0].cab_rad) > math.radians(1.0)


def test_motor_udp_sends_heartbeats_while_paused_instead_of_the_held_command_and_the_fault_flag_when_another_output_faults(receiver):
    receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sink = MotorUdpOutput(receiver.getsockname()[1])
    holder = {}
    n = [0]

    import app.run as run_module

    orig = run_module.LiveRuntime

    class Capturing(orig):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            holder["rt"] = self

        def step(self, grid_index, t_ns=None):
            n[0] += 1
            if n[0] == 100:
                self.post(SetPaused(True))
            if n[0] == 150:
                self.post(SetPaused(False))
            return super().step(grid_index, t_ns)

    run_module.LiveRuntime = Capturing
    try:
        _run(None, sinks=[sink, Recorder("bad", fail_at=250)])
    finally:
        run_module.LiveRuntime = orig
    got = _drain(receiver)
    paused = [d for d in got if d.flags & FLAG_PAUSED]
    # ticks 99..148 paused: no command, a heartbeat 100 ms after the last datagram (tick 98), then at 10 Hz
    assert [d.tick for d in paused] == [108, 118, 128, 138, 148]
    assert all(d.heartbeat and d.flags & FLAG_ENGAGED and d.motor_speed_radps == (0.0, 0.0, 0.0) for d in paused)
    running = [d.tick for d in got if not d.heartbeat and not d.flags & FLAG_PARKING]
    assert running[:-1] == list(range(0, 99)) + list(range(149, 251))  # the output that failed at tick 250 ended the run
    parking = [d for d in got if d.flags & FLAG_PARKING]
    assert parking and all(d.flags & FLAG_FAULT and d.flags & FLAG_ENGAGED for d in parking)
    assert not any(d.flags & FLAG_FAULT for d in got if not d.flags & FLAG_PARKING)
    assert got[-1] is not parking[-1] and not got[-1].flags & FLAG_ENGAGED  # then the release


def test_a_yaw_vr_that_drops_its_link_mid_run_faults_and_the_other_outputs_park_the_cab():
    from app.rig.yawvr.output import YawVrOutput
    from yawvr_device import StandInYawDevice

    with StandInYawDevice(close_after_motion=100) as dev:
        yaw = YawVrOutput("127.0.0.1", udp_port=dev.udp_port, timeout_s=0.5).open()
        rec = Recorder()

        def on_frame(_f):  # let the device's thread see each datagram before the next tick (bounded, no sleep)
            dev.wait_for(lambda: len(dev.motion) >= min(len(rec.ticks), 100) or dev.link_closed.is_set(), 1.0)

        stats, _ = _run(None, sinks=[yaw, rec], on_frame=on_frame)
    assert stats.outputs[0].detail.startswith("FAULT: Yaw VR at 127.0.0.1:") and "closed the TCP link" in stats.outputs[0].detail
    running = [i for i, _ in rec.ticks if not i.parking]
    assert 100 <= len(running) <= 110
    _assert_parked_within_limits(rec, None)


def _no_jump(frames):
    for a, b in zip(frames, frames[1:]):
        for axis in range(3):
            assert abs(b.cab_cmd_rad[axis] - a.cab_cmd_rad[axis]) <= RATE_BOUNDS[axis] * P.dt_s * (1 + 1e-9)
            assert abs(b.cab_cmd_rate_radps[axis]) <= RATE_BOUNDS[axis] * (1 + 1e-9)
            assert abs(b.cab_cmd_accel_radps2[axis]) <= ACCEL_BOUNDS[axis] * (1 + 1e-9)


def test_with_a_rig_attached_a_reset_mid_run_never_jumps_the_cab_home_it_re_engages_within_the_limits():
    from app.bus import Reset

    rec = Recorder()
    import app.run as run_module

    orig = run_module.LiveRuntime

    class Resetting(orig):
        def step(self, grid_index, t_ns=None):
            if grid_index == 300:
                posted = threading.Event()
                post = self.mailbox.post
                self.mailbox.post = lambda u: (post(u), posted.set())
                self.post(Reset())  # the fresh source is built on a helper thread
                assert posted.wait(10.0)
                self.mailbox.post = post
            return super().step(grid_index, t_ns)

    run_module.LiveRuntime = Resetting
    try:
        _run(700, sinks=[rec])
    finally:
        run_module.LiveRuntime = orig
    gens = [i.generation for i, _ in rec.ticks]
    k = gens.index(1)
    before = rec.ticks[k - 1][1]
    assert max(abs(a) for a in before.cab_rad) > math.radians(1.0)  # the cab was out when the reset came
    _no_jump([f for _, f in rec.ticks])
    assert max(abs(a) for a in rec.ticks[k][1].cab_rad) > math.radians(0.5)  # still out on the first tick after it
