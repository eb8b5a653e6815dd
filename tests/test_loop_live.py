"""The live runtime on a fake clock: same frames as offline, commands at tick boundaries, sinks."""

from __future__ import annotations

import math
import socket
import threading

import pytest

from app.cuecsv import read_output_csv
from app.bus import FrameBus, Reset, SetParams, SetPaused, SinkStatus, StartRecording, StopRecording, SwitchSource, TickInfo, UpdateParams
from app.run import RunConfig, add_live_arguments, live_config, run_live, run_offline
from app.runtime import LiveRuntime
from app.sources import IteratorSource, as_source
from app.loop import FakeClock
from app.rig.motor_datagram import FLAG_ENGAGED, FLAG_OVERRUN, decode_datagram
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import simulate
from cueing.types import MotionSample

from kinematics import G_MPS2 as G


def _samples(duration_s=2.0, rate_hz=30.0, t0=0.0, surge=2.0, roll_rate=0.3):
    """A surge step and a roll-rate pulse at 30 Hz: enough to move every axis of the cab."""
    out = []
    for i in range(int(duration_s * rate_hz) + 1):
        t = t0 + i / rate_hz
        fx = surge if t - t0 > 0.2 else 0.0
        p = roll_rate if 0.3 < t - t0 < 0.8 else 0.0
        out.append(MotionSample(t, (fx, 0.5 * fx, -G), (p, 0.1 * p, -0.2 * p), attitude_rad=(0.1 * t, 0.0, 0.0), position_ned_m=(30.0 * t, 0.0, -100.0)))
    return out


def _wait_for_mailbox(rt, timeout_s=10.0):
    """Block (bounded, on an event: no sleeping) until a helper thread has posted to the runtime."""
    posted = threading.Event()
    post = rt.mailbox.post

    def spy(update):
        post(update)
        posted.set()

    rt.mailbox.post = spy
    if rt.mailbox._q:
        posted.set()
    assert posted.wait(timeout_s), "nothing was posted"
    rt.mailbox.post = post


def _live(samples, n_ticks, **kw):
    clock = FakeClock()
    frames = []
    stats = run_live(lambda: IteratorSource(samples), DEFAULT_PARAMS, RunConfig(view=False, duration_s=n_ticks * 0.01 - 0.005, **kw), clock=clock, on_frame=frames.append)
    return stats, frames


def test_real_time_on_a_fake_clock_gives_exactly_the_offline_frames():
    samples = _samples()
    n = 201
    stats, live = _live(samples, n)
    offline = run_offline(lambda: IteratorSource(samples), DEFAULT_PARAMS, n)
    _, reference = simulate(DEFAULT_PARAMS, samples)
    assert stats.loop.ticks == n and stats.loop.missed_ticks == 0
    assert len(live) == len(offline) == len(reference) == n
    assert live == offline == reference  # bit for bit, every field
    assert max(abs(f.cab_rad[1]) for f in live) > 0.01  # and the cab did move


def test_an_overrun_skips_slots_but_the_run_clock_stays_on_the_grid():
    samples = _samples()
    clock = FakeClock()
    seen = []

    def on_frame(f):
        seen.append(f.t_s)
        if len(seen) == 3:
            clock.advance_ns(25_000_000)  # the third tick takes 25 ms

    stats = run_live(lambda: IteratorSource(samples), DEFAULT_PARAMS, RunConfig(view=False, duration_s=0.075), clock=clock, on_frame=on_frame)
    assert stats.loop.missed_ticks == 2
    assert seen == pytest.approx([0.0, 0.01, 0.02, 0.05, 0.06, 0.07])


def test_parameter_updates_from_another_thread_apply_at_the_next_tick_only():
    samples = _samples()
    rt = LiveRuntime(lambda: IteratorSource(samples), DEFAULT_PARAMS)
    new = DEFAULT_PARAMS.replace(pitch_bound_rad=math.radians(5))
    params_seen = []
    for n in range(60):
        if n == 30:
            t = threading.Thread(target=rt.post, args=(SetParams(new),))
            t.start()
            t.join(timeout=5)
            assert rt.params is DEFAULT_PARAMS  # posted, not yet applied
        rt.step(n)
        params_seen.append(rt.pipeline.params)
    rt.close()
    assert params_seen[:30] == [DEFAULT_PARAMS] * 30
    assert params_seen[30:] == [new] * 30


def test_a_tighter_pitch_bound_from_the_gui_holds_the_cab_inside_it():
    samples = _samples(duration_s=6.0, surge=4.0)
    rt = LiveRuntime(lambda: IteratorSource(samples), DEFAULT_PARAMS)
    rt.post(SetParams(DEFAULT_PARAMS.replace(pitch_bound_rad=math.radians(3))))
    frames = [rt.step(n) for n in range(500)]
    rt.close()
    assert max(abs(f.cab_cmd_rad[1]) for f in frames) <= math.radians(3) + 1e-9  # the commanded pose: the limiter's promise
    assert max(abs(f.cab_rad[1]) for f in frames) > math.radians(2)


def test_pause_freezes_run_time_and_the_cab_and_resume_continues_where_it_stopped():
    samples = _samples()
    rt = LiveRuntime(lambda: IteratorSource(samples), DEFAULT_PARAMS)
    frames = [rt.step(n) for n in range(50)]
    rt.post(SetPaused(True))
    paused = [rt.step(n) for n in range(50, 80)]
    held = rt.bus.latest
    rt.post(SetPaused(False))
    resumed = [rt.step(n) for n in range(80, 100)]
    rt.close()
    assert paused == [None] * 30
    assert held[1] is frames[-1] and held[0].paused
    offline = run_offline(lambda: IteratorSource(samples), DEFAULT_PARAMS, 70)
    assert frames + resumed == offline  # the pause left no trace in the run


def test_reset_starts_the_source_and_the_cab_again_from_time_zero():
    samples = _samples()
    rt = LiveRuntime(lambda: IteratorSource(samples), DEFAULT_PARAMS)
    first = [rt.step(n) for n in range(40)]
    rt.post(Reset())  # the new source is built on a helper thread, then handed over at a tick boundary
    _wait_for_mailbox(rt)
    again = [rt.step(n) for n in range(40, 80)]
    rt.close()
    assert again == first
    assert rt.generation == 1


def test_switching_source_builds_it_off_the_loop_and_swaps_at_a_tick_boundary():
    a, b = _samples(surge=2.0), _samples(surge=-3.0)
    rt = LiveRuntime(lambda: IteratorSource(a, name="a"), DEFAULT_PARAMS)
    for n in range(10):
        rt.step(n)
    built = threading.Event()

    def factory():
        built.set()
        return IteratorSource(b, name="b")

    rt.post(SwitchSource(factory, "b"))
    assert built.wait(5)
    _wait_for_mailbox(rt)  # the helper thread posts when built; the loop picks it up at a boundary
    frames = [rt.step(n) for n in range(10, 60)]
    rt.close()
    assert rt.source.name == "b" and rt.source_label == "b"
    assert frames == run_offline(lambda: IteratorSource(b), DEFAULT_PARAMS, 50)


def test_a_failing_source_factory_is_reported_and_the_run_goes_on():
    rt = LiveRuntime(lambda: IteratorSource(_samples()), DEFAULT_PARAMS)

    def broken():
        raise OSError("udp:1.2.3.4:99999 cannot be opened")

    done = threading.Event()
    orig = rt._set_error
    rt._set_error = lambda text: (orig(text), done.set())
    rt.post(SwitchSource(broken, "mavlink"))
    assert done.wait(5)
    assert "cannot be opened" in rt.status().last_error
    assert rt.step(0) is not None
    rt.close()


def test_recording_writes_every_unpaused_tick_to_the_cue_csv(tmp_path):
    samples = _samples()
    path = tmp_path / "rec.csv"
    stats, frames = _live(samples, 120, record_csv=path)
    cols = read_output_csv(path)
    assert stats.csv_rows == 120
    assert list(cols["t"]) == [f.t_s for f in frames]
    assert list(cols["pitch"]) == [f.cab_rad[1] for f in frames]


def test_recording_can_start_and_stop_from_the_dashboard(tmp_path):
    rt = LiveRuntime(lambda: IteratorSource(_samples()), DEFAULT_PARAMS, record_dir=tmp_path)
    for n in range(10):
        rt.step(n)
    rt.post(StartRecording("part.csv"))  # a name in the record folder, as the dashboard sends it
    for n in range(10, 35):
        rt.step(n)
    rt.post(StopRecording())
    for n in range(35, 40):
        rt.step(n)
    rt.close()
    cols = read_output_csv(tmp_path / "part.csv")
    assert list(cols["t"]) == pytest.approx([n * 0.01 for n in range(10, 35)])


def test_motor_udp_output_sends_one_datagram_per_tick_and_flags_the_overrun():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5)
    clock = FakeClock()
    count = [0]

    def on_frame(f):
        count[0] += 1
        if count[0] == 2:
            clock.advance_ns(15_000_000)

    try:
        stats = run_live(lambda: IteratorSource(_samples()), DEFAULT_PARAMS, RunConfig(view=False, duration_s=0.055, motor_udp=str(rx.getsockname()[1])), clock=clock, on_frame=on_frame)
        got = [decode_datagram(rx.recvfrom(256)[0]) for _ in range(stats.motor_sent)]
    finally:
        rx.close()
    assert stats.loop.ticks == 5 and stats.motor_sent == 6  # one per tick, then the release at the end
    assert [d.tick for d in got] == [0, 1, 3, 4, 5, 6]
    assert [bool(d.flags & FLAG_OVERRUN) for d in got] == [False, False, True, False, False, False]
    assert [bool(d.flags & FLAG_ENGAGED) for d in got] == [True] * 5 + [False]


def test_a_replay_at_double_speed_delivers_the_log_in_half_the_run_time():
    samples = _samples(duration_s=1.0, t0=100.0)
    src = IteratorSource(samples, speed=2.0)
    got = src.poll(0.25)
    assert [s.t_s for s in got] == pytest.approx([(s.t_s - 100.0) / 2 for s in samples if s.t_s - 100.0 <= 0.5 + 1e-9])
    src.poll(0.5)
    assert src.status().finished


def test_a_run_without_a_view_stops_when_the_source_has_finished():
    stats, frames = _live(_samples(duration_s=0.5), 10_000)
    assert stats.source.finished
    assert 50 <= stats.frames <= 53


def test_the_frame_bus_hands_readers_only_new_frames_and_stays_bounded():
    bus = FrameBus(history=5)
    for i in range(1, 9):
        bus.publish(TickInfo(i, i, 0, False, False, 0), i)
    assert [f for _, f in bus.since(0)] == [4, 5, 6, 7, 8]
    assert [f for _, f in bus.since(6)] == [7, 8]
    assert bus.since(8) == []


def test_things_that_are_not_sources_are_refused_by_name():
    with pytest.raises(TypeError, match="int"):
        as_source(42)


@pytest.mark.jsbsim
def test_jsbsim_stepped_by_the_real_time_loop_gives_the_offline_frames():
    """JSBSim advanced tick by tick in sim time by the loop == the whole flight flown first, then simulated."""
    manoeuvres = pytest.importorskip("aircraft.manoeuvres")
    params = DEFAULT_PARAMS
    offline_samples = list(manoeuvres.make_manoeuvre_source("steady-turn", duration_s=3.0))
    _, reference = simulate(params, offline_samples)
    frames = []
    stats = run_live(lambda: manoeuvres.make_manoeuvre_source("steady-turn", duration_s=3.0), params, RunConfig(view=False, duration_s=len(reference) * 0.01 - 0.005), clock=FakeClock(), on_frame=frames.append)
    assert stats.loop.missed_ticks == 0
    assert frames == reference
    assert max(abs(f.cab_rad[2]) for f in frames) > 0.001  # the turn moved the cab


def test_a_sample_a_stepped_model_produced_past_the_tick_waits_for_its_own_tick():
    class Sim:
        """Steps in 1/120 s and overshoots the asked time by up to one step, like JSBSim."""

        def __init__(self):
            self.t, self.finished = 0.0, False

        def advance_to(self, t_s):
            out = []
            while self.t < t_s:
                self.t += 1 / 120
                if round(self.t * 120) % 4 == 0:
                    out.append(MotionSample(self.t, (0.0, 0.0, -G), (0.0, 0.0, 0.0)))
            return out

    src = as_source(Sim())
    assert [len(src.poll(n / 100)) for n in range(8)] == [0, 0, 0, 0, 1, 0, 0, 1]  # 1/30 s at 0.04, 2/30 s at 0.07


def test_an_invalid_parameter_change_is_refused_reported_and_changes_nothing():
    rt = LiveRuntime(lambda: IteratorSource(_samples()), DEFAULT_PARAMS)
    rt.post(UpdateParams({"pitch_bound_rad": 5.0}))  # 286 degrees: out of range
    rt.post(UpdateParams({"no_such_field": 1.0}))
    rt.step(0)
    rt.close()
    assert rt.params is DEFAULT_PARAMS
    assert "no_such_field" in rt.status().last_error


def test_two_quick_gui_edits_both_survive():
    rt = LiveRuntime(lambda: IteratorSource(_samples()), DEFAULT_PARAMS)
    rt.post(UpdateParams({"pitch_bound_rad": math.radians(10)}))
    rt.post(UpdateParams({"roll_bound_rad": math.radians(11)}))
    rt.step(0)
    rt.close()
    assert rt.params.pitch_bound_rad == math.radians(10) and rt.params.roll_bound_rad == math.radians(11)


def test_a_bad_dashboard_host_is_a_clear_error_and_leaves_the_source_closed():
    closed = []

    class Src(IteratorSource):
        def close(self):
            closed.append(True)
            super().close()

    with pytest.raises(ValueError, match="not an address of this machine"):
        run_live(lambda: Src(_samples()), DEFAULT_PARAMS, RunConfig(view=True, host="203.0.113.9", port=0, duration_s=0.1), clock=FakeClock())
    assert closed == [True]


class _RigOutput:
    """An output of one's own (as a new rig's driver would be): what it was given, and when."""

    name = "test rig"

    def __init__(self, runtime_of=None) -> None:
        self.runtime_of = runtime_of  # to look at the bus while writing
        self.ticks: list[tuple[int, bool, float]] = []
        self.bus_seq_at_write: list[int] = []
        self.closed = False

    def write(self, info, frame) -> None:
        self.ticks.append((info.seq, info.paused, frame.t_s))
        if self.runtime_of is not None:
            latest = self.runtime_of().bus.latest
            self.bus_seq_at_write.append(latest[0].seq if latest is not None else 0)

    fault = None

    def mark_fault(self, why) -> None:
        pass

    def status(self):
        return SinkStatus(self.name, len(self.ticks))

    def close(self) -> None:
        self.closed = True


def test_an_output_of_ones_own_gets_every_tick_before_the_views_and_the_held_frame_while_paused():
    holder = []
    out = _RigOutput(lambda: holder[0])
    rt = LiveRuntime(lambda: IteratorSource(_samples()), DEFAULT_PARAMS, outputs=[out])
    holder.append(rt)
    for n in range(5):
        rt.step(n)
    rt.post(SetPaused(True))
    rt.step(5)
    rt.close()
    assert [seq for seq, _, _ in out.ticks] == [1, 2, 3, 4, 5, 6]
    assert out.bus_seq_at_write == [0, 1, 2, 3, 4, 5]  # written before the frame reaches the bus
    assert out.ticks[-1][1] is True and out.ticks[-1][2] == out.ticks[-2][2]  # paused: the held frame
    assert rt.status().outputs == (SinkStatus("test rig", 6),) and rt.status().motor_sent == 6


def test_run_live_opens_the_outputs_it_is_given_and_closes_them_however_the_run_ends():
    outs = []

    def factory():
        outs.append(_RigOutput())
        return outs[-1]

    stats = run_live(lambda: IteratorSource(_samples()), DEFAULT_PARAMS, RunConfig(view=False, duration_s=0.045, outputs=[factory]), clock=FakeClock())
    assert len(outs) == 1 and outs[0].closed and len(outs[0].ticks) == stats.frames == 5
    with pytest.raises(ValueError, match="not an address of this machine"):
        run_live(lambda: IteratorSource(_samples()), DEFAULT_PARAMS, RunConfig(view=True, host="203.0.113.9", port=0, duration_s=0.1, outputs=[factory]), clock=FakeClock())
    assert len(outs) == 2 and outs[1].closed and outs[1].ticks == []


def test_sigterm_ends_a_run_at_the_next_tick_with_the_recording_complete(tmp_path):
    import os
    import signal

    before = signal.getsignal(signal.SIGTERM)
    seen = []

    def on_frame(frame):
        seen.append(frame)
        if len(seen) == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    path = tmp_path / "rec.csv"
    stats = run_live(lambda: IteratorSource(_samples()), DEFAULT_PARAMS, RunConfig(view=False, duration_s=10.0, record_csv=path), clock=FakeClock(), on_frame=on_frame)
    assert stats.frames == len(seen) == 3
    assert len(read_output_csv(path)["t"]) == 3
    assert signal.getsignal(signal.SIGTERM) is before  # put back as it was


def test_a_second_sigterm_while_the_first_sets_the_stop_event_does_not_wait_for_its_lock():
    # two SIGTERMs at once (timeout forwards its own, a service manager signals the group): the
    # second's handler runs on the main thread inside the first's stop.set(), which holds the
    # event's lock; had it called set() again it would wait for that lock for ever (the event
    # here notes the nested call in place of hanging)
    import os
    import signal
    import threading

    class Watched(threading.Event):
        def __init__(self):
            super().__init__()
            self.depth, self.nested = 0, False

        def set(self):
            if self.depth:
                self.nested = True
                return
            self.depth += 1
            try:
                signal.raise_signal(signal.SIGTERM)  # the second one, while this one is being handled
                super().set()
            finally:
                self.depth -= 1

    seen, stop = [], Watched()

    def on_frame(frame):
        seen.append(frame)
        if len(seen) == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    stats = run_live(lambda: IteratorSource(_samples()), DEFAULT_PARAMS, RunConfig(view=False, duration_s=10.0), clock=FakeClock(), stop_event=stop, on_frame=on_frame)
    assert stats.frames == len(seen) == 3 and stop.is_set()
    assert not stop.nested


def test_live_command_options_default_to_loopback_and_no_motor_output():
    import argparse

    p = argparse.ArgumentParser()
    add_live_arguments(p)
    assert live_config(p.parse_args([])) == RunConfig(host="127.0.0.1", port=8080, motor_udp=None, rt_priority="auto", record_dir=".", outputs=())
    with pytest.raises(ValueError, match="--log-dir"):
        live_config(p.parse_args(["--log-dir", "/no/such/folder"]))
    assert live_config(p.parse_args(["--motor-udp", "9000", "--port", "0"])).motor_udp == "9000"
    with pytest.raises(ValueError, match="HOST:PORT"):
        live_config(p.parse_args(["--motor-udp", "rig:x"]))


def test_the_loop_period_cannot_be_changed_from_the_gui():
    rt = LiveRuntime(lambda: IteratorSource(_samples()), DEFAULT_PARAMS)
    rt.post(UpdateParams({"dt_s": 0.02}))
    rt.step(0)
    rt.close()
    assert rt.params.dt_s == 0.01 and "dt_s cannot change" in rt.status().last_error
