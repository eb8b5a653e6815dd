"""One vehicle per live run: two loopback autopilot peers on one port (ephemeral, bounded waits)."""

from __future__ import annotations

import pytest

from aircraft.mavlink_source import MavlinkSource
from mavlink_peers import AutopilotPeer, level_at_rest, sustained_surge, wait_for

TIMEOUT_S = 8.0


@pytest.fixture
def source():
    src = MavlinkSource("udpin:127.0.0.1:0", reassert_s=0.5)
    yield src
    src.close()


def drain_until(src: MavlinkSource, n: int, got: list) -> bool:
    def enough() -> bool:
        got.extend(src.drain())
        return len(got) >= n

    return wait_for(enough, TIMEOUT_S)


def fx_of(samples) -> set[float]:
    return {round(s.specific_force_body_mps2[0], 1) for s in samples}


def peer(port: int, **kw) -> AutopilotPeer:
    kw.setdefault("kind", "ardupilot")
    kw.setdefault("ardupilot_stream_hz", 20.0)
    kw.setdefault("max_lifetime_s", 15.0)
    return AutopilotPeer(port, **kw)


def test_the_first_autopilot_heard_is_followed_and_a_second_vehicle_is_counted_and_ignored(source):
    port = source.local_address[1]
    with peer(port, system_id=1, motion=level_at_rest):
        got: list = []
        assert drain_until(source, 5, got), source.stats()
        with peer(port, system_id=2, motion=sustained_surge(3.0)):
            assert wait_for(lambda: source.stats().counters.other_system >= 20, TIMEOUT_S), source.stats()
            assert drain_until(source, len(got) + 20, got)
    st = source.stats()
    assert fx_of(got) == {0.0}  # never the second vehicle's surge
    assert (st.system_id, st.component_id) == (1, 1)
    assert "msgs from other vehicles ignored" in str(st)


def test_sysid_picks_the_vehicle_even_when_another_is_heard_first():
    src = MavlinkSource("udpin:127.0.0.1:0", reassert_s=0.5, system_id=2, component_id=1)
    try:
        port = src.local_address[1]
        with peer(port, system_id=1, motion=level_at_rest):
            assert wait_for(lambda: src.stats().counters.other_system >= 10, TIMEOUT_S), src.stats()
            assert src.drain() == [] and not src.heartbeat_seen
            with peer(port, system_id=2, motion=sustained_surge(3.0)):
                got: list = []
                assert drain_until(src, 20, got), src.stats()
        st = src.stats()
    finally:
        src.close()
    assert fx_of(got) == {3.0}
    assert st.system_id == 2


def test_a_second_sender_with_the_same_ids_and_a_later_clock_is_flagged_and_never_followed(source):
    port = source.local_address[1]
    with peer(port, system_id=1, motion=level_at_rest, boot_s=100.0):
        got: list = []
        assert drain_until(source, 5, got), source.stats()
        with peer(port, system_id=1, motion=sustained_surge(3.0), boot_s=5000.0):
            assert wait_for(lambda: source.stats().clock_conflict, TIMEOUT_S), source.stats()
            assert drain_until(source, len(got) + 20, got)
            st = source.stats()
    assert fx_of(got) == {0.0}
    assert max(s.t_s for s in got) < 100.0 + 30.0  # the first vehicle's boot clock throughout
    assert st.counters.time_outliers >= 5 and st.counters.clock_resets == 0
    assert "CLOCK CONFLICT" in str(st)


def test_a_feed_that_stops_reports_stale_not_its_old_rate(source):
    port = source.local_address[1]
    with peer(port, system_id=1) as p:
        got: list = []
        assert drain_until(source, 10, got), source.stats()
        assert " Hz" in str(source.stats())
        p.silence()
        assert wait_for(lambda: "RAW_IMU stale" in str(source.stats()), TIMEOUT_S), source.stats()
    rates = {m.name: m.rate_hz for m in source.stats().messages}
    assert rates["RAW_IMU"] == 0.0
