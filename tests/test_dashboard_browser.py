"""The dashboard in a real browser: headless Debian chromium shows a live run, every plot group drawing.

Each check waits for what it looks for, up to a deadline on the wall clock (a real browser has no
fake clock): a slow, shared machine passes, and a dashboard that never draws fails at the deadline
with what it showed last. Waiting never widens what passes: a chart with no x window, no width or
no series pixels when the deadline comes is a failure.

Skipped when chromium is absent, except under CI (environment variable ``CI`` set): then it fails.

``POLARSTAR_SCREENSHOT=path.png`` makes the rig owner's walk-through save its view of the default
run there (the README's picture, docs/img/dashboard.png, is made so).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import socket
import threading
import time
from typing import Callable, TypeVar

import numpy as np
import pytest

from app.run import RunConfig, run_live
from app.sources import IteratorSource
from cueing.params import DEFAULT_PARAMS
from cueing.types import MotionSample

CHROMIUM = "/usr/bin/chromium"
#: how long a page may take to show what a check waits for (it takes about a second on an idle
#: machine; the 2-core machine these run on is shared with other work)
DEADLINE_S = 30.0
_BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]

T = TypeVar("T")


def _wait_for(look: Callable[[], T], wrong: Callable[[T], list[str]], deadline_s: float = DEADLINE_S, every_s: float = 0.25) -> tuple[T, list[str], float]:
    """Look until nothing is wrong or the deadline passes: ``(last look, what was wrong with it, seconds
    waited)``. The last look is always judged, so a page that is right only after the deadline fails."""
    start = time.monotonic()
    while True:
        seen = look()
        bad = wrong(seen)
        waited = time.monotonic() - start
        if not bad or waited >= deadline_s:
            return seen, bad, waited
        time.sleep(every_s)

pytestmark = pytest.mark.browser


def _need_chromium() -> str:
    path = CHROMIUM if os.path.exists(CHROMIUM) else shutil.which("chromium")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is required under CI (apt-get install chromium)")
        pytest.skip("chromium is not installed")
    return path


def _manoeuvring_aircraft():
    """An endless 30 Hz feed: a banked circle with surge and sway, enough to move every cab axis."""
    i = 0
    while True:
        t = i / 30.0
        i += 1
        yield MotionSample(
            t,
            (2.5 * math.sin(0.8 * t), 2.0 * math.sin(0.5 * t), -9.80665),
            (0.4 * math.sin(1.1 * t), 0.15 * math.sin(0.7 * t), 0.12),
            attitude_rad=(0.12 * t, 0.1, 0.5 * math.sin(0.4 * t)),  # yaw, pitch, roll
            position_ned_m=(400.0 * math.sin(0.12 * t), 400.0 * (1.0 - math.cos(0.12 * t)), -300.0),
        )


class _UrlCatcher:
    def __init__(self) -> None:
        self.url: str | None = None
        self.seen = threading.Event()
        self.text: list[str] = []

    def write(self, s: str) -> int:
        self.text.append(s)
        if "dashboard at " in s:
            self.url = s.split("dashboard at ", 1)[1].split()[0]
            self.seen.set()
        return len(s)

    def flush(self) -> None:
        pass


def _live_dashboard(duration_s: float):
    """A live run of the manoeuvring aircraft with the dashboard, on its own thread: ``(catcher,
    stop, result, thread)``; the URL reaches ``catcher``, ``stop`` ends the run, and ``result`` gets
    its ``stats`` or the ``error`` it ended with (which also wakes a waiter on ``catcher.seen``)."""
    catcher = _UrlCatcher()
    stop = threading.Event()
    result: dict = {}

    def run() -> None:
        try:
            result["stats"] = run_live(lambda: IteratorSource(_manoeuvring_aircraft(), name="synthetic"), DEFAULT_PARAMS, RunConfig(view=True, port=0, duration_s=duration_s), stop_event=stop, out=catcher)
        except BaseException as exc:  # reported by the test
            result["error"] = exc
            catcher.seen.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return catcher, stop, result, thread


def _listening_addresses(port: int) -> list[str]:
    """Local addresses in LISTEN state on ``port`` (from /proc/net/tcp and tcp6)."""
    found = []
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(name) as f:
                lines = f.readlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            local, state = parts[1], parts[3]
            addr_hex, port_hex = local.rsplit(":", 1)
            if state == "0A" and int(port_hex, 16) == port:
                if len(addr_hex) == 8:
                    found.append(socket.inet_ntop(socket.AF_INET, bytes.fromhex(addr_hex)[::-1]))
                else:
                    raw = bytes.fromhex(addr_hex)
                    found.append(socket.inet_ntop(socket.AF_INET6, b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))))
    return found


def _near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 40) -> int:
    return int(np.count_nonzero(np.all(np.abs(img.astype(int) - np.array(rgb)) <= tol, axis=-1)))


def _rendered(shot) -> dict[str, bool]:
    """What the screenshot shows: the page, the 3D rig and the plots (by their colours)."""
    import matplotlib.image

    img = matplotlib.image.imread(str(shot))[..., :3]
    img = (img * 255).round().astype(np.uint8) if img.dtype != np.uint8 else img
    h, w, _ = img.shape
    split = int(0.65 * w)
    canvas, panel = img[:, :split], img[:, split:]
    return {
        "the whole window": (h, w) == (800, 1280),
        "a page with structure": bool(canvas.std() > 10 and panel.std() > 10),
        "the gimbal ring (orange)": _near(canvas, (200, 120, 40)) > 300,
        "the turntable (blue)": _near(canvas, (60, 110, 170)) > 300,
        "the pilot's head (red)": _near(canvas, (220, 40, 40), tol=50) > 50,
        "reference curves (blue) in the plots": _near(panel, (31, 119, 180), tol=30) > 200,
        "cab curves (orange) in the plots": _near(panel, (255, 127, 14), tol=30) > 200,
    }


def test_the_dashboard_renders_the_rig_and_the_plots_and_listens_on_loopback_only(tmp_path):
    chromium = _need_chromium()
    catcher, stop, result, thread = _live_dashboard(duration_s=120.0)
    try:
        assert catcher.seen.wait(30), "the dashboard did not start"
        assert "error" not in result, result.get("error")
        url = catcher.url
        assert url.startswith("http://127.0.0.1:")
        port = int(url.split("/")[2].rsplit(":", 1)[1])

        # listening on 127.0.0.1 only
        addrs = _listening_addresses(port)
        assert addrs == ["127.0.0.1"], addrs
        others = set()
        try:
            others = {ai[4][0] for ai in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)} - {"127.0.0.1"}
        except socket.gaierror:
            pass
        for addr in others:
            with socket.socket() as s:
                s.settimeout(2)
                assert s.connect_ex((addr, port)) != 0, f"reachable on {addr}"

        # The page builds its scene from the websocket after it loads and fades the charts in: look
        # (screenshot and charts) until the rig and the plots show, up to the deadline.
        from playwright.sync_api import sync_playwright

        shot = tmp_path / "dashboard.png"
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=_BROWSER_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(url)

                def look() -> tuple[dict[str, bool], list[str]]:
                    page.screenshot(path=str(shot))
                    charts = page.evaluate(_CHARTS_JS, [[list(c) for c in _SERIES_RGB], None])
                    return _rendered(shot), _drawing(charts, _GROUP_TITLES["Cues"])

                _, wrong, waited = _wait_for(look, lambda seen: [w for w, ok in seen[0].items() if not ok] + seen[1], deadline_s=2 * DEADLINE_S)
            finally:
                browser.close()
        keep = os.environ.get("POLARSTAR_KEEP_SCREENSHOT")
        if keep:
            shutil.copy(shot, keep)
    finally:
        stop.set()
        thread.join(timeout=30)
    assert not thread.is_alive()
    assert "error" not in result, result.get("error")
    assert not wrong, f"not rendered after {waited:.0f} s: {'; '.join(wrong)}"
    stats = result["stats"]
    assert stats.frames > 0 and stats.url == url


# -- every plot group, in turn and back, through Playwright driving the same chromium ---------

#: the series colours of the plots (app/dashboard/plots.py); the grey bound lines are not series data
_SERIES_RGB = ((0x1F, 0x77, 0xB4), (0xFF, 0x7F, 0x0E), (0x2C, 0xA0, 0x2C), (0xD6, 0x27, 0x28), (0x94, 0x67, 0xBD))

_CHARTS_JS = """([rgbs, mark]) => {
  const reg = (window.__viserTestpoints || {}).uplots || {};
  return Object.values(reg).filter((v) => v.chart.root.isConnected).map((v) => {
    const c = v.chart, x = c.data[0], b = c.bbox;
    const px = b.width > 0 && b.height > 0 ? c.ctx.getImageData(b.left, b.top, b.width, b.height).data : [];
    let series = 0;
    for (let i = 0; i < px.length; i += 8) {
      for (const [r, g, b] of rgbs) {
        if (Math.abs(px[i] - r) < 30 && Math.abs(px[i + 1] - g) < 30 && Math.abs(px[i + 2] - b) < 30) { series++; break; }
      }
    }
    // fresh: the chart holds data it was sent after the last look that marked it
    const fresh = x.__polarstarMark === undefined;
    if (mark) x.__polarstarMark = mark;
    let digest = 0;
    for (let s = 1; s < c.data.length; s++) {
      const y = c.data[s];
      for (let i = 0; i < y.length; i++) if (Number.isFinite(y[i])) digest += y[i] * (1 + (i % 7)) * s;
    }
    return {title: c.root.querySelector('.u-title')?.textContent || '', n: x.length, x_last: x.length ? x[x.length - 1] : null,
            scale_min: c.scales.x.min, scale_max: c.scales.x.max, width: c.width, series_px: series, fresh, digest};
  });
}"""

#: the time of the newest sample, as the heading above the charts says it
_NEWEST_JS = """() => { const m = document.body.innerText.match(/newest sample t = (-?[0-9.]+) s/); return m ? parseFloat(m[1]) : null; }"""
#: the charts' fixed x window (app/dashboard/plots.py: seconds before the newest sample)
_WINDOW = (-10.0, 0.0)

#: the groups' plot titles (a prefix of each)
_GROUP_TITLES = {
    "Cues": ("f_x", "f_y", "p (deg/s)", "q (deg/s)", "r (deg/s)"),
    "Error": ("error cab - reference, f", "error cab - reference, rates"),
    "Cab": ("cab yaw", "cab pitch", "cab roll"),
    "Motors": ("motor angles", "motor speeds"),
    "Limits": ("what held each axis",),
}


def _drawing(charts: list[dict], titles: tuple[str, ...]) -> list[str]:
    """What is wrong with the charts of a group (empty when each draws its current window)."""
    wrong = []
    for want in titles:
        mine = [c for c in charts if c["title"].startswith(want)]
        if len(mine) != 1:
            wrong.append(f"{want}: {len(mine)} charts mounted")
            continue
        c = mine[0]
        if c["n"] < 2 or c["width"] <= 0:
            wrong.append(f"{want}: no data or no width ({c})")
        elif not (c["scale_min"] is not None and c["scale_max"] is not None and c["scale_min"] <= c["x_last"] <= c["scale_max"] + 1e-6
                  and abs(c["scale_min"] - _WINDOW[0]) < 1e-6 and abs(c["scale_max"] - _WINDOW[1]) < 1e-6):
            wrong.append(f"{want}: x window {c['scale_min']}..{c['scale_max']}, not the fixed {_WINDOW[0]:g}..{_WINDOW[1]:g} showing the data up to {c['x_last']}")
        elif c["series_px"] < 25:
            wrong.append(f"{want}: the canvas holds no series pixels ({c['series_px']})")
    return wrong


def test_every_plot_group_draws_live_data_whatever_the_order_of_visits(tmp_path):
    chromium = _need_chromium()
    from playwright.sync_api import sync_playwright

    catcher, stop, result, thread = _live_dashboard(duration_s=240.0)
    visits = ("Cues", "Cab", "Motors", "Limits", "Error", "Cues", "Cab", "Limits", "Error")
    report = []
    try:
        assert catcher.seen.wait(30), "the dashboard did not start"
        assert "error" not in result, result.get("error")
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=_BROWSER_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(catcher.url)
                page.get_by_role("button", name="Cues", exact=True).wait_for(timeout=30_000)
                page.wait_for_timeout(3000)  # a few seconds of history
                for i, group in enumerate(visits):
                    try:
                        page.get_by_role("button", name=group, exact=True).click(timeout=60_000)
                    except Exception:
                        page.screenshot(path=str(tmp_path / f"visit-{i}-{group}-click-failed.png"))
                        raise
                    def look(mark: str | None = None) -> list[dict]:
                        return page.evaluate(_CHARTS_JS, [[list(c) for c in _SERIES_RGB], mark])

                    def wrong_with(charts: list[dict]) -> list[str]:
                        others = [c["title"] for c in charts if not any(c["title"].startswith(t) for t in _GROUP_TITLES[group])]
                        return _drawing(charts, _GROUP_TITLES[group]) + ([f"charts of other groups still mounted: {others}"] if others else [])

                    charts, wrong, waited = _wait_for(look, wrong_with)
                    page.screenshot(path=str(tmp_path / f"visit-{i}-{group}.png"))
                    assert not wrong, f"visit {i} ({group}) after {waited:.1f} s: {'; '.join(wrong)}"
                    # Live: with x fixed at "seconds before the newest sample" the newest x is always 0,
                    # so what shows the chart is live is that it keeps being sent new data (a fresh
                    # array, other values), drawn in the same fixed window, and the heading's newest
                    # time grows. A chart stuck or no longer fed fails one of these.
                    first_t = page.evaluate(_NEWEST_JS)
                    first = {c["title"]: c["digest"] for c in look(mark=f"visit-{i}")}
                    constant = group == "Limits"  # the KKT cases may all stay 1 (free) for a whole window

                    def not_live(now: tuple[float | None, list[dict]]) -> list[str]:
                        t_now, charts = now
                        bad = [] if (first_t is not None and t_now is not None and t_now > first_t) else [f"newest time {first_t} -> {t_now}"]
                        bad += [f"{c['title']}: no new data" for c in charts if not c["fresh"]]
                        if not constant and all(c["digest"] == first.get(c["title"]) for c in charts):  # one cab axis may stay at 0
                            bad.append("no chart of the group shows other values")
                        return bad + _drawing(charts, _GROUP_TITLES[group])

                    later, stuck, _ = _wait_for(lambda: (page.evaluate(_NEWEST_JS), look()), not_live)
                    assert not stuck, f"visit {i} ({group}): not live: {'; '.join(stuck)}"
                    report.append((group, waited))
            finally:
                browser.close()
        keep = os.environ.get("POLARSTAR_KEEP_SCREENSHOT_DIR")
        if keep:
            shutil.copytree(tmp_path, keep, dirs_exist_ok=True)
    finally:
        stop.set()
        thread.join(timeout=30)
    assert "error" not in result, result.get("error")
    assert [g for g, _ in report] == list(visits)


# -- a rig owner's first minutes: the default run, every tab and control, in plain words ---------

_LEGENDS_JS = """() => Array.from(document.querySelectorAll('.u-legend')).filter((e) => e.isConnected && e.offsetParent !== null).map((e) => e.innerText)"""
_NUMBER_BOXES_JS = """() => Array.from(document.querySelectorAll('input')).filter((e) => e.offsetParent !== null).map((e) => e.value)"""


_CLICK_JS = """([selector, name]) => {
  const shown = (e) => (e.tagName === "INPUT" ? (e.type === "checkbox" ? "checkbox" : e.value) : e.textContent).trim();
  const hits = Array.from(document.querySelectorAll(selector)).filter((e) => (e.offsetParent !== null || e.type === "checkbox") && shown(e) === name);
  if (!hits.length) return false;
  const e = hits[hits.length - 1];  // the innermost: a label or a title inside its clickable row
  for (const type of ["pointerdown", "mousedown", "pointerup", "mouseup"]) e.dispatchEvent(new MouseEvent(type, {bubbles: true, cancelable: true, view: window}));
  if (e.focus) e.focus();
  e.click();
  return true;
}"""


_FIND_JS = _CLICK_JS.split("  const e = ")[0] + "  return true;\n}"


def _click(page, name: str, selector: str = "button") -> None:
    """Click what a person sees named ``name`` (a button, or with ``selector="*"`` a label or a
    folder's title). Found and clicked by a script polled from here, not by Playwright's own
    locators: those wait on the page's animation frames, which the 3D view drawn by software WebGL
    (headless, no GPU) on a busy machine can hold back for tens of seconds."""
    _, wrong, waited = _wait_for(lambda: page.evaluate(_CLICK_JS, [selector, name]), lambda ok: [] if ok else [f"no {name!r} to click"])
    assert not wrong, f"after {waited:.0f} s: {wrong[0]}"


def _text(page) -> str:
    return page.evaluate("() => document.body.innerText")


def _wait_text(page, *wanted: str, absent: tuple[str, ...] = (), deadline_s: float = DEADLINE_S) -> str:
    text, wrong, waited = _wait_for(lambda: _text(page), lambda t: [f"no {w!r}" for w in wanted if w not in t] + [f"still {a!r}" for a in absent if a in t],
                                    deadline_s=deadline_s)
    assert not wrong, f"after {waited:.0f} s: {'; '.join(wrong)}; the page said:\n{text[:1500]}"
    return text


def test_a_rig_owner_flies_the_default_run_and_clicks_through_every_tab_and_control(tmp_path):
    """The default ``polarstar fly`` (the tour, looping) as a person meets it: the status in words,
    each plot group drawing with named motors and legends without placeholders, the details, pause,
    the cueing controls (the limits view is offered for ROMA only), a recording, Stop."""
    chromium = _need_chromium()
    from playwright.sync_api import sync_playwright

    from app.commands.common import DEFAULT_ALGORITHM, DEFAULT_PREVIEW_S
    from app.commands.fly import make_source_factory
    from app.dashboard.plots import MOTOR_NAMES

    factory = make_source_factory(None, live_view=True)  # what `polarstar fly` flies
    params = DEFAULT_PARAMS.replace(algorithm=DEFAULT_ALGORITHM, mpc_preview_s=DEFAULT_PREVIEW_S)  # as it runs it
    catcher, stop, result = _UrlCatcher(), threading.Event(), {}

    def run() -> None:
        try:
            result["stats"] = run_live(factory, params, RunConfig(view=True, port=0, record_dir=tmp_path, source_label=factory().description),
                                       stop_event=stop, out=catcher)
        except BaseException as exc:  # reported by the test
            result["error"] = exc
            catcher.seen.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    shot = tmp_path / "dashboard.png"
    try:
        assert catcher.seen.wait(60), "the dashboard did not start"
        assert "error" not in result, result.get("error")
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=_BROWSER_ARGS + ["--disable-quic"])  # playwright: a fresh profile each launch
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(catcher.url)
                text = _wait_text(page, "Flight", "flying tour", "Timing", "Rig")
                assert any(w in text for w in ("on time", "busy:", "falling behind")), text[:800]
                for jargon in ("STALE", "KKT", "overruns", "--"):
                    assert jargon not in text.split("Source")[0], f"{jargon!r} in the status: {text[:800]}"
                # viser's notice that WebGL runs in software (headless, no GPU) is not the dashboard's
                page.add_style_tag(content=".mantine-Notifications-root, .mantine-Notification-root { display: none !important; }")

                def look(group: str) -> list[dict]:
                    charts = page.evaluate(_CHARTS_JS, [[list(c) for c in _SERIES_RGB], None])
                    return charts

                def visit(group: str) -> None:
                    _click(page, group)
                    _, wrong, waited = _wait_for(lambda: look(group), lambda charts: _drawing(charts, _GROUP_TITLES[group]), deadline_s=3 * DEADLINE_S)
                    assert not wrong, f"{group} after {waited:.0f} s: {'; '.join(wrong)}"
                    legends = page.evaluate(_LEGENDS_JS)
                    assert legends and not any("--" in legend for legend in legends), (group, legends)
                    if group == "Motors":
                        _wait_text(page, *MOTOR_NAMES, "spins the cab", "tilts the cab")
                        assert all(all(name in legend for name in MOTOR_NAMES) for legend in legends), legends
                    if group == "Limits":
                        _wait_text(page, "Right now:")
                    if group == "Error":
                        assert any("e f_x" in legend for legend in legends), legends
                        _wait_text(page, "RMS over the window")

                for group in ("Error", "Cab", "Motors", "Cues"):  # ("Limits": ROMA's, offered below)
                    visit(group)
                _wait_text(page, "plots: Cues")
                page.wait_for_timeout(1500)  # a fresh window drawn before the picture
                page.screenshot(path=str(shot))

                _click(page, "Details", "*")
                _wait_text(page, "Loop", "jitter p99", "samples")

                _click(page, "checkbox", "input[type=checkbox]")  # the one box: pause
                _wait_text(page, "paused: the cab holds still")
                _click(page, "checkbox", "input[type=checkbox]")
                _wait_text(page, "flying tour", absent=("paused:",))

                _click(page, "Cueing", "*")
                _wait_text(page, "pitch bound (deg)")
                boxes = [b for b in page.evaluate(_NUMBER_BOXES_JS) if re.fullmatch(r"-?[0-9]+\.[0-9]+", b)]
                long = [b for b in boxes if len(b.split(".")[-1]) > 3]
                assert boxes and not long, f"number boxes with more digits than their unit needs: {long or boxes}"
                assert not page.evaluate(_FIND_JS, ["button", "Limits"])  # not for the MPC
                current = params.algorithm
                for algorithm, limits in (("classical", False), ("roma", True)):
                    _click(page, current, "input, [role=combobox]")  # the algorithm box shows the current one
                    _click(page, algorithm, "[role=option], option")
                    current = algorithm
                    _, wrong, _ = _wait_for(lambda: page.evaluate(_FIND_JS, ["button", "Limits"]) == limits,
                                            lambda ok: [] if ok else [f"Limits offered: {not limits} for {algorithm}"])
                    assert not wrong, wrong
                visit("Limits")  # ROMA's KKT cases, drawing live

                _click(page, "Start recording")
                _wait_for(lambda: (tmp_path / "polarstar-record.csv").exists(), lambda ok: [] if ok else ["no recording"])
                _click(page, "Stop recording")
                _click(page, "Reset")
                _wait_text(page, "flying tour")
                _click(page, "Stop")
                thread.join(timeout=2 * DEADLINE_S)
            finally:
                browser.close()
    finally:
        stop.set()
        thread.join(timeout=30)
    assert "error" not in result, result.get("error")
    assert not thread.is_alive()
    assert (tmp_path / "polarstar-record.csv").exists()
    keep = os.environ.get("POLARSTAR_SCREENSHOT")
    if keep:
        shutil.copy(shot, keep)
