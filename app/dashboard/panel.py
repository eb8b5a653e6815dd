"""The viser dashboard: 3D rig and aircraft, live plots, controls and status, in the browser.

``run_dashboard(runtime, monitor, host="127.0.0.1", port=8080)`` serves it and returns a
:class:`Dashboard`. It binds 127.0.0.1 unless told otherwise (viser's own default is 0.0.0.0);
when the port asked for is busy viser silently takes the next free one: that is detected and said.

Threads. The dashboard never touches the pipeline: it *reads* finished frames from the runtime's
:class:`~app.bus.FrameBus` on its own refresh thread (40 Hz by default, decoupled from the 100 Hz
loop) and *posts* commands (parameters, pause, reset, source, recording) to the runtime's mailbox
from viser's callback threads; the loop applies them at a tick boundary.
"""

from __future__ import annotations

import contextlib
import functools
import io
import logging
import math
import os
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from aircraft.rates import RateMeter
from cueing.params import ALGORITHMS

from ..bus import (
    MonitorView,
    Reset,
    RuntimeView,
    SetPaused,
    SourceFactory,
    StartRecording,
    StopRecording,
    StopRun,
    SwitchSource,
    UpdateParams,
)
from ..loop import LoopMonitor, WaitClock, run_loop
from ..sources import LogReplay
from .drives import drives_text
from .plots import PlotHistory, PlotPanel, limits_in_words
from .scene import SceneView
from .status import StatusInputs, rows_html, status_rows

R = math.radians

#: live-tunable parameters: (field, label, min, max, step, shown-unit -> SI factor)
TUNABLES: tuple[tuple[str, str, float, float, float, float], ...] = (
    ("pitch_bound_rad", "pitch bound (deg)", 1, 60, 0.5, R(1)),
    ("roll_bound_rad", "roll bound (deg)", 1, 60, 0.5, R(1)),
    ("yaw_bound_rad", "yaw bound (deg)", 1, 180, 1, R(1)),
    ("pitch_rate_bound_radps", "pitch rate bound (deg/s)", 1, 360, 1, R(1)),
    ("roll_rate_bound_radps", "roll rate bound (deg/s)", 1, 360, 1, R(1)),
    ("yaw_rate_bound_radps", "yaw rate bound (deg/s)", 1, 360, 1, R(1)),
    ("pitch_accel_bound_radps2", "pitch accel bound (deg/s²)", 10, 3600, 10, R(1)),
    ("roll_accel_bound_radps2", "roll accel bound (deg/s²)", 10, 3600, 10, R(1)),
    ("yaw_accel_bound_radps2", "yaw accel bound (deg/s²)", 10, 3600, 10, R(1)),
    ("tilt_scale", "tilt scale ks", 0.0, 1.0, 0.01, 1.0),
    ("onset_gain_kp", "onset gain Kp", 0.0, 500.0, 1.0, 1.0),
    ("onset_decay_ke", "onset decay Ke", 0.0, 50.0, 0.1, 1.0),
    ("tilt_rate_limit_radps", "tilt rate limit (deg/s)", 0.1, 30, 0.1, R(1)),
    ("sf_highpass_radps", "f high-pass (rad/s)", 0.05, 20.0, 0.05, 1.0),
    ("tilt_lowpass_radps", "tilt low-pass (rad/s)", 0.05, 20.0, 0.05, 1.0),
    ("yaw_indifference_radps", "yaw indifference (deg/s)", 0.1, 20, 0.1, R(1)),
)


def shown_value(value: float, step: float) -> float:
    """``value`` rounded to one digit finer than ``step``: a bound of 30 deg held in radians comes
    back as 29.999999999999996 deg, which a number box would show as ``30.0000000``."""
    digits = 0
    while step != round(step, digits) and digits < 6:
        digits += 1
    return round(float(value), digits + 1)


def slider_range(lo: float, hi: float, value: float) -> tuple[float, float]:
    """A slider's range, widened to hold the current value (a TOML file may set any valid value)."""
    return (min(lo, value), max(hi, value))


@dataclass
class SourceChoices:
    """What the Source controls can build. Each builder returns a source factory (no I/O yet)."""

    manoeuvres: list[str] = field(default_factory=list)
    default_manoeuvre: str | None = None
    manoeuvre: Callable[[str], SourceFactory] | None = None
    mavlink: Callable[[str], SourceFactory] | None = None
    log: Callable[[str, float], SourceFactory] | None = None
    default_mavlink_url: str = "udpin:127.0.0.1:14550"


def link_factory(mavlink_factory: Callable[[str], SourceFactory], text: str) -> SourceFactory:
    """The factory for a link typed into the source field: ``flightgear:``/``xplane:``
    (:mod:`aircraft.simlinks`) or else MAVLink. Only parsed later, by the runtime's policy check."""
    from aircraft.simlinks import is_sim_link
    from aircraft.simlinks.receiver import SimLinkFactory

    return SimLinkFactory(text) if is_sim_link(text) else mavlink_factory(text)


def default_source_choices() -> SourceChoices:
    """Manoeuvres (aircraft.manoeuvres), MAVLink (aircraft.mavlink), logs (aircraft.logs), when present.

    The factories are ``functools.partial`` of module-level functions: picklable, so a dashboard
    in its own process can hand them to the loop's process.
    """
    choices = SourceChoices()
    try:
        from aircraft import manoeuvres as mv

        choices.manoeuvres = list(mv.MANOEUVRES)
        choices.default_manoeuvre = getattr(mv, "DEFAULT_PROGRAMME", None) or getattr(mv, "DEFAULT_MANOEUVRE", None)
        # a repeating programme picked in the dashboard flies over and over, as from the command line
        choices.manoeuvre = lambda name: functools.partial(mv.make_manoeuvre_source, name, loop=mv.MANOEUVRES[name].repeats)
    except Exception:  # noqa: BLE001 - a missing module only hides a control
        pass
    try:
        from aircraft.mavlink.receiver import MavlinkFactory

        # the typed text is only parsed (never handed to pymavlink's guessing); the runtime checks
        # the link against its policy (loopback listening only, unless the command line allowed more)
        choices.mavlink = functools.partial(link_factory, MavlinkFactory)
    except Exception:  # noqa: BLE001
        pass
    try:
        import aircraft.logs  # noqa: F401

        choices.log = LogReplay  # a name under the loop's --log-dir, checked by the runtime
    except Exception:  # noqa: BLE001
        pass
    return choices


class _DropHandshakeNoise(logging.Filter):
    """A browser (or a port probe) closing a connection before its HTTP request is not an error."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "opening handshake failed" not in record.getMessage()


def _check_host(host: str, port: int) -> None:
    """Refuse a host that cannot be bound, before viser retries it on 1000 ports."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ValueError(f"dashboard host {host!r} cannot be resolved: {exc}") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((addr[0], 0))
        except OSError as exc:
            raise ValueError(f"dashboard host {host!r} is not an address of this machine: {exc}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"dashboard port must be in 0..65535, got {port}")


class Dashboard:
    """A running dashboard. ``url``; ``refresh_hz()`` measured; ``close()`` stops it."""

    def __init__(
        self,
        runtime: RuntimeView,
        monitor: MonitorView,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        refresh_hz: float = 40.0,
        window_s: float = 10.0,
        plot_rate_hz: float = 25.0,
        plot_send_hz: float = 12.5,
        choices: SourceChoices | None = None,
        start_refresh: bool = True,
        token: bool | str = True,
        out=sys.stdout,
    ) -> None:
        """``plot_send_hz``: how often at most the shown charts are sent (the history itself is kept at
        ``plot_rate_hz``). ``token``: True (default) draws a fresh per-run secret the page and its WebSocket must
        carry (``app.dashboard.access``); a string uses that one; False serves without (the Origin
        check stays)."""
        from .access import new_token

        _check_host(host, port)
        for name in ("websockets.server", "websockets"):
            lg = logging.getLogger(name)
            if not any(isinstance(f, _DropHandshakeNoise) for f in lg.filters):
                lg.addFilter(_DropHandshakeNoise())
        self.runtime = runtime
        self.monitor = monitor
        self.refresh_period_s = 1.0 / refresh_hz
        self.out = out
        self.token = (new_token() if token is True else token) or None
        self._serve(host, port, out)
        self.choices = choices if choices is not None else default_source_choices()
        self.history = PlotHistory(window_s, plot_rate_hz)
        self.plot_send_period_ns = round(1e9 / plot_send_hz) if plot_send_hz > 0 else 0
        self._plots_sent_ns: int | None = None
        self._vestibular = None  # designed on first use, for the run's dt
        self._perceived = None
        self.trail: deque = deque(maxlen=int(window_s * 3 * 5))  # 30 s of path at 5 Hz
        self._trail_last_t: float | None = None
        self._trail_version = 0  # bumps when the trail changes; the scene redraws it only then
        self._trail_drawn = -1
        self._seq = 0
        self._generation = runtime.generation
        self._refreshes = RateMeter(64, per_second=1e9)
        self.refresh_count = 0
        self.refreshes_skipped = 0
        self._started_ns: int | None = None
        self.refresh_errors = 0
        self.last_refresh_error = ""
        gui = self.server.gui
        gui.configure_theme(control_width="large", show_logo=False, show_share_button=False)
        gui.main_panel.dock_right()
        self.scene = SceneView(self.server, runtime.params.head_offset_m)
        self.status_html = gui.add_html(rows_html([]))
        self.fly_again = gui.add_button("Fly again", visible=False, hint="fly the same source again from the start")

        @self.fly_again.on_click
        def _(_ev) -> None:
            self.runtime.post(Reset())

        with gui.add_folder("Details", expand_by_default=False):
            self.status_md = gui.add_markdown("starting...")
        self.plots = PlotPanel(gui, window_s=window_s, algorithm=runtime.params.algorithm)
        self._build_controls(gui)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="polarstar-dashboard", daemon=True)
        if start_refresh:  # tests call refresh() themselves
            self._thread.start()

    def _serve(self, host: str, port: int, out) -> None:
        """Start viser's server behind the access policy (the Origin check, the token) and print the
        URL to open (the next free port when ``port`` is busy; a warning when on all interfaces)."""
        import viser

        from .access import AccessPolicy, guarded_serve

        self.access = AccessPolicy(host, self.token)
        # viser prints a banner with the bare URL, which the token makes a 403: the URL line below
        # is the one to open, so the banner is swallowed
        with guarded_serve(self.access) as guarded, contextlib.redirect_stdout(io.StringIO()):
            self.server = viser.ViserServer(host=host, port=port, label="polarstar", verbose=False)
        if not guarded:  # viser no longer starts its server through websockets' serve: never run unguarded
            self.server.stop()
            raise RuntimeError("the dashboard's Origin check could not be installed (viser changed how it serves)")
        self.host = host
        self.port = self.server.get_port()
        self.port_asked = port
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else ("[" + host + "]" if ":" in host else host)
        self.base_url = f"http://{shown}:{self.port}"
        self.url = f"{self.base_url}/{self.token}/" if self.token else self.base_url
        if port not in (0, self.port):
            print(f"polarstar: port {port} is busy; the dashboard moved to port {self.port}", file=out)
        if host in ("0.0.0.0", "::"):
            print(f"polarstar: the dashboard listens on ALL interfaces ({host}): anyone on the network can drive it", file=out)
        print(f"polarstar: dashboard at {self.url}", file=out, flush=True)

    # -- controls (callbacks run on viser's thread pool: they only post) -------------------
    def _build_controls(self, gui) -> None:
        rt = self.runtime
        self.controls: dict[str, object] = {}
        ch = self.choices
        with gui.add_folder("Source"):
            self.source_text = gui.add_markdown(f"now: **{rt.source_label or rt.source.name}**")
            if ch.manoeuvre is not None and ch.manoeuvres:
                dd = gui.add_dropdown("manoeuvre", ch.manoeuvres, initial_value=ch.default_manoeuvre if ch.default_manoeuvre in ch.manoeuvres else ch.manoeuvres[0])
                fly = gui.add_button("Fly manoeuvre (JSBSim)")

                @fly.on_click
                def _(_ev) -> None:
                    rt.post(SwitchSource(ch.manoeuvre(dd.value), f"manoeuvre {dd.value}"))

            if ch.mavlink is not None:
                url = gui.add_text("MAVLink URL", ch.default_mavlink_url, hint="a MAVLink link, flightgear:[HOST:]PORT or xplane:HOST[:PORT]")
                connect = gui.add_button("Connect MAVLink")

                @connect.on_click
                def _(_ev) -> None:
                    rt.post(SwitchSource(ch.mavlink(url.value.strip()), f"MAVLink {url.value.strip()}"))

            if ch.log is not None and getattr(rt, "log_dir", None) is not None:
                path = self.controls["log_path"] = gui.add_text("log file", "", hint=f"a log under {rt.log_dir} (--log-dir)")
                speed = gui.add_number("replay speed", 1.0, min=0.1, max=10.0, step=0.1)
                replay = self.controls["replay"] = gui.add_button("Replay log")

                @replay.on_click
                def _(_ev) -> None:
                    p = path.value.strip()
                    if p:
                        rt.post(SwitchSource(ch.log(p, float(speed.value)), f"log {os.path.basename(p)} x{float(speed.value):g}"))

        with gui.add_folder("Run"):
            pause = self.controls["pause"] = gui.add_checkbox("pause", rt.paused)

            @pause.on_update
            def _(_ev) -> None:
                rt.post(SetPaused(bool(pause.value)))

            reset = gui.add_button("Reset")

            @reset.on_click
            def _(_ev) -> None:
                rt.post(Reset())

            end = self.controls["stop_run"] = gui.add_button("Stop", hint="end the run: the cab is parked at home, then the rig is stopped")

            @end.on_click
            def _(_ev) -> None:
                rt.post(StopRun())

            rec_path = self.controls["record_name"] = gui.add_text("record to CSV", "polarstar-record.csv", hint=f"a file name in {rt.record_dir} (--record-dir); an existing file is never overwritten")
            rec = self.controls["record"] = gui.add_button("Start recording")
            stop = gui.add_button("Stop recording")

            @rec.on_click
            def _(_ev) -> None:
                rt.post(StartRecording(rec_path.value.strip() or "polarstar-record.csv"))

            @stop.on_click
            def _(_ev) -> None:
                rt.post(StopRecording())

        with gui.add_folder("Cueing", expand_by_default=False):
            algo = self.controls["algorithm"] = gui.add_dropdown("algorithm", ALGORITHMS, initial_value=rt.params.algorithm)

            @algo.on_update
            def _(_ev) -> None:
                rt.post(UpdateParams({"algorithm": algo.value}))

            for name, label, lo, hi, step, k in TUNABLES:
                value = shown_value(getattr(rt.params, name) / k, step)
                lo, hi = slider_range(lo, hi, value)
                slider = self.controls[name] = gui.add_slider(label, min=lo, max=hi, step=step, initial_value=float(value))

                def _cb(_ev, name=name, k=k, slider=slider) -> None:
                    rt.post(UpdateParams({name: float(slider.value) * k}))

                slider.on_update(_cb)

    # -- refresh thread ---------------------------------------------------------------------
    def _run(self) -> None:
        """Refresh on absolute deadlines (``app.loop.run_loop``, like the 10 ms loop): a late refresh
        skips whole periods."""
        monitor = LoopMonitor(recent=64)

        def tick(n: int, deadline_ns: int) -> None:
            if self._started_ns is None:
                self._started_ns = deadline_ns
            self.refreshes_skipped = monitor.missed_ticks
            try:
                self.refresh(full_status=(n % 6 == 0))
            except Exception as exc:  # a browser vanishing mid-update must not end the view
                self.refresh_errors += 1
                self.last_refresh_error = f"{type(exc).__name__}: {exc}"

        run_loop(WaitClock(self._stop), round(self.refresh_period_s * 1e9), tick, lambda n: self._stop.is_set(), monitor=monitor)

    def _perceived_error(self, frame) -> dict:
        """Perceived cab-minus-aircraft error of this frame: both through the vestibular models,
        stepped on every frame (the models' dynamics need the 10 ms grid, not the plot rate)."""
        from cueing.evaluation.metrics import perceived_error_initial_state, perceived_error_step
        from cueing.evaluation.perception import design_vestibular

        dt = self.runtime.params.dt_s
        if self._vestibular is None or self._vestibular.dt_s != dt:
            self._vestibular = design_vestibular(dt)
            self._perceived = None
        if self._perceived is None:
            self._perceived = perceived_error_initial_state(self._vestibular, frame)
        self._perceived, err = perceived_error_step(self._vestibular, self._perceived, frame)
        return err

    def refresh(self, full_status: bool = True) -> None:
        """Take the new frames, move the scene, redraw the plots (and the status text)."""
        rt = self.runtime
        new = rt.bus.since(self._seq)
        if new:
            self._seq = new[-1][0].seq
        for info, frame in new:
            if info.generation != self._generation:
                self._generation = info.generation
                self.history.clear()
                self._perceived = None
                self.trail.clear()
                self._trail_last_t = None
                self._trail_version += 1
            if info.paused:
                continue
            self.history.append(frame, self._perceived_error(frame))
            ac = frame.aircraft
            if ac is not None and ac.position_ned_m is not None and (self._trail_last_t is None or frame.t_s >= self._trail_last_t + 0.2 or frame.t_s < self._trail_last_t):
                self.trail.append(ac.position_ned_m)
                self._trail_last_t = frame.t_s
                self._trail_version += 1
        latest = rt.bus.latest
        if latest is not None:
            frame = latest[1]
            att = frame.aircraft.attitude_rad if frame.aircraft is not None else None
            trail_changed = self._trail_drawn != self._trail_version
            self._trail_drawn = self._trail_version
            self.scene.update(frame.motors_rad, att, np.array(self.trail) if trail_changed and len(self.trail) >= 2 else None)
            now_ns = time.monotonic_ns()
            due = self._plots_sent_ns is None or now_ns - self._plots_sent_ns >= self.plot_send_period_ns or self.plots.wanted != self.plots.shown
            if due and self.plots.update(self.history, rt.params.angle_bounds_rad):
                self._plots_sent_ns = now_ns  # the charts redraw at most plot_send_hz: each push costs the browser a redraw
            self.plots.set_algorithm(rt.params.algorithm)
            if self.plots.shown == "Limits":
                limits = limits_in_words(frame.limit_active)
                if limits != self.plots.limits.content:
                    self.plots.limits.content = limits
        if full_status:
            self.status_md.content = self.status_text()
            self.show_status()
        self.refresh_count += 1
        self._refreshes.add(time.monotonic_ns())

    def mean_refresh_hz(self) -> float:
        """Refreshes per second since the refresh thread started."""
        if self._started_ns is None:
            return 0.0
        dt = (time.monotonic_ns() - self._started_ns) / 1e9
        return self.refresh_count / dt if dt > 0 else 0.0

    def refresh_hz(self) -> float:
        """Recent refresh rate (the last 64 refreshes)."""
        return self._refreshes.rate_hz()

    def status_rows(self):
        """The status in plain words (:mod:`app.dashboard.status`), one row per topic."""
        rt = self.runtime
        return status_rows(StatusInputs(rt.status(), self.monitor.recent(), 1.0 / rt.params.dt_s))

    def show_status(self) -> None:
        """Send the plain-words status (only when it changed) and show *Fly again* after a flight."""
        text = rows_html(self.status_rows())
        if text != self.status_html.content:
            self.status_html.content = text
        finished = bool(self.runtime.status().source.finished)
        if self.fly_again.visible != finished:
            self.fly_again.visible = finished

    def status_text(self) -> str:
        """The numbers behind the status (the *Details* folder), as markdown."""
        rt = self.runtime
        st = rt.status()
        lp = self.monitor.stats()
        recent = self.monitor.recent()
        src = st.source
        stale = " · **feed lost: cab easing home**" if st.stale and not src.finished and src.samples else ""
        finished = " · flight over" if src.finished else ""
        lines = [
            f"**Loop** {recent['rate_hz']:.1f} Hz · jitter p99 {recent['jitter_p99_ms']:.2f} ms (max {recent['jitter_max_ms']:.2f}; "
            f"whole run p99 {lp.jitter_p99_ns / 1e6:.2f}, max {lp.jitter_max_ns / 1e6:.2f}) · overruns {lp.overruns} ({lp.missed_ticks} ticks missed)",
            f"**Source** {st.source_label or src.name} · {src.rate_hz:.1f} Hz · {src.samples} samples · {src.rejected} rejected{finished}{stale}"
            + (f" · {src.detail}" if src.detail else "")
            + (f" · playout delay {rt.bus.latest[1].playout_delay_s * 1e3:.0f} ms" if rt.bus.latest is not None else "")
            + (f" · latency budget {st.latency_s * 1e3:.0f} ms: **cab {st.latency_s * 1e3:.0f} ms late**, that much preview" if getattr(st, "latency_s", 0.0) else "")
            + (f" · {st.sources_refused} source switches refused" if getattr(st, "sources_refused", 0) else ""),
            f"**Run** t = {st.t_s:.2f} s · {st.params.algorithm}" + (" · **PAUSED**" if st.paused else "")
            + (drives_text(rt.bus.latest[1]) if rt.bus.latest is not None else "")
            + (f" · recording {st.recording} ({st.csv_rows} rows)" if st.recording else "")
            + "".join(f" · {o.name} {o.detail}, {o.written} sent, {o.errors} errors" for o in st.outputs),
            f"**View** {self.refresh_hz():.1f} Hz refresh" + (f" · {self.refresh_errors} refresh errors ({self.last_refresh_error})" if self.refresh_errors else ""),
        ]
        if st.last_error:
            lines.append(f"**Error** {st.last_error}")
        self.source_text.content = f"now: **{st.source_label or src.name}**"
        return "  \n".join(lines)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        try:
            self.server.stop()
        except Exception:  # noqa: BLE001 - already stopped
            pass


def run_dashboard(runtime: RuntimeView, monitor: MonitorView, *, host: str = "127.0.0.1", port: int = 8080, out=sys.stdout, **options) -> Dashboard:
    """Serve the dashboard for a runtime (see :class:`Dashboard` for the options) and print its URL."""
    return Dashboard(runtime, monitor, host=host, port=port, out=out, **options)
