"""JSBSim in-process: an aircraft flown by a pilot function, sampled as :class:`MotionSample`.

JSBSim steps at its own rate (120 Hz); the source emits samples at ``sample_rate_hz`` (30 Hz by
default), stamped with sim time. Feet, knots and JSBSim's property names end here: everything that
leaves this module is SI, body FRD.

Two ways to drive it:

- ``source.advance_to(t_s)``: step the model until sim time ``t_s`` and return the samples due by
  then (the real-time loop calls this tick by tick with its own clock mapped to sim time);
- ``for sample in source``: fly as fast as possible to the end (offline runs, tests, benchmarks).

A model that diverges (NaN, absurd values, JSBSim refusing to step) does not raise: the source stops
emitting, sets :attr:`JSBSimSource.diverged` with the reason, and the cueing fades the cab home on
the stale feed.

JSBSim is kept out of the working directory: output goes to a private temporary folder (deleted on
:meth:`JSBSimSource.close`), and input sockets are disabled, before any model is loaded.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import weakref
from dataclasses import dataclass
from typing import Iterator, Protocol

import jsbsim

from aircraft.autopilot import ControlCommands, FlightState
from cueing.types import MotionSample

FT_TO_M = 0.3048
KT_TO_MPS = 1852.0 / 3600.0
EARTH_RADIUS_M = 6378137.0


class JSBSimError(RuntimeError):
    """JSBSim could not set up the requested flight (unknown aircraft, bad script...)."""


class TrimError(JSBSimError):
    """The model did not trim for the requested condition."""


@dataclass(frozen=True, slots=True)
class FlightConditions:
    """Initial conditions of a flight, SI units.

    - ``altitude_m``: above sea level (ignored ``on_ground``).
    - ``airspeed_mps``: calibrated airspeed (ignored ``on_ground``: the aircraft starts at rest).
    - ``heading_rad``: true heading; ``flight_path_rad``: climb angle of the trim (0 = level).
    - ``latitude_rad`` / ``longitude_rad``: where on the (sea-level) Earth.
    - ``on_ground``: start at rest on the runway (ground trim) instead of in the air.
    - ``trim``: trim the model (level / ground); when False the model starts untrimmed.
    """

    altitude_m: float = 3000.0 * FT_TO_M
    airspeed_mps: float = 100.0 * KT_TO_MPS
    heading_rad: float = 0.0
    flight_path_rad: float = 0.0
    latitude_rad: float = 0.0
    longitude_rad: float = 0.0
    on_ground: bool = False
    trim: bool = True

    def __post_init__(self) -> None:
        for name in ("altitude_m", "airspeed_mps", "heading_rad", "flight_path_rad", "latitude_rad", "longitude_rad"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"FlightConditions.{name} must be a finite number, got {v!r}")
        if not self.on_ground:
            if not 0.0 < self.airspeed_mps < 1000.0:
                raise ValueError(f"FlightConditions.airspeed_mps must be in (0, 1000) in the air, got {self.airspeed_mps!r}")
            if not -400.0 <= self.altitude_m <= 30000.0:
                raise ValueError(f"FlightConditions.altitude_m must be in [-400, 30000], got {self.altitude_m!r}")
        if abs(self.latitude_rad) > math.pi / 2:
            raise ValueError(f"FlightConditions.latitude_rad must be in [-pi/2, pi/2], got {self.latitude_rad!r}")
        if abs(self.flight_path_rad) > math.radians(30.0):
            raise ValueError(f"FlightConditions.flight_path_rad must be within +-30 deg, got {self.flight_path_rad!r}")

    def describe(self) -> str:
        """One line for messages, in the units a pilot uses."""
        if self.on_ground:
            return "at rest on the runway"
        gamma = math.degrees(self.flight_path_rad)
        kind = "level flight" if gamma == 0 else f"{gamma:+.1f} deg flight path"
        return (
            f"{kind} at {self.altitude_m:.0f} m ({self.altitude_m / FT_TO_M:.0f} ft), "
            f"{self.airspeed_mps:.1f} m/s ({self.airspeed_mps / KT_TO_MPS:.0f} kt) calibrated"
        )


class Pilot(Protocol):
    """Flies the model: called before every JSBSim step (120 Hz) with the current flight state."""

    def __call__(self, flight: FlightState, dt_s: float) -> ControlCommands | None: ...


class _Logger(jsbsim.FGLogger):
    """Keeps JSBSim quiet: warnings and errors are collected (for error messages), nothing printed."""

    def __init__(self) -> None:
        super().__init__()
        self._level = 0
        self._parts: list[str] = []
        self.messages: list[str] = []

    def set_level(self, level) -> None:
        self._level = int(level)

    def file_location(self, filename, line) -> None:
        pass

    def message(self, message) -> None:
        if self._level >= int(jsbsim.LogLevel.WARN) and self._level != int(jsbsim.LogLevel.STDOUT):
            self._parts.append(str(message))

    def format(self, format) -> None:
        pass

    def flush(self) -> None:
        if self._parts:
            text = " ".join("".join(self._parts).split())
            if text:
                self.messages.append(text)
                del self.messages[:-20]
            self._parts = []

    def take(self) -> str:
        text = "; ".join(self.messages)
        self.messages.clear()
        return text


def available_aircraft(root_dir: str | None = None) -> list[str]:
    """Names of the aircraft shipped with JSBSim (folders holding ``NAME/NAME.xml``)."""
    root = os.path.join(root_dir or jsbsim.get_default_root_dir(), "aircraft")
    try:
        names = os.listdir(root)
    except OSError:
        return []
    return sorted(n for n in names if os.path.isfile(os.path.join(root, n, n + ".xml")))


def _new_fdm(logger: _Logger, root_dir: str | None, rate_hz: float, out_dir: str) -> jsbsim.FGFDMExec:
    jsbsim.set_logger(logger)
    fdm = jsbsim.FGFDMExec(root_dir=root_dir or jsbsim.get_default_root_dir())
    fdm.set_debug_level(0)
    # before any model is loaded: never write into the cwd, never open a socket
    fdm.set_output_path(out_dir)
    fdm.disable_input()
    fdm.set_dt(1.0 / rate_hz)
    return fdm


class JSBSimSource:
    """One JSBSim flight, emitting :class:`MotionSample` at ``sample_rate_hz`` in sim time.

    Build it with :meth:`aircraft` (a model from initial conditions, trimmed, optionally flown by a
    ``pilot``) or :meth:`script` (a JSBSim script XML). ``duration_s`` ends the flight (None: until the
    script ends or forever). Sample times start at 0 (first sample: the trimmed initial state).
    """

    def __init__(self, *_args, **_kw) -> None:  # pragma: no cover - use the factories
        raise TypeError("use JSBSimSource.aircraft(...) or JSBSimSource.script(...)")

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def _blank(cls, sample_rate_hz: float, model_rate_hz: float, duration_s: float | None, root_dir: str | None):
        if not (isinstance(sample_rate_hz, (int, float)) and 0.0 < sample_rate_hz <= model_rate_hz):
            raise ValueError(f"sample_rate_hz must be in (0, model rate {model_rate_hz:g}], got {sample_rate_hz!r}")
        if not (isinstance(model_rate_hz, (int, float)) and 10.0 <= model_rate_hz <= 2000.0):
            raise ValueError(f"model_rate_hz must be in [10, 2000], got {model_rate_hz!r}")
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
        self = object.__new__(cls)
        self.sample_rate_hz = float(sample_rate_hz)
        self.model_rate_hz = float(model_rate_hz)
        self.model_dt_s = 1.0 / float(model_rate_hz)
        self.duration_s = duration_s
        self.description = ""
        self.diverged: str | None = None
        self.rejected_samples = 0
        self.samples_emitted = 0
        self._finished = False
        self._steps = 0
        self._next_sample_k = 0  # index of the next sample on the 1/sample_rate grid
        self._t0_s = 0.0
        self._pilot: Pilot | None = None
        self._logger = _Logger()
        self._out_dir = tempfile.mkdtemp(prefix="polarstar-jsbsim-")
        self._finalizer = weakref.finalize(self, shutil.rmtree, self._out_dir, True)
        self._root_dir = root_dir
        self.fdm = _new_fdm(self._logger, root_dir, model_rate_hz, self._out_dir)
        return self

    @classmethod
    def aircraft(
        cls,
        name: str = "c172x",
        conditions: FlightConditions = FlightConditions(),
        *,
        pilot: Pilot | None = None,
        duration_s: float | None = None,
        sample_rate_hz: float = 30.0,
        model_rate_hz: float = 120.0,
        root_dir: str | None = None,
    ) -> "JSBSimSource":
        """Load ``name``, set the initial conditions, start the engines and trim.

        Raises :class:`JSBSimError` for an unknown aircraft and :class:`TrimError` when the trim fails.
        """
        known = available_aircraft(root_dir)
        if name not in known:
            close = [k for k in known if k.lower().startswith(name.lower()[:2])] or known[:8]
            raise JSBSimError(f"unknown aircraft {name!r}; JSBSim ships e.g. {', '.join(close)}")
        self = cls._blank(sample_rate_hz, model_rate_hz, duration_s, root_dir)
        self.aircraft_name = name
        self.conditions = conditions
        self._pilot = pilot
        fdm = self.fdm
        try:
            if not fdm.load_model(name):
                raise JSBSimError(f"JSBSim could not load aircraft {name!r}: {self._logger.take()}")
            fdm.disable_output()  # models' own CSV output directives: not wanted (and in the temp dir anyway)
            fdm["ic/lat-geod-rad"] = conditions.latitude_rad
            fdm["ic/long-gc-rad"] = conditions.longitude_rad
            fdm["ic/psi-true-rad"] = conditions.heading_rad
            if conditions.on_ground:
                fdm["ic/terrain-elevation-ft"] = 0.0
                fdm["ic/h-agl-ft"] = 0.0
                fdm["ic/vc-kts"] = 0.0
            else:
                fdm["ic/h-sl-ft"] = conditions.altitude_m / FT_TO_M
                fdm["ic/vc-kts"] = conditions.airspeed_mps / KT_TO_MPS
                fdm["ic/gamma-rad"] = conditions.flight_path_rad
            if not fdm.run_ic():
                raise JSBSimError(f"JSBSim rejected the initial conditions of {name} ({conditions.describe()})")
            fdm["propulsion/set-running"] = -1  # all engines
            if conditions.trim:
                try:
                    fdm["simulation/do_simple_trim"] = 2 if conditions.on_ground else 1
                except jsbsim.BaseError as exc:
                    why = self._logger.take() or str(exc)
                    raise TrimError(f"{name} does not trim for {conditions.describe()}: {why}") from None
        except BaseException:
            self.close()
            raise
        self.description = f"{name}, {conditions.describe()}"
        self._start()
        return self

    @classmethod
    def script(
        cls,
        path: str,
        *,
        duration_s: float | None = None,
        sample_rate_hz: float = 30.0,
        model_rate_hz: float = 120.0,
        root_dir: str | None = None,
    ) -> "JSBSimSource":
        """Run a JSBSim script XML (its aircraft, initial conditions and events) until it ends."""
        full = os.path.abspath(path)
        if not os.path.isfile(full):
            raise JSBSimError(f"no such script file: {path}")
        self = cls._blank(sample_rate_hz, model_rate_hz, duration_s, root_dir)
        fdm = self.fdm
        try:
            try:
                ok = fdm.load_script(full, self.model_dt_s)
            except jsbsim.BaseError as exc:
                ok = False
                self._logger.messages.append(str(exc))
            if not ok:
                raise JSBSimError(f"JSBSim could not load script {path}: {self._logger.take() or 'invalid script'}")
            fdm.disable_output()
            try:
                if not fdm.run_ic():
                    raise JSBSimError(f"JSBSim rejected the initial conditions of script {path}")
            except jsbsim.BaseError as exc:
                raise TrimError(f"script {path}: {self._logger.take() or exc}") from None
        except BaseException:
            self.close()
            raise
        self.aircraft_name = fdm.get_model_name()
        self.conditions = None
        self.description = f"script {os.path.basename(path)} ({self.aircraft_name})"
        self._start()
        return self

    def _start(self) -> None:
        fdm = self.fdm
        pm = fdm.get_property_manager()

        def node(name: str):
            n = pm.get_node(name)
            if n is None:  # pragma: no cover - every JSBSim model has these
                raise JSBSimError(f"JSBSim model has no property {name}")
            return n.get_double_value

        self._get = {
            k: node(v)
            for k, v in {
                "t": "simulation/sim-time-sec",
                "ax": "accelerations/a-pilot-x-ft_sec2",
                "ay": "accelerations/a-pilot-y-ft_sec2",
                "az": "accelerations/a-pilot-z-ft_sec2",
                "p": "velocities/p-rad_sec",
                "q": "velocities/q-rad_sec",
                "r": "velocities/r-rad_sec",
                "phi": "attitude/phi-rad",
                "theta": "attitude/theta-rad",
                "psi": "attitude/psi-rad",
                "lat": "position/lat-geod-rad",
                "lon": "position/long-gc-rad",
                "h": "position/h-sl-ft",
                "vn": "velocities/v-north-fps",
                "ve": "velocities/v-east-fps",
                "vd": "velocities/v-down-fps",
                "nz": "accelerations/Nz",
                "vc": "velocities/vc-kts",
                "hdot": "velocities/h-dot-fps",
                "beta": "aero/beta-rad",
            }.items()
        }
        self._wow = pm.get_node("gear/wow", False)
        self._set = {
            k: pm.get_node(v, True).set_double_value
            for k, v in {
                "aileron": "fcs/aileron-cmd-norm",
                "elevator": "fcs/elevator-cmd-norm",
                "rudder": "fcs/rudder-cmd-norm",
            }.items()
        }
        self._n_engines = fdm.get_propulsion().get_num_engines()
        self._set_throttles = [
            pm.get_node(f"fcs/throttle-cmd-norm[{i}]" if i else "fcs/throttle-cmd-norm", True).set_double_value
            for i in range(self._n_engines)
        ]
        g = self._get
        self._t0_s = g["t"]()
        self._lat0, self._lon0, self._h0_ft = g["lat"](), g["lon"](), g["h"]()
        self._cos_lat0 = math.cos(self._lat0)
        self._finished = False
        self._pending_first = True

    # -- reading the model ---------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Sim time since the start of the flight, seconds."""
        return self._steps * self.model_dt_s

    @property
    def finished(self) -> bool:
        """True once the flight ended (duration reached, script ended, diverged or closed)."""
        return self._finished

    @property
    def status(self) -> str:
        if self.diverged:
            return f"diverged at t = {self.t_s:.2f} s: {self.diverged}"
        if self._finished:
            return f"finished at t = {self.t_s:.2f} s"
        return f"running, t = {self.t_s:.2f} s"

    def trim_commands(self) -> ControlCommands:
        """The FCS commands the trim left (the autopilot starts from them)."""
        f = self.fdm
        thr = f["fcs/throttle-cmd-norm"] if self._n_engines else 0.0
        return ControlCommands(
            aileron=f["fcs/aileron-cmd-norm"], elevator=f["fcs/elevator-cmd-norm"], rudder=f["fcs/rudder-cmd-norm"], throttle=thr
        )

    def flight_state(self) -> FlightState:
        """The aircraft as the autopilot sees it, SI units."""
        g = self._get
        return FlightState(
            t_s=self.t_s,
            roll_rad=g["phi"](),
            pitch_rad=g["theta"](),
            heading_rad=g["psi"](),
            omega_body_radps=(g["p"](), g["q"](), g["r"]()),
            load_factor_g=g["nz"](),
            airspeed_mps=g["vc"]() * KT_TO_MPS,
            altitude_m=g["h"]() * FT_TO_M,
            climb_rate_mps=g["hdot"]() * FT_TO_M,
            sideslip_rad=g["beta"](),
            on_ground=bool(self._wow is not None and self._wow.get_double_value() > 0.5),
        )

    def _sample(self) -> MotionSample | None:
        g = self._get
        fx, fy, fz = g["ax"]() * FT_TO_M, g["ay"]() * FT_TO_M, g["az"]() * FT_TO_M
        p, q, r = g["p"](), g["q"](), g["r"]()
        if not all(map(math.isfinite, (fx, fy, fz, p, q, r))):
            self._diverge(f"non-finite state (specific force {fx:g}, {fy:g}, {fz:g} m/s^2; rates {p:g}, {q:g}, {r:g} rad/s)")
            return None
        dlon = (g["lon"]() - self._lon0 + math.pi) % (2.0 * math.pi) - math.pi
        h_ft = g["h"]()
        try:
            return MotionSample(
                t_s=self.t_s,
                specific_force_body_mps2=(fx, fy, fz),
                omega_body_radps=(p, q, r),
                attitude_rad=(g["psi"](), g["theta"](), g["phi"]()),  # yaw, pitch, roll
                position_ned_m=(
                    (g["lat"]() - self._lat0) * EARTH_RADIUS_M,
                    dlon * EARTH_RADIUS_M * self._cos_lat0,
                    -(h_ft - self._h0_ft) * FT_TO_M,
                ),
                velocity_ned_mps=(g["vn"]() * FT_TO_M, g["ve"]() * FT_TO_M, g["vd"]() * FT_TO_M),
            )
        except ValueError:
            self.rejected_samples += 1
            return None

    def _diverge(self, why: str) -> None:
        self.diverged = why
        self._finished = True

    # -- stepping ------------------------------------------------------------------------------

    def _step_model(self) -> bool:
        """One JSBSim step (with the pilot's commands before it). False when the flight ended."""
        if self._pilot is not None:
            flight = self.flight_state()
            try:
                cmd = self._pilot(flight, self.model_dt_s)
            except ValueError as exc:
                self._diverge(f"pilot: {exc}")
                return False
            if cmd is not None:
                s = self._set
                s["aileron"](cmd.aileron)
                s["elevator"](cmd.elevator)
                s["rudder"](cmd.rudder)
                if self._n_engines:
                    for set_throttle in self._set_throttles:
                        set_throttle(cmd.throttle)
        try:
            running = self.fdm.run()
        except jsbsim.BaseError as exc:
            self._diverge(f"JSBSim: {self._logger.take() or exc}")
            return False
        self._steps += 1
        if not running:
            # a script reached its end (or JSBSim asked to stop)
            self._finished = True
            return False
        return True

    def _due(self) -> float:
        return self._next_sample_k / self.sample_rate_hz

    def advance_to(self, t_s: float) -> list[MotionSample]:
        """Step the model until sim time ``t_s`` (seconds since start); return the samples emitted.

        Samples fall on the ``1/sample_rate_hz`` grid (stamped with the sim time of the JSBSim step
        that produced them). After the flight ended this returns ``[]``.
        """
        out: list[MotionSample] = []
        if self._finished:
            return out
        jsbsim.set_logger(self._logger)  # thread-local in JSBSim: the stepping thread may differ
        half = 0.5 * self.model_dt_s
        end_s = t_s if self.duration_s is None else min(t_s, self.duration_s)
        if self._pending_first:
            self._pending_first = False
            s = self._sample()
            self._next_sample_k = 1
            if s is not None:
                out.append(s)
        while not self._finished and self.t_s + half < end_s:
            if not self._step_model():
                break
            if self.t_s + half >= self._due():
                while self.t_s + half >= self._due():
                    self._next_sample_k += 1
                s = self._sample()
                if s is not None:
                    out.append(s)
        if self.duration_s is not None and self.t_s + half >= self.duration_s:
            self._finished = True
        self.samples_emitted += len(out)
        return out

    def __iter__(self) -> Iterator[MotionSample]:
        """Fly as fast as possible to the end (``duration_s``, the script's end, or divergence)."""
        if self.duration_s is None and self.conditions is not None:
            raise JSBSimError("iterating a free flight needs duration_s (it never ends)")
        chunk_s = 1.0
        while not self._finished:
            yield from self.advance_to(self.t_s + chunk_s)

    def close(self) -> None:
        """Release the model and delete the temporary output folder."""
        self._finished = True
        fdm = getattr(self, "fdm", None)
        if fdm is not None:
            self.fdm = None
            del fdm
        self._finalizer()

    def __enter__(self) -> "JSBSimSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
