"""polarstar's own MAVLink connection strings: parsing, the dashboard policy, and every link kind
against a loopback peer (udpin, udpout, tcp, tcpin) or a pseudo-terminal (serial).

Every wait is bounded (``wait_for`` with a timeout).
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import pytest

from aircraft.mavlink.connection import open_link
from aircraft.mavlink.link import DEFAULT_BAUD, LinkError, LinkPolicy, LinkSpec, check_serial_device, parse_link
from aircraft.mavlink.receiver import MavlinkSource
import socket

from mavlink_peers import AutopilotPeer, Collector, free_port, sustained_surge, wait_for

TIMEOUT_S = 8.0


def _free_tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


# ------------------------------------------------------------------------------ parsing
@pytest.mark.parametrize(
    "text, spec",
    [
        ("udpin:127.0.0.1:14550", LinkSpec("udpin", host="127.0.0.1", port=14550)),
        ("  UDPIN:127.0.0.1:0 ", LinkSpec("udpin", host="127.0.0.1", port=0)),
        ("udpout:10.0.0.2:14555", LinkSpec("udpout", host="10.0.0.2", port=14555)),
        ("tcp:localhost:5760", LinkSpec("tcp", host="127.0.0.1", port=5760)),
        ("tcpin:0.0.0.0:5761", LinkSpec("tcpin", host="0.0.0.0", port=5761)),
        ("tcp:sitl.lan:5760", LinkSpec("tcp", host="sitl.lan", port=5760)),
    ],
)
def test_the_connection_strings_mavproxy_users_know_parse_to_a_link_spec(text, spec):
    assert parse_link(text) == spec
    assert parse_link(str(spec)) == spec  # the canonical text reads back the same


@pytest.mark.parametrize(
    "text, words",
    [
        ("serial:/dev/ttyACM0", "unknown"),  # placeholder, replaced below when the device is absent
        ("bogus:1.2.3.4:5", "unknown scheme 'bogus'"),
        ("udp:127.0.0.1:14550", "udpin:127.0.0.1:14550 (listen) or udpout"),
        ("udpin:127.0.0.1", "expected udpin:HOST:PORT"),
        ("udpin:127.0.0.1:port", "port must be a number"),
        ("udpin:127.0.0.1:70000", "0..65535"),
        ("tcp:127.0.0.1:0", "1..65535"),  # port 0 only for listening
        ("udpin:[::1]:14550", "IPv6"),
        ("tcp:evil host:1", "characters no link uses"),
        ("tcp:-evil:1", "not a host name"),
        ("", "empty"),
        ("udpin:127.0.0.1:1\n", None),  # stripped: fine
        ("udpin:127.0.0.1:1\x00", "characters no link uses"),
        ("udpin:![x](http://127.0.0.1/)", "characters no link uses"),
        ("udpin:" + "1" * 300, "too long"),
        ("/usr/bin/../../tmp/x/script.sh", "under /dev"),
        ("/tmp/x.elf", "under /dev"),
        ("x.tlog", "expected SCHEME:HOST:PORT"),
        ("/dev/../usr/bin/python3", "serial device name"),
        ("/dev/null", "serial device name"),
        ("/dev/ttyNOSUCH9", "no such serial device"),
    ],
)
def test_anything_else_is_one_clear_line_and_never_a_guess(text, words):
    if text == "serial:/dev/ttyACM0":
        if os.path.exists("/dev/ttyACM0"):
            pytest.skip("this machine has a /dev/ttyACM0")
        words = "no such serial device"
    if words is None:
        assert parse_link(text).port == 1
        return
    with pytest.raises(LinkError) as info:
        parse_link(text)
    msg = str(info.value)
    assert words in msg and "\n" not in msg
    assert isinstance(info.value, ValueError)


def test_a_regular_file_or_a_program_is_never_a_serial_device(tmp_path):
    prog = tmp_path / "bin" / "autopilot.elf"
    prog.parent.mkdir()
    prog.write_text("#!/bin/sh\nexit 0\n")
    prog.chmod(0o755)
    for text in (str(prog), f"serial:{prog}", f"{prog},57600"):
        with pytest.raises(LinkError, match="under /dev"):
            parse_link(text)
    with pytest.raises(LinkError, match="character device|serial device name"):
        check_serial_device("/dev/shm")


def test_a_pseudo_terminal_is_a_serial_device_with_the_baud_from_the_string_or_the_flag():
    master, slave = os.openpty()
    try:
        dev = os.ttyname(slave)
        assert stat.S_ISCHR(os.stat(dev).st_mode)
        assert parse_link(dev) == LinkSpec("serial", device=dev, baud=DEFAULT_BAUD)
        assert parse_link(dev, baud=57600).baud == 57600
        assert parse_link(f"serial:{dev}:921600").baud == 921600
        assert parse_link(f"{dev},57600") == LinkSpec("serial", device=dev, baud=57600)
        with pytest.raises(LinkError, match="baud 921600 in the string but --baud 57600"):
            parse_link(f"serial:{dev}:921600", baud=57600)
        with pytest.raises(LinkError, match="--baud applies to a serial device only"):
            parse_link("udpin:127.0.0.1:14550", baud=57600)
        with pytest.raises(LinkError, match="baud rate must be in"):
            parse_link(dev, baud=0)
    finally:
        os.close(master)
        os.close(slave)


# ------------------------------------------------------------------------------ policy
@pytest.mark.parametrize("text", ["udpin:127.0.0.1:14550", "tcpin:127.0.0.1:5761", "udpin:127.0.0.5:1", "udpin:localhost:0"])
def test_the_dashboard_may_listen_on_loopback(text):
    spec = parse_link(text)
    assert LinkPolicy().check(spec) == spec


@pytest.mark.parametrize("text", ["udpin:0.0.0.0:14550", "tcpin:0.0.0.0:5761", "tcp:127.0.0.1:1", "udpout:127.0.0.1:14555", "udpin:192.168.1.2:14550", "udpin:127.0.0.1.example:1"])
def test_the_dashboard_may_not_listen_everywhere_nor_reach_out_unless_allowed(text):
    spec = parse_link(text)
    with pytest.raises(LinkError, match="refused from the dashboard.*--dashboard-mavlink any"):
        LinkPolicy().check(spec)
    assert LinkPolicy(anywhere=True).check(spec) == spec


def test_a_serial_device_from_the_dashboard_needs_the_command_lines_permission():
    master, slave = os.openpty()
    try:
        spec = parse_link(os.ttyname(slave))
        with pytest.raises(LinkError, match="refused from the dashboard"):
            LinkPolicy().check(spec)
        assert LinkPolicy(anywhere=True).check(spec) == spec
    finally:
        os.close(master)
        os.close(slave)


def test_open_link_refuses_anything_but_a_link_spec():
    with pytest.raises(LinkError):
        open_link("udpin:127.0.0.1:0")  # type: ignore[arg-type]


def test_importing_the_parser_leaves_pymavlink_unloaded():
    code = "import sys, aircraft.mavlink.link as m; m.parse_link('udpin:127.0.0.1:1'); print('pymavlink' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=os.path.dirname(os.path.dirname(__file__)), timeout=60)
    assert out.stdout.strip() == "False", out.stderr


# ------------------------------------------------------------------------------ links against peers
def test_udpin_receives_from_an_autopilot_that_sends_to_it():
    with MavlinkSource("udpin:127.0.0.1:0", reassert_s=0.5) as src:
        with AutopilotPeer(src.local_address[1], kind="px4", motion=sustained_surge(2.0)):
            assert Collector(src).at_least(5), src.stats()
        assert src.stats().link_state == "up"


def test_udpout_sends_our_heartbeat_first_so_a_listening_autopilot_answers():
    port = free_port()
    with AutopilotPeer(port, kind="px4", transport="udpin", motion=sustained_surge(2.0)) as peer:
        with MavlinkSource(f"udpout:127.0.0.1:{port}", reassert_s=0.5) as src:
            assert Collector(src).at_least(5), f"{src.stats()}; peer heard {peer.heartbeats_from_gcs} GCS heartbeats"
            assert peer.heartbeats_from_gcs >= 1 and src.heartbeats_sent >= 1
            assert (105, 20000.0) in peer.interval_requests()


def test_without_our_heartbeat_a_listening_autopilot_never_answers():
    """The mechanism the udpout test relies on: a source that sends nothing first hears nothing."""
    port = free_port()
    with AutopilotPeer(port, kind="px4", transport="udpin"):
        with MavlinkSource(f"udpout:127.0.0.1:{port}", send_heartbeat=False) as src:
            assert not src.wait_heartbeat(1.0)


def test_tcp_connects_to_an_ardupilot_that_listens_and_tcpin_accepts_one_that_connects():
    port = _free_tcp_port()
    with AutopilotPeer(port, kind="ardupilot", transport="tcpin", honour_requests=True) as peer:
        with MavlinkSource(f"tcp:127.0.0.1:{port}", reassert_s=0.5) as src:
            assert Collector(src).at_least(5), src.stats()
            assert src.stats().autopilot == "ardupilot" and peer.heartbeats_from_gcs >= 1
    with MavlinkSource("tcpin:127.0.0.1:0", reassert_s=0.5) as src:
        assert src.stats().link_state == "waiting for a TCP client"
        port = src.local_address[1]
        import socket

        from mavlink_peers import MAV, mavutil

        client = mavutil.mavtcp(f"127.0.0.1:{port}", source_system=1, source_component=1)
        try:
            for i in range(30):
                client.mav.heartbeat_send(MAV.MAV_TYPE_FIXED_WING, MAV.MAV_AUTOPILOT_PX4, 0, 0, 0)
                client.mav.highres_imu_send(int((100 + i * 0.02) * 1e6), 1.0, 0.0, -9.8, 0, 0, 0, 0, 0, 0, 1013.0, 0, 0, 25.0, 0x3F)
            assert Collector(src).at_least(30)
            assert src.stats().link_state == "up"
        finally:
            client.port.shutdown(socket.SHUT_RDWR)
            client.close()
        assert wait_for(lambda: src.stats().link_drops == 1, TIMEOUT_S)
        assert src.stats().link_state == "waiting for a TCP client"  # still listening


def test_a_tcp_link_that_drops_is_counted_and_reopened_when_the_autopilot_is_back():
    port = _free_tcp_port()
    peer = AutopilotPeer(port, kind="px4", transport="tcpin", motion=sustained_surge(2.0))
    src = MavlinkSource(f"tcp:127.0.0.1:{port}", reassert_s=0.5, reopen_s=0.1)
    try:
        got = Collector(src)
        assert got.at_least(5), src.stats()
        peer.close()  # the autopilot goes away
        assert wait_for(lambda: src.stats().link_state.startswith("down"), TIMEOUT_S)
        st = src.stats()
        assert st.link_drops == 1 and st.link_reopens == 0
        from app.sources import as_source

        assert "link down: reopening every 0.1 s (1 drops)" in as_source(src).status().detail  # the status panel's line
        got.samples.clear()
        src.drain()
        peer = AutopilotPeer(port, kind="px4", transport="tcpin", motion=sustained_surge(2.0))  # and comes back
        assert got.at_least(5), src.stats()
        st = src.stats()
        assert st.link_state == "up" and st.link_drops == 1 and st.link_reopens == 1
    finally:
        src.close()
        peer.close()


def test_a_dropped_link_is_counted_and_shown_down_at_once(monkeypatch):
    # a reader of the stats between the two (the dashboard, a test) never sees a drop on a link "up"
    import aircraft.mavlink.receiver as receiver

    seen = []
    real_warning = receiver.log.warning

    def warning(msg, *args):
        if "went away" in str(args[1:2]):
            seen.append(src.stats())  # the drop is logged after it is counted
        real_warning(msg, *args)

    monkeypatch.setattr(receiver.log, "warning", warning)
    peer = AutopilotPeer(0, kind="ardupilot", transport="pty", honour_requests=True)
    try:
        src = MavlinkSource(peer.device, baud=57600, reassert_s=0.5, reopen_s=60.0)
        try:
            assert Collector(src).at_least(5), src.stats()
            peer.close()
            assert wait_for(lambda: bool(seen), TIMEOUT_S), src.stats()
            assert seen[0].link_drops == 1 and seen[0].link_state.startswith("down"), seen[0]
        finally:
            src.close()
    finally:
        peer.close()


def test_a_serial_device_streams_over_a_pseudo_terminal_and_a_hang_up_is_counted():
    peer = AutopilotPeer(0, kind="ardupilot", transport="pty", honour_requests=True)
    try:
        src = MavlinkSource(peer.device, baud=57600, reassert_s=0.5, reopen_s=0.1)
        try:
            assert src.spec.baud == 57600 and src.local_address is None
            assert Collector(src).at_least(5), src.stats()
            assert src.stats().autopilot == "ardupilot" and peer.heartbeats_from_gcs >= 1
            peer.close()  # the autopilot's end hangs up: the device goes away
            assert wait_for(lambda: src.stats().link_drops >= 1, TIMEOUT_S), src.stats()
            assert src.stats().link_state.startswith("down")
        finally:
            src.close()
    finally:
        peer.close()
