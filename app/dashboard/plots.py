"""The dashboard's live plots: a bounded history of finished frames and the uPlot charts over it.

:class:`PlotHistory` keeps the last ``window_s`` of frames, decimated to ``rate_hz`` (a ring of
numpy columns: fixed memory). :class:`PlotPanel` draws it with viser's uPlot:

- reference vs cab cues at the pilot's head: f_x, f_y (m/s^2), p, q, r (deg/s);
- the error vector of the paper's eqs. (1)-(5), per cue, ``cab - reference`` (and its RMS over the window);
- cab angles against their bounds (deg); motor angles (deg) and speeds (deg/s);
- for ROMA only, what held each cab axis (its KKT case: 1 free, 2 at the angle bound, 3 at the
  rate bound).

The motors are named by what they drive (:data:`MOTOR_NAMES`). Legends list the series without the
values under the cursor (uPlot's live legend shows ``--`` until a pointer hovers a chart).

One group of charts is shown at a time (a row of buttons picks it); see :class:`PlotPanel` for why
the others are unmounted rather than hidden in tabs. The x axis is "seconds before the newest
sample" (``t - t_newest``, fixed at ``[-window_s, 0]``); the newest sample's time is in the
heading above the charts.
"""

from __future__ import annotations

import math

import numpy as np

from cueing.columns import CAB_ANGLE_COLUMNS, CAB_F_COLUMNS, CAB_OMEGA_COLUMNS, REF_F_COLUMNS, REF_OMEGA_COLUMNS, row_of_frame
from cueing.types import CueFrame

DEG = 180.0 / math.pi

#: the five cues of eq. (2), with how they are shown
CUES = (("fx", "f_x (m/s^2)", 1.0), ("fy", "f_y (m/s^2)", 1.0), ("p", "p (deg/s)", DEG), ("q", "q (deg/s)", DEG), ("r", "r (deg/s)", DEG))

#: the history's columns taken from each frame: cue CSV columns, filled through the one column
#: table (``cueing.columns``)
FRAME_COLUMNS: tuple[str, ...] = (
    "t",
    *REF_F_COLUMNS[:2], *REF_OMEGA_COLUMNS,
    *CAB_F_COLUMNS[:2], *CAB_OMEGA_COLUMNS,
    *CAB_ANGLE_COLUMNS,
    "m1", "m2", "m3", "m1_speed", "m2_speed", "m3_speed",
    "case_yaw", "case_pitch", "case_roll",
)  # fmt: skip
#: the perceived error per cue: not a frame field, computed by the view (vestibular models)
PERCEIVED_COLUMNS: tuple[str, ...] = tuple(f"perr_{cue}" for cue, _, _ in CUES)
#: history columns
COLUMNS = FRAME_COLUMNS + PERCEIVED_COLUMNS
_IDX = {c: i for i, c in enumerate(COLUMNS)}
_frame_row = row_of_frame(FRAME_COLUMNS)
_NO_PERCEIVED = [math.nan] * len(PERCEIVED_COLUMNS)


def frame_row(frame: CueFrame, perceived_error: dict | None = None) -> list[float]:
    """One history row: the frame's columns, then the perceived error (NaN when not given)."""
    pe = [perceived_error[cue] for cue, _, _ in CUES] if perceived_error else _NO_PERCEIVED
    return _frame_row(frame) + pe


class PlotHistory:
    """The last ``window_s`` of frames at ``rate_hz`` (decimated by frame time), fixed memory."""

    def __init__(self, window_s: float = 10.0, rate_hz: float = 25.0) -> None:
        if not (window_s > 0 and rate_hz > 0):
            raise ValueError(f"window_s and rate_hz must be > 0, got {window_s!r}, {rate_hz!r}")
        self.capacity = max(2, int(round(window_s * rate_hz)))
        self.dt_s = 1.0 / rate_hz
        self._data = np.full((self.capacity, len(COLUMNS)), np.nan)
        self._n = 0
        self._last_t: float | None = None
        self.version = 0  # bumps whenever the content changes (views redraw only then)

    def clear(self) -> None:
        self._n = 0
        self._last_t = None
        self.version += 1

    def append(self, frame: CueFrame, perceived_error: dict | None = None) -> bool:
        """Add a frame if at least one plot period after the last one kept; a frame earlier than the
        last one (a reset) restarts the history. True when kept. ``perceived_error``: the
        perceived cab-minus-aircraft error of this frame (``cueing.evaluation.metrics.perceived_error_step``)."""
        t = frame.t_s
        if self._last_t is not None:
            if t < self._last_t:
                self.clear()
            elif t < self._last_t + self.dt_s - 1e-9:
                return False
        self._data[self._n % self.capacity] = frame_row(frame, perceived_error)
        self._n += 1
        self._last_t = t
        self.version += 1
        return True

    def __len__(self) -> int:
        return min(self._n, self.capacity)

    def column(self, name: str) -> np.ndarray:
        """One column, oldest first (a copy)."""
        j = _IDX[name]
        if self._n <= self.capacity:
            return self._data[: self._n, j].copy()
        i = self._n % self.capacity
        return np.concatenate([self._data[i:, j], self._data[:i, j]])

    def error(self, cue: str, perceived: bool = False) -> np.ndarray:
        """``cab - reference`` for one cue over the window, raw or as the pilot perceives it
        (vestibular models; NaN where not computed)."""
        if perceived:
            return self.column(f"perr_{cue}")
        return self.column(f"cab_{cue}") - self.column(f"ref_{cue}")

    def error_rms(self, perceived: bool = False) -> dict[str, float]:
        """RMS over the window of the error per cue (SI: m/s^2, rad/s)."""
        out = {}
        for cue, _, _ in CUES:
            e = self.error(cue, perceived)
            e = e[np.isfinite(e)]
            out[cue] = float(np.sqrt(np.mean(e * e))) if e.size else 0.0
        return out


_BLUE, _ORANGE, _GREEN, _RED, _PURPLE, _GREY = "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#999999"
_AXIS_COLOURS = (_BLUE, _ORANGE, _GREEN, _RED, _PURPLE)


def _series(label: str, colour: str, width: float = 1.5, dash: bool = False) -> dict:
    s = {"label": label, "stroke": colour, "width": width}
    if dash:
        s["dash"] = [6, 4]
    return s


#: the plot groups, in the order of their buttons ("Limits": ROMA's KKT cases, shown for ROMA only)
GROUPS = ("Cues", "Error", "Cab", "Motors", "Limits")
#: the groups with a meaning for each algorithm (the others have no KKT cases)
GROUPS_OF = {"roma": GROUPS}

#: the motors by what they drive (kinematics.polarstar, A.8): m1 = alpha' + gamma' turns the cab
#: about its own axis, m2 = alpha' sets the direction the cab tilts to, m3 = alpha' + beta' tilts it
MOTOR_NAMES = ("m1 spin (yaw)", "m2 tilt direction", "m3 tilt")
MOTORS_IN_WORDS = (
    "**m1** spins the cab about its own axis (yaw) · **m2** turns the tilt's direction (azimuth) · "
    "**m3** tilts the cab. Angles are continuous: a full turn adds 360°."
)

#: what limited an axis (``CueFrame.limit_active``), in words
LIMIT_WORDS = {"angle": "at its angle bound", "rate": "at its speed bound", "accel": "at its acceleration bound",
               "brake": "braking to stay inside its bound", "awf": "held by the anti-windup filter",
               "azimuth": "kept on the tilt line the azimuth motor reaches", "recover": "coming back inside its bound"}


def limits_in_words(limit_active: tuple[str, str, str]) -> str:
    """The platform limits shaping the command now, per axis, as a sentence."""
    held = [f"{axis} {LIMIT_WORDS.get(k, k)}" for axis, k in zip(("yaw", "pitch", "roll"), limit_active) if k]
    return "Right now: " + ("; ".join(held) if held else "no axis is at a limit") + "."


def groups_for(algorithm: str) -> tuple[str, ...]:
    """The plot groups shown for ``algorithm``."""
    return GROUPS_OF.get(algorithm, tuple(g for g in GROUPS if g != "Limits"))


class PlotPanel:
    """The uPlot charts in groups, one group shown at a time; :meth:`update` redraws the shown one.

    The x axis. Every chart's x is ``t - t_newest`` in seconds (0 is the newest sample, -10 the
    oldest of a 10 s window) on an x scale fixed at ``[-window_s, 0]``. viser's chart client keeps
    the x window a user zoomed to, relative to the data's span, and re-applies it on every data
    update; a chart that mounted hidden or at zero width came out of uPlot with a degenerate
    window of a second or so, which that zoom keeping then kept for good (empty axes stuck in
    the past). The client skips its zoom keeping for an x scale whose range is given as a fixed
    pair (it turns it into ``auto: false``, pins it when the chart is made and resets to it on a
    double click), so with this axis nothing the client remembers can pin the window; a user's
    drag-zoom still holds until a double click. The newest sample's time is written in the
    heading (:attr:`heading`); after a run ends the charts keep showing its last window.

    Why not viser's tabs, and only one group mounted. viser's client keeps a tab's charts mounted
    (and redrawn) while the tab is hidden. The charts of the groups not shown are *not mounted*
    (``visible = False``, which unmounts them in the client) and are sent nothing; a group picked
    with the button row is sent its current window, then mounted. The shown group is sent only
    when its history has new rows: less traffic, less work for the browser.
    """

    def __init__(self, gui, height_px: int = 150, window_s: float = 10.0, algorithm: str = "roma") -> None:
        if not window_s > 0:
            raise ValueError(f"window_s must be > 0, got {window_s!r}")
        self.gui = gui
        self.window_s = float(window_s)
        # A chart is made with two points spanning the window and no values (add_uplot needs data).
        blank = lambda n: (np.array([-self.window_s, 0.0]),) + (np.full(2, np.nan),) * (n - 1)  # noqa: E731

        x = {"label": "s before the newest sample"}
        x_scale = {"time": False, "auto": False, "range": [-self.window_s, 0.0]}
        scales = {"x": x_scale}
        self.plots: dict[str, object] = {}
        self.members: dict[str, list] = {g: [] for g in GROUPS}
        self.group_of: dict[str, str] = {}  # chart name -> its group
        self.shown = GROUPS[0]
        self.wanted = GROUPS[0]
        self.newest_t_s: float | None = None  # the newest sample drawn (in the heading)
        self._drawn: tuple | None = None  # (history version, group, bounds, error kind) last sent
        self.algorithm = algorithm
        self.picker = gui.add_button_group("plots", groups_for(algorithm))
        self.heading = gui.add_markdown(self._heading_text())

        @self.picker.on_click
        def _(_ev) -> None:  # viser's thread: only say what is wanted; the refresh thread applies it
            self.show(self.picker.value)

        def chart(n: int, series: tuple, **options):
            # padding: room above the top tick label and right of the last x label (uPlot's auto
            # padding clips them); legend without live values (no "--" until a pointer hovers)
            return gui.add_uplot(blank(n), series, **options, height=height_px, padding=(14, 14, 0, 0), legend={"live": False})

        def add(group: str, name: str | None, handle):
            self.members[group].append(handle)
            if name is not None:
                self.plots[name] = handle
                self.group_of[name] = group
            handle.visible = group == self.shown
            return handle

        for cue, title, _ in CUES:
            add("Cues", cue, chart(
                3, (x, _series("reference", _BLUE), _series("cab", _ORANGE)),
                title=f"{title} at the head", scales=scales,
            ))
        self.error_kind = add("Error", None, gui.add_dropdown(
            "error shown", ("raw", "perceived"), initial_value="raw",
            hint="perceived: through the vestibular models (canals, otoliths; docs/perception.md)",
        ))
        add("Error", "error_f", chart(
            3, (x, _series("e f_x", _BLUE), _series("e f_y", _ORANGE)),
            title="error cab - reference, f (m/s^2)", scales=scales,
        ))
        add("Error", "error_w", chart(
            4, (x, _series("e p", _GREEN), _series("e q", _RED), _series("e r", _PURPLE)),
            title="error cab - reference, rates (deg/s)", scales=scales,
        ))
        self.rms = add("Error", None, gui.add_markdown(""))
        for axis in ("yaw", "pitch", "roll"):
            add("Cab", axis, chart(
                4,
                (x, _series(f"{axis} (deg)", _BLUE), _series("+bound", _GREY, 1.0, True), _series("-bound", _GREY, 1.0, True)),
                title=f"cab {axis} vs bound (deg)", scales=scales,
            ))
        add("Motors", None, gui.add_markdown(MOTORS_IN_WORDS))
        motors = tuple(_series(name, colour) for name, colour in zip(MOTOR_NAMES, (_BLUE, _ORANGE, _GREEN)))
        add("Motors", "motors", chart(4, (x, *motors), title="motor angles (deg, continuous)", scales=scales))
        add("Motors", "speeds", chart(4, (x, *motors), title="motor speeds (deg/s)", scales=scales))
        add("Limits", "kkt", chart(
            4, (x, _series("yaw", _BLUE), _series("pitch", _ORANGE), _series("roll", _GREEN)),
            title="what held each axis: 1 free, 2 angle bound, 3 speed bound",
            scales={"x": x_scale, "y": {"auto": False, "range": [0.5, 3.5]}},
        ))
        self.limits = add("Limits", None, gui.add_markdown(limits_in_words(("", "", ""))))

    def _heading_text(self) -> str:
        newest = "no samples yet" if self.newest_t_s is None else f"newest sample t = {self.newest_t_s:.2f} s"
        return f"plots: **{self.shown}** · {newest} · x in s before it"

    def show(self, group: str) -> None:
        """Ask for ``group`` to be shown (any thread); the next :meth:`update` switches."""
        if group in groups_for(self.algorithm):
            self.wanted = group

    def set_algorithm(self, algorithm: str) -> None:
        """Offer the groups that mean something for ``algorithm`` (the refresh thread); a group no
        longer offered gives way to the first."""
        if algorithm == self.algorithm:
            return
        self.algorithm = algorithm
        groups = groups_for(algorithm)
        self.picker.options = groups
        if self.wanted not in groups:
            self.wanted = groups[0]

    def update(self, h: PlotHistory, bounds_rad: tuple[float, float, float]) -> bool:
        """Redraw the shown group if anything it draws changed (switching groups first, when asked).
        True when something was sent."""
        group = self.wanted
        kind = self.error_kind.value
        key = (h.version, group, tuple(bounds_rad), kind)
        if key == self._drawn:
            return False
        switching = group != self.shown
        if switching:
            for handle in self.members[self.shown]:
                handle.visible = False
        if len(h) >= 2:
            self._draw(group, h, bounds_rad, kind == "perceived")
        if switching:  # its data first, then mounted: it never shows the window of its last visit
            for handle in self.members[group]:
                handle.visible = True
            self.shown = group
        self.newest_t_s = float(h.column("t")[-1]) if len(h) else None
        heading = self._heading_text()
        if heading != self.heading.content:
            self.heading.content = heading
        self._drawn = key
        return True

    def _draw(self, group: str, h: PlotHistory, bounds_rad, perceived: bool) -> None:
        t = h.column("t")
        t = t - t[-1]  # seconds before the newest sample: the fixed x axis
        f32 = np.float32
        col = lambda name, k=1.0: (h.column(name) * k).astype(f32)  # noqa: E731
        if group == "Cues":
            for cue, _, k in CUES:
                self.plots[cue].data = (t, col(f"ref_{cue}", k), col(f"cab_{cue}", k))
        elif group == "Error":
            err = {cue: h.error(cue, perceived) * k for cue, _, k in CUES}
            self.plots["error_f"].data = (t, err["fx"].astype(f32), err["fy"].astype(f32))
            self.plots["error_w"].data = (t, err["p"].astype(f32), err["q"].astype(f32), err["r"].astype(f32))
            rms = h.error_rms(perceived)
            self.rms.content = (
                ("Perceived error, RMS over the window: " if perceived else "RMS over the window (eq. 2): ")
                + f"f_x {rms['fx']:.3f}, f_y {rms['fy']:.3f} m/s²; "
                + f"p {rms['p'] * DEG:.2f}, q {rms['q'] * DEG:.2f}, r {rms['r'] * DEG:.2f} deg/s"
            )
        elif group == "Cab":
            ones = np.ones_like(t, dtype=f32)
            for axis, b in zip(("yaw", "pitch", "roll"), bounds_rad):
                self.plots[axis].data = (t, col(axis, DEG), ones * f32(b * DEG), ones * f32(-b * DEG))
        elif group == "Motors":
            self.plots["motors"].data = (t, col("m1", DEG), col("m2", DEG), col("m3", DEG))
            self.plots["speeds"].data = (t, col("m1_speed", DEG), col("m2_speed", DEG), col("m3_speed", DEG))
        elif group == "Limits":
            self.plots["kkt"].data = (t, col("case_yaw"), col("case_pitch"), col("case_roll"))
