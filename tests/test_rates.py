"""The one rate meter (sources, MAVLink message rates, the loop, the dashboard) and the wait clock."""

from __future__ import annotations

import threading
import time

import pytest

from aircraft.rates import RateMeter
from app.loop import NS_PER_S, LoopMonitor, WaitClock, run_loop


def test_the_rate_is_counted_over_the_newest_stamps_only():
    m = RateMeter(4)
    for t in (0.0, 0.5, 10.0, 10.1, 10.2, 10.3):  # a slow start, then 10 Hz
        m.add(t)
    assert m.rate_hz() == pytest.approx(10.0)
    assert m.count == 6
    assert m.mean_rate_hz() == pytest.approx(5 / 10.3)


def test_a_stream_that_stopped_reads_slower_as_time_goes_on_and_then_zero():
    m = RateMeter(None, window=1.0)
    for k in range(11):
        m.add(k * 0.1)  # 10 Hz for one second
    assert m.rate_hz(1.0) == pytest.approx(10.0)
    assert m.rate_hz(1.5) == pytest.approx(5 / 1.0)  # stamps 0.5..1.0 left, measured up to now
    assert m.rate_hz(3.0) == 0.0


def test_nanosecond_stamps_give_hertz():
    m = RateMeter(64, per_second=NS_PER_S)
    for k in range(5):
        m.add(k * 10_000_000)
    assert m.rate_hz() == pytest.approx(100.0)


def test_fewer_than_two_stamps_or_no_time_between_them_is_no_rate():
    m = RateMeter()
    assert m.rate_hz() == 0.0 and m.mean_rate_hz() is None
    m.add(1.0)
    m.add(1.0)
    assert m.rate_hz() == 0.0 and m.mean_rate_hz() is None


def test_a_loop_on_a_wait_clock_ends_as_soon_as_its_event_is_set():
    stop = threading.Event()
    ticks = []

    def tick(k, deadline_ns):
        ticks.append(k)
        stop.set()  # the next sleep (an hour away) must return at once

    started = time.monotonic()
    run_loop(WaitClock(stop), 3600 * NS_PER_S, tick, lambda k: stop.is_set(), monitor=LoopMonitor())
    assert ticks == [0] and time.monotonic() - started < 60
