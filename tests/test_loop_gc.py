"""The garbage collector runs in the loop's slack, never inside a tick (app.loop.SlackCollector)."""

from __future__ import annotations

import gc

import pytest

from app.loop import FakeClock, SlackCollector, run_loop

PERIOD_NS = 10_000_000


def run(tick_cost_ns, n_ticks, **kw):
    clock, passes = FakeClock(), []
    collector = SlackCollector(lambda g: passes.append((clock.now_ns(), g)), period_ns=PERIOD_NS, **kw)

    def tick(k, deadline_ns):
        clock.advance_ns(tick_cost_ns(k))

    stats = run_loop(clock, PERIOD_NS, tick, lambda k: k >= n_ticks, idle=collector)
    return stats, passes, collector


def test_the_youngest_generation_is_collected_after_every_tick_that_leaves_room_and_never_during_one():
    stats, passes, c = run(lambda k: 1_000_000, 50)
    assert stats.ticks == 50 and stats.overruns == 0
    assert len(passes) == 50 and {g for _, g in passes} == {0}
    # each pass comes after its tick's work, before the next deadline
    for i, (t, _) in enumerate(passes):
        assert i * PERIOD_NS + 1_000_000 <= t < (i + 1) * PERIOD_NS


def test_a_tick_that_leaves_too_little_slack_gets_no_collection():
    stats, passes, _ = run(lambda k: 8_000_000, 20)  # 2 ms left < 3 ms
    assert passes == [] and stats.overruns == 0


def test_the_middle_and_the_full_passes_come_at_their_intervals_and_wait_for_enough_slack():
    # every tick costs 1 ms (9 ms of slack) except ticks 100-109, which leave 4 ms: the middle pass
    # due at tick 100 waits for tick 110; the full pass comes at tick 300
    cost = lambda k: 6_000_000 if 99 <= k < 109 else 1_000_000  # noqa: E731
    stats, passes, c = run(cost, 400, middle_every=100, full_every=300)
    gens = [g for _, g in passes]
    ticks_of = lambda g: [i for i, x in enumerate(gens) if x == g]  # noqa: E731
    assert ticks_of(1)[0] == 109  # the 110th tick, the first with 5 ms left after the 100th
    assert ticks_of(2) == [299]
    assert c.passes == [gens.count(0), gens.count(1), gens.count(2)]
    assert stats.overruns == 0


def test_the_automatic_collector_is_off_during_the_run_and_restored_after():
    assert gc.isenabled()
    with SlackCollector(gc.collect, period_ns=PERIOD_NS):
        assert not gc.isenabled()
    assert gc.isenabled()


def test_bad_intervals_are_refused():
    with pytest.raises(ValueError):
        SlackCollector(gc.collect, period_ns=0)
    with pytest.raises(ValueError):
        SlackCollector(gc.collect, period_ns=PERIOD_NS, middle_every=0)
