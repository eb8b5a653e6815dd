"""All cueing parameters in one frozen, validated type (defaults: docs/conventions.md / paper Appendix B).

SI units inside (rad, rad/s, rad/s^2, m, s). A TOML file (``--config``) may give any field by its
name, or a ``*_rad``/``*_radps``/``*_radps2`` field in degrees as ``*_deg``/``*_degps``/``*_degps2``.
Unknown keys and out-of-range values are rejected with a message naming the key.

Ranges are chosen so that every algorithm stays sane at every corner (tests/test_params_physics.py
runs each algorithm at both ends of each range on a gentle input and checks that no false cue
above twice the 0.17 m/s^2 specific-force perception threshold appears). Where a bound comes from
physics rather than taste, the field's comment in :class:`CueingParams` derives it; bounds that
couple fields (the MPC horizon and the head offset, the move blocks and the horizon) are checked
after the ranges, with a message naming the field and the bound.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

from kinematics import G_MPS2
from .thresholds import SPECIFIC_FORCE_THRESHOLD_MPS2, TILT_RATE_THRESHOLD_RADPS, YAW_RATE_THRESHOLD_RADPS

ALGORITHMS = ("roma", "classical", "mpc")
RESAMPLERS = ("hold", "linear", "extrapolate")
ONSET_MODES = ("damped", "paper")

_D = math.radians

#: gravity used in the physical bounds (m/s^2)
#: the MPC horizon must span at least this many tilt time constants sqrt(l / g) (see mpc_horizon_s)
MPC_HORIZON_TIME_CONSTANTS = 2.0


class ParamsError(ValueError):
    """A parameter is unknown or out of range; the message names it."""


#: field -> (min, max) inclusive, for numeric fields
_RANGES: dict[str, tuple[float, float]] = {
    "dt_s": (0.001, 0.1),
    "head_offset_m": (0.2, 2.0),
    "yaw_bound_rad": (_D(1), _D(180)),
    "pitch_bound_rad": (_D(1), _D(60)),
    "roll_bound_rad": (_D(1), _D(60)),
    "yaw_rate_bound_radps": (_D(1), _D(360)),
    "pitch_rate_bound_radps": (_D(1), _D(360)),
    "roll_rate_bound_radps": (_D(1), _D(360)),
    "yaw_accel_bound_radps2": (_D(10), _D(3600)),
    "pitch_accel_bound_radps2": (_D(10), _D(3600)),
    "roll_accel_bound_radps2": (_D(10), _D(3600)),
    "software_bound_fraction": (0.5, 1.0),
    "tilt_rate_limit_radps": (_D(0.1), _D(30)),
    "tilt_accel_limit_radps2": (0.01, 20.0),
    "yaw_indifference_radps": (_D(0.1), _D(20)),
    "sf_highpass_radps": (0.5, 50.0),
    "sf_highpass_damping": (0.2, 3.0),
    "tilt_lowpass_radps": (0.05, 50.0),
    "tilt_lowpass_damping": (0.2, 3.0),
    "rot_highpass_pitch_roll_radps": (0.01, 20.0),
    "rot_highpass_yaw_radps": (0.01, 20.0),
    "rot_angle_washout_radps": (0.0, 5.0),
    "tilt_scale": (0.0, 1.0),
    "onset_gain_kp": (0.0, 1000.0),
    "onset_decay_ke": (0.0, 100.0),
    "onset_washout_radps": (0.1, 50.0),
    "onset_washout_damping": (0.2, 3.0),
    "onset_envelope_s": (0.0, 10.0),
    "stale_timeout_s": (0.02, 10.0),
    "playout_max_s": (0.0, 2.0),
    "playout_window_s": (0.1, 60.0),
    "playout_quantile": (0.5, 1.0),
    "playout_shrink_per_s": (0.001, 0.5),
    "awf_epsilon_rad": (0.0, _D(1)),
    # every motor's drive limits (kinematics/drive_limits.py); 0 = none (the exact inverse)
    "motor_speed_limit_radps": (0.0, 1000.0),
    "motor_accel_limit_radps2": (0.0, 1e6),
    "azimuth_gate_max_s": (0.0, 2.0),
    # how the drive stage meets them (kinematics/drive_limits.py DriveParams, docs/cueing.md)
    "drive_azimuth_share": (0.1, 1.0),
    "drive_lookahead_s": (0.0, 2.0),
    "drive_line_window_s": (0.0, 2.0),
    "drive_line_ahead_s": (0.0, 2.0),
    "drive_entry_accel_radps2": (0.01, 100.0),
    "drive_tilt_accel_share": (0.0, 1.0),
    "drive_preposition_speed_radps": (0.01, 100.0),
    # receding-horizon cueing (cueing/mpc.py, docs/mpc.md)
    "mpc_horizon_s": (0.2, 3.0),
    "mpc_preview_s": (0.0, 3.0),
    "mpc_moves": (2, 100),
    "mpc_weight_force": (0.0, 1e3),
    "mpc_weight_rate": (0.0, 1e3),
    "mpc_weight_angle": (0.0, 1e3),
    "mpc_weight_accel": (0.0, 1e3),
    "mpc_weight_jerk": (0.0, 1e3),
    "mpc_prediction_decay_s": (0.01, 1e6),
    "mpc_rate_prediction_decay_s": (0.01, 1e6),
    "mpc_terminal_s": (0.0, 100.0),
    "mpc_trend_s": (0.0, 10.0),
    "mpc_trend_filter_s": (0.0, 10.0),
    "mpc_false_cue_mps2": (0.0, 10.0),
    "mpc_false_cue_s": (0.0, 1.0),
    "mpc_bound_margin": (0.5, 1.0),
    "mpc_max_iterations": (1, 10000),
    "mpc_guard_window_s": (0.0, 3600.0),
    "mpc_guard_margin": (0.001, 10.0),
    "mpc_guard_floor": (1e-6, 100.0),
    "mpc_guard_track_radps": (0.1, 20.0),
    "mpc_guard_bias": (0.0, 1.0),
    "mpc_guard_blend_s": (0.01, 100.0),
    "mpc_guard_least_blend": (0.0, 1.0),
    "mpc_guard_pull_max_radps2": (0.01, 1000.0),
    "mpc_preview_weight_rate": (0.0, 1e3),
}

#: fields that are counts: integers (an integral float such as 20.0 from a TOML file is taken)
_INT_FIELDS = frozenset({"mpc_moves", "mpc_max_iterations"})


@dataclass(frozen=True)
class CueingParams:
    """Parameters of the whole cueing chain. Construct with keywords; invalid values raise ParamsError.

    Algorithm and structure:
    - ``algorithm``: "roma" (the paper's optimal cueing), "classical" (CLWF baseline) or "mpc"
      (receding-horizon optimal cueing, docs/mpc.md); :data:`ALGORITHMS` lists them.
    - ``onset_mode``: how ROMA builds its onset angle ``c`` (eqs. 14/20): "paper" from the cab's actual
      last two angles (an undamped spring, see docs/cueing.md), "damped" from a washed-out onset state.
    - ``resampler``: "hold", "linear" (one source period of delay) or "extrapolate".

    Platform (hardware) bounds, XYZ fixed angles: ``*_bound_rad``, ``*_rate_bound_radps``,
    ``*_accel_bound_radps2``; ``software_bound_fraction`` of them is the AWF's software bound.
    """

    algorithm: str = "roma"
    onset_mode: str = "damped"
    resampler: str = "linear"
    # the playout buffer (cueing/resample.py, docs/cueing.md): reading waits behind the least-delayed
    # arrival by the playout_quantile of the arrival lateness over the last playout_window_s (less
    # one tick: the grid's own), at most playout_max_s (0: none); it grows at 0.5 s/s and shrinks at
    # playout_shrink_per_s. A smooth link keeps ~0, a link delivering in bursts waits for them.
    playout_max_s: float = 0.5
    playout_window_s: float = 2.0
    playout_quantile: float = 0.95
    playout_shrink_per_s: float = 0.02
    dt_s: float = 0.01
    # head above the pivot. At least 0.2 m: ROMA renders the onset of a force by the tangential
    # cue l * alpha, so a shorter arm asks alpha = f / l of the tilt and its return is felt as an
    # opposite cue (at 0.1 m, 0.59 m/s^2 against a 0.5 m/s^2 step; 0.26 at 0.2 m)
    head_offset_m: float = 0.55
    yaw_bound_rad: float = _D(120)
    pitch_bound_rad: float = _D(30)
    roll_bound_rad: float = _D(30)
    yaw_rate_bound_radps: float = _D(90)
    pitch_rate_bound_radps: float = _D(60)
    roll_rate_bound_radps: float = _D(60)
    yaw_accel_bound_radps2: float = _D(300)
    pitch_accel_bound_radps2: float = _D(300)
    roll_accel_bound_radps2: float = _D(300)
    software_bound_fraction: float = 0.9
    tilt_rate_limit_radps: float = TILT_RATE_THRESHOLD_RADPS
    # the tilt's own tangential cue l * alpha stays under the 0.17 m/s^2 specific-force threshold
    tilt_accel_limit_radps2: float = SPECIFIC_FORCE_THRESHOLD_MPS2 / 0.55
    yaw_indifference_radps: float = YAW_RATE_THRESHOLD_RADPS
    # at least 0.5 rad/s (a 12.6 s period): a lower corner keeps the high-passed force of even a
    # gentle 0.5 m/s^2 step alive longer than the onset tilt can follow, and its washout is an
    # opposite cue (0.56 m/s^2 at 0.2 rad/s, 0.95 at 0.05; 0.26 at 0.5)
    sf_highpass_radps: float = 2.5
    sf_highpass_damping: float = 1.0
    tilt_lowpass_radps: float = 5.0
    tilt_lowpass_damping: float = 1.0
    rot_highpass_pitch_roll_radps: float = 1.0
    rot_highpass_yaw_radps: float = 0.5
    # the integrated rotational angle leaks home at this rate, so a sustained body rate (a turn's q)
    # leaves no sustained angle, i.e. no false tilt cue (0 = docs/conventions.md's plain integral)
    rot_angle_washout_radps: float = 1.0
    tilt_scale: float = 0.8
    onset_gain_kp: float = 10.0
    onset_decay_ke: float = 4.0
    onset_washout_radps: float = 2.0
    onset_washout_damping: float = 1.0
    # the onset weight follows |f_hp| held with this decay (damped mode; 0 = the paper's raw |f_hp|)
    onset_envelope_s: float = 1.0
    stale_timeout_s: float = 0.5
    awf_epsilon_rad: float = _D(0.02)  # (56): snapping home from within it is slower than the indifference rate
    # every motor's speed and acceleration limit (the drive stage, kinematics/drive_limits.py):
    # the cab columns and the cues at the head are what the motors realise; 0 = no limit
    motor_speed_limit_radps: float = _D(360)
    motor_accel_limit_radps2: float = _D(3600)
    # from rest at level, pitch and roll wait (at most this long) for the azimuth motor to reach the
    # target tilt's line, so no tilt is realised along a swinging line (cueing.stages.azimuth_gate);
    # 0 = no gate (the drives then give the commanded tilt projected on the line reached)
    azimuth_gate_max_s: float = 0.5
    # how the drive stage meets the motor limits near level (kinematics/drive_limits.py, DriveParams'
    # field without the drive_ prefix; docs/cueing.md): the share of motor 2's limits the azimuth
    # may use; how far ahead the tilt is extrapolated to decide whether the exact inverse is safe;
    # off it, the azimuth's line is the principal axis of the tilt's second moment over the last
    # drive_line_window_s and the next drive_line_ahead_s (both 0: the tilt's own direction); the
    # exact inverse is re-entered only when motor 2's speed changes by at most
    # drive_entry_accel_radps2 / sin(tilt) per second; the tilt tracks its goal with at most
    # drive_tilt_accel_share of motor 3's acceleration (0: motor 3 tracks its goal at its limits)
    drive_azimuth_share: float = 0.9
    drive_lookahead_s: float = 0.65
    drive_line_window_s: float = 0.1
    drive_line_ahead_s: float = 0.2
    drive_entry_accel_radps2: float = 0.25
    drive_tilt_accel_share: float = 0.3
    # at level the azimuth turns toward a tilt known to be coming at most this fast (pre-positioning),
    # and toward a tilt the gate holds at least this fast: faster, up to the motors' limits, the
    # more of that tilt lies off its line (the motors stay still for a tilt too small to matter)
    drive_preposition_speed_radps: float = _D(45)
    # the rig's name (the TOML [rig] table's ``name``; shown, never used in the numerics)
    rig_name: str = "polar-star"
    # --- mpc (docs/mpc.md): horizon, move blocks, cost weights (per tick, in perception-threshold
    # units: 0.17 m/s^2, 3 deg/s), reference prediction, bound margin, solver iteration budget ---
    # at least 2 sqrt(l / g) (0.47 s at the 0.55 m head offset, checked against head_offset_m):
    # a cab tilted by theta is a pendulum whose cue at the head settles on the time scale
    # sqrt(l / g); a horizon shorter than two of them cannot see a tilt's tangential kick
    # (-l alpha) pay off as g theta, so the plan chases the kick and pins the cab at its bounds
    # (0.2 s: pitch -25.8 deg, a -4.3 m/s^2 false surge cue against +0.5)
    mpc_horizon_s: float = 1.0
    # offline runs only (cue, compare, replay --no-view): hand the MPC the next mpc_preview_s of the
    # real reference instead of its stated prediction (0 = causal, as in every live run)
    mpc_preview_s: float = 0.0
    # an integer >= 2 and enough blocks that the first one is a single tick over the horizon's
    # N = mpc_horizon_s / dt_s ticks (block lengths grow quadratically: N / moves^2 < 1.5)
    mpc_moves: int = 20
    mpc_weight_force: float = 1.0
    # causal ticks: the rate cue weighs as much as the force cue, as every case is scored (the
    # guard below keeps the pair no worse than the classical washout's; docs/mpc.md)
    mpc_weight_rate: float = 1.0
    # angle, accel, jerk, terminal and false-cue values from a `polarstar tune --algorithm mpc` run,
    # kept because bench_mpc.py's own suite (a different one) scores better with them, causal and
    # with preview (docs/mpc.md, "Defaults from the tune"); the tune's causal rate weight was not kept
    mpc_weight_angle: float = 0.476
    mpc_weight_accel: float = 0.061
    mpc_weight_jerk: float = 0.161
    mpc_prediction_decay_s: float = 1e6
    mpc_rate_prediction_decay_s: float = 1e6
    mpc_terminal_s: float = 0.033
    mpc_trend_s: float = 0.0
    mpc_trend_filter_s: float = 0.1
    mpc_false_cue_mps2: float = 0.903
    mpc_false_cue_s: float = 0.1
    mpc_bound_margin: float = 0.97
    mpc_max_iterations: int = 200  # an integer
    # causal ticks (nothing known ahead): the guard (docs/mpc.md): the classical washout's own cab
    # runs alongside; per tilt axis the command blends from the MPC's toward a pull onto that cab
    # (w = clip(bias + (r - 1) / margin, 0, 1), r the ratio of windowed squared cue errors of the
    # axis's pair, classical over the cab's, each plus the floor); 0 = no guard
    mpc_guard_window_s: float = 30.0
    mpc_guard_margin: float = 0.3
    mpc_guard_floor: float = 0.05
    mpc_guard_track_radps: float = 10.0
    mpc_guard_bias: float = 0.25
    mpc_guard_blend_s: float = 0.5
    # the least share of the MPC's own command the guard keeps on causal ticks: its blend weight w
    # is loosened to 1 - (1 - w)(1 - least) (a tick with a short preview: by its preview fraction
    # where that is more); 0.25 is the most that keeps the causal MPC no worse than the classical
    # washout on any case of the generated suite and of the independent flights (docs/mpc.md,
    # "Causal: the guard")
    mpc_guard_least_blend: float = 0.25
    # the most angular acceleration the pull onto the classical washout's cab adds (per tilt
    # axis): where the MPC's cab lies far from that cab (a slow, coarse feed), an uncapped pull
    # swings it over each time the weight dips, and the head feels the swing; 1.5 is the least
    # that keeps every case of the generated suite and of the independent flights no worse than
    # the classical washout (docs/mpc.md, "Causal: the guard")
    mpc_guard_pull_max_radps2: float = 1.5
    # the rate weight on ticks handed the known future (mpc_weight_rate is the causal ticks')
    mpc_preview_weight_rate: float = 0.4

    def __post_init__(self) -> None:
        for name, allowed in (("algorithm", ALGORITHMS), ("resampler", RESAMPLERS), ("onset_mode", ONSET_MODES)):
            if getattr(self, name) not in allowed:
                raise ParamsError(f"{name}: must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if not isinstance(self.rig_name, str) or not self.rig_name.strip() or len(self.rig_name) > 80:
            raise ParamsError(f"rig_name: must be a name of 1 to 80 characters, got {self.rig_name!r}")
        for name, (lo, hi) in _RANGES.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ParamsError(f"{name}: must be a number, got {v!r}")
            if name in _INT_FIELDS:
                if not (math.isfinite(v) and v == int(v)):
                    raise ParamsError(f"{name}: must be an integer, got {v!r}")
                v = int(v)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ParamsError(f"{name}: {v!r} is out of range [{lo:g}, {hi:g}]")
            object.__setattr__(self, name, v if name in _INT_FIELDS else float(v))
        if self.stale_timeout_s < 2 * self.dt_s:
            raise ParamsError(f"stale_timeout_s: must be at least 2 * dt_s ({2 * self.dt_s:g} s)")
        min_horizon = MPC_HORIZON_TIME_CONSTANTS * math.sqrt(self.head_offset_m / G_MPS2)
        if self.mpc_horizon_s < min_horizon:
            raise ParamsError(
                f"mpc_horizon_s: {self.mpc_horizon_s:g} s is shorter than 2 sqrt(head_offset_m / g) = {min_horizon:.3f} s "
                f"(two tilt time constants at head_offset_m {self.head_offset_m:g} m)"
            )
        if self.algorithm == "mpc":
            n_ticks = mpc_horizon_ticks(self)
            least = min_mpc_moves(n_ticks)
            if min(self.mpc_moves, n_ticks) < least:
                raise ParamsError(
                    f"mpc_moves: {self.mpc_moves} move blocks cannot start with a one-tick block over the "
                    f"{n_ticks}-tick horizon (mpc_horizon_s / dt_s); use at least {least}"
                )

    # per-axis views, in (yaw, pitch, roll) order -------------------------------------------
    @property
    def angle_bounds_rad(self) -> tuple[float, float, float]:
        return (self.yaw_bound_rad, self.pitch_bound_rad, self.roll_bound_rad)

    @property
    def rate_bounds_radps(self) -> tuple[float, float, float]:
        return (self.yaw_rate_bound_radps, self.pitch_rate_bound_radps, self.roll_rate_bound_radps)

    @property
    def accel_bounds_radps2(self) -> tuple[float, float, float]:
        return (self.yaw_accel_bound_radps2, self.pitch_accel_bound_radps2, self.roll_accel_bound_radps2)

    def replace(self, **changes) -> "CueingParams":
        """A validated copy with ``changes`` (unknown names raise ParamsError)."""
        known = {f.name for f in fields(self)}
        for k in changes:
            if k not in known:
                raise ParamsError(f"{k}: unknown parameter")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def mpc_horizon_ticks(params: "CueingParams") -> int:
    """The MPC horizon in ticks, as cueing/mpc.py builds it."""
    return max(2, int(round(params.mpc_horizon_s / params.dt_s)))


def min_mpc_moves(n_ticks: int) -> int:
    """The fewest move blocks whose first one is a single tick over ``n_ticks`` (cueing/mpc.py's
    block boundaries are round(N (j / n)^2): the first is at most one tick when N / n^2 < 1.5)."""
    n = 1
    while n < n_ticks and int(round(n_ticks * (1 / n) ** 2)) > 1:  # the same float expression
        n += 1
    return n


DEFAULT_PARAMS = CueingParams()

_DEG_SUFFIXES = {"_deg": "_rad", "_degps": "_radps", "_degps2": "_radps2"}


#: how the drive stage meets the motor limits (kinematics.drive_limits.DriveParams without the prefix)
DRIVE_FIELDS = (
    "drive_azimuth_share",
    "drive_lookahead_s",
    "drive_line_window_s",
    "drive_line_ahead_s",
    "drive_entry_accel_radps2",
    "drive_tilt_accel_share",
    "drive_preposition_speed_radps",
)

#: what the TOML ``[rig]`` table may set: the hardware (name, head offset, the cab's angle, rate and
#: acceleration bounds, every motor's speed and acceleration limit and how the drive stage meets
#: them), by field name or degree alias
RIG_FIELDS = frozenset(
    {"head_offset_m", "motor_speed_limit_radps", "motor_accel_limit_radps2", *DRIVE_FIELDS}
    | {f"{axis}_{kind}" for axis in ("yaw", "pitch", "roll") for kind in ("bound_rad", "rate_bound_radps", "accel_bound_radps2")}
)


def _rig_mapping(table: dict) -> dict:
    """The ``[rig]`` table's keys as top-level ones (``name`` -> ``rig_name``); others refused."""
    out = {}
    for key, value in table.items():
        if key == "name":
            out["rig_name"] = value
            continue
        si = key
        for suf, to in _DEG_SUFFIXES.items():
            if key.endswith(suf):
                si = key[: -len(suf)] + to
        if si not in RIG_FIELDS:
            raise ParamsError(f"rig.{key}: not a rig parameter (the rig table holds name, head_offset_m, the cab's *_bound_*, motor_speed_limit_*, motor_accel_limit_*, drive_*)")
        out[key] = value
    return out


def params_from_mapping(mapping: dict, base: CueingParams = DEFAULT_PARAMS) -> CueingParams:
    """Apply a mapping (as from TOML) to ``base``: field names, or degree aliases, at the top level
    or (the hardware's) in a ``[rig]`` table."""
    known = {f.name for f in fields(CueingParams)}
    changes: dict = {}
    flat: dict = {}
    for key, value in mapping.items():
        if key == "rig" and isinstance(value, dict):
            for k, v in _rig_mapping(value).items():
                if k in mapping:
                    raise ParamsError(f"rig.{k}: given twice (in [rig] and at the top level)")
                flat[k] = v
        else:
            flat[key] = value
    for key, value in flat.items():
        if key == "rig_name" and "rig" not in mapping:
            raise ParamsError(f"{key}: unknown parameter (the rig's name is [rig] name)")
        if isinstance(value, dict):
            raise ParamsError(f"{key}: tables are not supported (but [rig]); give parameters as top-level keys")
        name, conv = key, None
        for suf, si in _DEG_SUFFIXES.items():
            if key.endswith(suf) and key[: -len(suf)] + si in known:
                name, conv = key[: -len(suf)] + si, math.radians
        if name not in known:
            raise ParamsError(f"{key}: unknown parameter")
        if name in changes:
            raise ParamsError(f"{key}: given twice (as {name} and in degrees)")
        if conv is not None:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamsError(f"{key}: must be a number, got {value!r}")
            value = conv(value)
        changes[name] = value
    return base.replace(**changes)


def load_params(path: str | Path, base: CueingParams = DEFAULT_PARAMS) -> CueingParams:
    """Parameters from a TOML file; raises ParamsError naming the file and key on any problem."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ParamsError(f"{path}: no such config file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParamsError(f"{path}: not valid TOML ({exc})") from None
    try:
        return params_from_mapping(data, base)
    except ParamsError as exc:
        raise ParamsError(f"{path}: {exc}") from None
