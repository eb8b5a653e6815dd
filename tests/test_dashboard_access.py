"""Who may drive the dashboard: only its own page (Origin), holding this run's token."""

from __future__ import annotations

import asyncio
import io
import urllib.error
import urllib.request

import pytest

from app.dashboard import Dashboard, SourceChoices
from app.dashboard.access import AccessPolicy, own_origins
from app.runtime import LiveRuntime
from app.sources import IteratorSource
from app.loop import LoopMonitor
from cueing.params import DEFAULT_PARAMS
from cueing.types import MotionSample


def _samples():
    return [MotionSample(k / 30, (1.0, 0.0, -9.80665), (0.1, 0.0, 0.0)) for k in range(30)]


@pytest.fixture
def dash():
    rt = LiveRuntime(lambda: IteratorSource(_samples(), name="synthetic"), DEFAULT_PARAMS)
    d = Dashboard(rt, LoopMonitor(), port=0, out=io.StringIO(), choices=SourceChoices(), start_refresh=False)
    yield d
    d.close()
    rt.close()


def _handshake(port: int, path: str, origin: str | None) -> int:
    """HTTP status of a WebSocket handshake with viser's subprotocol (101 when accepted)."""
    import viser
    from websockets.asyncio.client import connect
    from websockets.exceptions import InvalidStatus

    headers = {"Origin": origin} if origin is not None else {}

    async def go() -> int:
        try:
            async with connect(f"ws://127.0.0.1:{port}{path}", subprotocols=[f"viser-v{viser.__version__}"],
                               additional_headers=headers, origin=None, open_timeout=10) as ws:
                await ws.recv()  # the scene starts to arrive: this client would drive the dashboard
                return 101
        except InvalidStatus as exc:
            return exc.response.status_code

    return asyncio.run(go())


def test_cross_origin_websocket_is_refused(dash):
    assert _handshake(dash.port, f"/{dash.token}", "http://evil.example") == 403
    assert _handshake(dash.port, f"/{dash.token}", f"http://evil.example:{dash.port}") == 403  # DNS rebinding
    assert _handshake(dash.port, f"/{dash.token}", None) == 403
    assert dash.access.refused == 3


def test_the_own_origin_with_the_token_is_accepted_and_without_the_token_refused(dash):
    for origin in (f"http://127.0.0.1:{dash.port}", f"http://localhost:{dash.port}"):
        assert _handshake(dash.port, f"/{dash.token}", origin) == 101
    assert _handshake(dash.port, "/", f"http://127.0.0.1:{dash.port}") == 403
    assert _handshake(dash.port, "/" + "x" * len(dash.token), f"http://127.0.0.1:{dash.port}") == 403
    assert _handshake(dash.port, f"/{dash.token}", "http://127.0.0.1:1") == 403  # another port's page


def test_the_page_is_served_at_the_printed_url_and_not_without_the_token(dash):
    assert dash.url == f"http://127.0.0.1:{dash.port}/{dash.token}/"
    with urllib.request.urlopen(dash.url, timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read(2000).lower()
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(f"http://127.0.0.1:{dash.port}/", timeout=10)
    assert err.value.code == 403 and b"printed in the terminal" in err.value.read()


def test_the_guard_is_removed_after_start_and_other_servers_are_untouched(dash):
    import websockets.asyncio.server as ws_server

    assert ws_server.serve.__module__ == "websockets.asyncio.server"


def test_own_origins_name_loopback_and_the_host_given():
    assert own_origins("127.0.0.1", 8080) == {"http://127.0.0.1:8080", "http://localhost:8080"}
    assert "http://10.1.2.3:8081" in own_origins("10.1.2.3", 8081)
    assert "http://[::1]:8080" in own_origins("::1", 8080)
    assert own_origins("0.0.0.0", 8080) == {"http://127.0.0.1:8080", "http://localhost:8080"}


def test_a_dashboard_without_a_token_still_checks_the_origin():
    policy = AccessPolicy("127.0.0.1", None)
    ws = {"Upgrade": "websocket", "Origin": "http://evil.example"}
    assert policy.decide("/", ws, 8080)[0] is not None
    assert policy.decide("/", {**ws, "Origin": "http://127.0.0.1:8080"}, 8080) == (None, "/")
