"""What the GUI sends stays inside what the command line allowed: recordings in one folder, by a
plain name, never overwriting; log replays only from the --log-dir folder. Driven through a real
WebSocket client sending the messages the browser sends (GuiUpdateMessage)."""

from __future__ import annotations

import asyncio
import io
import time
from pathlib import Path

import pytest

from app.dashboard import Dashboard, default_source_choices
from app.bus import StartRecording, recording_path
from app.runtime import LiveRuntime
from app.sources import IteratorSource, LogReplay
from app.loop import LoopMonitor
from cueing.params import DEFAULT_PARAMS
from cueing.types import MotionSample


def _samples():
    return [MotionSample(k / 30, (1.0, 0.0, -9.80665), (0.1, 0.0, 0.0)) for k in range(300)]


class _Browser:
    """A WebSocket client with the dashboard's own Origin and token, sending GUI edits as the page does."""

    def __init__(self, dash: Dashboard) -> None:
        self.dash = dash

    def send(self, *edits: tuple[object, object]) -> None:
        import msgspec.msgpack
        import viser
        from websockets.asyncio.client import connect

        d = self.dash

        async def go() -> None:
            async with connect(f"ws://127.0.0.1:{d.port}/{d.token}", subprotocols=[f"viser-v{viser.__version__}"],
                               origin=f"http://127.0.0.1:{d.port}", open_timeout=10) as ws:
                await ws.recv()
                # a page counts as connected once it reports its camera, as the browser does first
                await ws.send(msgspec.msgpack.encode({
                    "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [3.0, 0.0, 2.0], "fov": 1.0,
                    "image_height": 600, "image_width": 800, "near": 0.01, "far": 1000.0, "look_at": [0.0, 0.0, 0.0],
                    "up_direction": [0.0, 0.0, 1.0]}))
                deadline = time.monotonic() + 10
                while not d.server.get_clients():  # registered on its own task: wait, or a click would be dropped
                    assert time.monotonic() < deadline, "the client never counted as connected"
                    await asyncio.sleep(0.01)
                for handle, value in edits:
                    await ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": {"value": value}}))
                await asyncio.sleep(0.3)  # let the server read them before the socket closes

        asyncio.run(go())


def _run_until(rt: LiveRuntime, done, start: int = 0, timeout_s: float = 20.0) -> int:
    """Tick until ``done()`` (the GUI callbacks run on viser's threads; a source builds on a helper)."""
    n, deadline = start, time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, f"the command never arrived (last error: {rt.last_error!r})"
        rt.step(n)
        n += 1
        time.sleep(0.01)
    return n


@pytest.fixture
def setup(tmp_path):
    rec, logs, outside = tmp_path / "rec", tmp_path / "logs", tmp_path / "outside"
    for d in (rec, logs, outside):
        d.mkdir()
    rt = LiveRuntime(lambda: IteratorSource(_samples(), name="synthetic"), DEFAULT_PARAMS, record_dir=rec, log_dir=logs)
    dash = Dashboard(rt, LoopMonitor(), port=0, out=io.StringIO(), choices=default_source_choices(), start_refresh=False)
    yield rt, dash, _Browser(dash), rec, logs, outside
    dash.close()
    rt.close()


def test_a_recording_from_the_gui_goes_into_the_record_folder_by_name(setup):
    rt, dash, browser, rec, _, _ = setup
    browser.send((dash.controls["record_name"], "flight-1"), (dash.controls["record"], True))
    _run_until(rt, lambda: rt.recorder is not None)
    assert rt.recorder.path == rec / "flight-1.csv" and (rec / "flight-1.csv").exists()


@pytest.mark.parametrize("name", ["../escape.csv", "/tmp/abs.csv", "sub/x.csv", "..", "a\\b.csv", " "])
def test_a_recording_name_that_would_leave_the_folder_is_refused(setup, name):
    rt, dash, browser, rec, _, _ = setup
    before = set(rec.parent.rglob("*"))
    browser.send((dash.controls["record_name"], name), (dash.controls["record"], True))
    _run_until(rt, lambda: rt.last_error != "" or rt.recorder is not None)
    if name.strip():
        assert rt.recorder is None and "not recording" in rt.last_error
    else:  # the GUI falls back to its default name for an empty field
        assert rt.recorder is not None and rt.recorder.path.parent == rec
    assert {p for p in rec.parent.rglob("*")} - before <= {rec / "polarstar-record.csv"}


def test_a_recording_never_overwrites_an_existing_file(setup):
    rt, dash, browser, rec, _, _ = setup
    (rec / "keep.csv").write_text("precious\n")
    browser.send((dash.controls["record_name"], "keep.csv"), (dash.controls["record"], True))
    _run_until(rt, lambda: rt.last_error != "")
    assert rt.recorder is None and "never overwrites" in rt.last_error
    assert (rec / "keep.csv").read_text() == "precious\n"


def test_a_log_under_the_log_folder_replays_and_one_outside_is_refused_without_saying_if_it_exists(setup):
    rt, dash, browser, _, logs, outside = setup
    rows = "".join(f"{k / 30:.4f},0.1,0,0,1.0,0,-9.80665\n" for k in range(60))
    for where in (logs / "good.csv", outside / "secret.csv"):
        where.write_text("t,p,q,r,fx,fy,fz\n" + rows)
    errors = []
    for path in (str(outside / "secret.csv"), str(outside / "missing.csv"), "../outside/secret.csv", "../outside/missing.csv"):
        rt.last_error = ""
        browser.send((dash.controls["log_path"], path), (dash.controls["replay"], True))
        _run_until(rt, lambda: rt.last_error != "")
        errors.append(rt.last_error.split("failed: ", 1)[-1].replace(path, "<path>"))  # the label echoes the name typed
    assert all("not a file in the log folder" in e for e in errors), errors
    assert errors[0] == errors[1] and errors[2] == errors[3]  # an outside file that exists reads like one that does not
    gen = rt.generation
    browser.send((dash.controls["log_path"], "good.csv"), (dash.controls["replay"], True))
    _run_until(rt, lambda: rt.generation != gen)
    assert rt.source.name == "log good.csv"


def test_without_a_log_folder_the_gui_has_no_log_field_and_the_runtime_refuses_log_replays(tmp_path):
    rt = LiveRuntime(lambda: IteratorSource(_samples(), name="synthetic"), DEFAULT_PARAMS, record_dir=tmp_path)
    dash = Dashboard(rt, LoopMonitor(), port=0, out=io.StringIO(), choices=default_source_choices(), start_refresh=False)
    try:
        assert "log_path" not in dash.controls
        from app.bus import SwitchSource

        rt.post(SwitchSource(LogReplay(str(tmp_path / "x.csv")), "log"))  # as a forged message would
        _run_until(rt, lambda: rt.last_error != "")
        assert "log replay from the dashboard is off" in rt.last_error
    finally:
        dash.close()
        rt.close()


def test_recording_path_accepts_plain_names_only():
    assert recording_path("/r", "a") == Path("/r/a.csv")
    assert recording_path("/r", "b.CSV") == Path("/r/b.CSV")
    for bad in ("", "..", ".", "x/y", "/abs", "a\\b", "a\x00b"):
        with pytest.raises(ValueError):
            recording_path("/r", bad)


def test_the_command_line_output_is_still_any_path(tmp_path):
    target = tmp_path / "deep" / "run.csv"
    target.parent.mkdir()
    rt = LiveRuntime(lambda: IteratorSource(_samples(), name="synthetic"), DEFAULT_PARAMS, record_csv=target)
    rt.post(StartRecording(str(tmp_path / "other.csv"), confined=False))
    rt.step(0)
    rt.close()
    assert target.exists() and (tmp_path / "other.csv").exists()
