"""The autopilot's targets as a predictor: does handing the MPC the rates an autopilot is about to
fly, as a short preview on a causal link (the cab not delayed), lower the cue error at the head?

    python benchmarks/bench_targets.py                 # the recorded streams (about 2 minutes)
    python benchmarks/bench_targets.py --simulated     # also the generated suite, a simulated target
    python benchmarks/bench_targets.py --horizons 0.1  # other preview lengths (s)
    python benchmarks/bench_targets.py --causal-trade  # only the causal MPC's guard trade (about 7 minutes)

What the recorded streams hold:

- ``tests/data/ardupilot_quadplane_sitl_vtol.tlog``: no ATTITUDE_TARGET. Its only attitude target
  is NAV_CONTROLLER_OUTPUT (``nav_roll``, ``nav_pitch``; no time stamp of its own, about 4 Hz),
  placed here at the time of the last time-stamped message before it.
- ``tests/data/px4_quad_real_battery_brownout.ulg``: ``vehicle_rates_setpoint`` (the rate
  controller's target, what PX4 streams as ATTITUDE_TARGET's body rates) at 50 Hz and
  ``vehicle_attitude_setpoint`` at 20 Hz, beside the measured ``vehicle_angular_velocity``.

Printed, per axis: the lead of the target over the measured rate (the lag of the peak of their
cross-correlation, on a 1 kHz grid) and the correlation there and at no lead; and how well each
predicts the measured rate ``h`` ahead (RMS, rad/s): the rate held, the target's prediction.

Then the cue errors of the airborne part of the ULog run as ``polarstar connect`` runs a live link
(``algorithm = "mpc"``, each sample delivered at its tick, the cab not delayed), in perception-
threshold RMS units (0.17 m/s^2, 3 deg/s) against the recorded aircraft at each tick's time (the
undelayed aircraft; the frames' own presented reference gives the same ranking), per axis and
their geometric mean:

- ``causal``: no preview (what ``connect`` does);
- ``held, H``: a preview of ``H`` seconds in which every value stays at the latest sample: no
  information at all, but the MPC's tuning on ticks with a short preview (``cueing.mpc``'s
  ``preview_fraction``): the control every predictor must beat;
- ``target, H``: the same preview with p and q approaching the latest target with the time constant
  :data:`TAU_S` (the rest held): the predictor;
- ``future p, q, H``: the recorded future p and q (the rest held): what a perfect rate predictor
  could give; ``future p, q below 5 Hz``: their changes low-passed (zero phase, 5 Hz), the part of
  the future an autopilot's target could plausibly know;
- ``future, all, H``: the recorded future, every value (an offline run's preview): the room.

A target earns its place as a predictor only where ``target`` beats ``held`` at the same ``H``
(the same length of preview, so the same weighting of the MPC's ticks); ``future p, q`` bounds
what any rate predictor could give. Every preview reaches as far as an offline run's (``cueing.pipeline.preview_window_s``, on the
recorded samples' times), so the MPC weighs every variant's ticks alike.

``--causal-trade``: the causal MPC's guard and rate weight: ``mpc_guard_least_blend`` (the least
share of its own command the guard keeps) at 0, 1/4, 1/2 and 1 (no guard), each at the causal rate
weight ``mpc_weight_rate`` 1 and 10; the cap on the guard's pull onto the shadow
(``mpc_guard_pull_max_radps2``, default 1.5) at 1, 1.25 and 2 rad/s^2 and none; and the default
with 100 ms held as preview (the cab not delayed). Scored on the generated suite of ``benchmarks/bench_latency.py`` and its
``--independent`` flights (a case an excited cue pair, its error the root sum of squares of the
pair's threshold RMS, x the causal classical washout: geometric mean and worst case), and on the
real logs (the tlog, the ULog's airborne part), each pair against the recorded aircraft, x
classical. Every MPC run is causal; the held preview reaches as an offline run's would.

``--simulated`` (clearly simulated): the generated suite of ``benchmarks/bench_latency.py`` with a
target that is the reference's own p and q :data:`SIM_LEAD_S` ahead (the lead measured on the PX4
log), scored as bench_latency scores (the cue pairs where the aircraft exceeds a threshold, x the
causal classical washout, geometric mean over every scored axis of every case).

Prints figures only (no assertions).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aircraft.logs import read_log, read_ulog, time_window  # noqa: E402
from cueing.evaluation import metrics  # noqa: E402
from cueing.evaluation.optimum import _errors_of_frames, _pair_excited, geomean  # noqa: E402
from cueing.params import CueingParams  # noqa: E402
from cueing.pipeline import design, initial_state, preview_window_s, step  # noqa: E402
from cueing.types import MotionSample  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
TLOG = DATA / "ardupilot_quadplane_sitl_vtol.tlog"
ULOG = DATA / "px4_quad_real_battery_brownout.ulg"
#: the airborne part of the ULog (s after its first sample)
ULOG_WINDOW_S = (5.0, 67.0)
#: the predictor's time constant: the measured rate approaches the target so (fitted on the ULog:
#: the best blend of target and held rate is 0.3 at 20 ms and 0.75 at 50 ms ahead)
TAU_S = 0.04
#: the simulated target's lead (the lead of vehicle_rates_setpoint over the measured rates)
SIM_LEAD_S = 0.05
HORIZONS_S = (0.05, 0.1, 0.2)
AXES = ("fx", "fy", "p", "q")
PAIRS = (("long", ("fx", "q")), ("lat", ("fy", "p")))

#: ``preview_of(j, t_s)``: the preview at a tick at ``t_s`` once the first ``j`` samples arrived
PreviewOf = Callable[[int, float], Sequence[MotionSample]]


# ============================================================================================
# what the streams hold
# ============================================================================================
def tlog_targets(path: Path = TLOG) -> dict:
    """Counts of the target messages in a tlog, and NAV_CONTROLLER_OUTPUT's ``(t, roll, pitch)``
    (rad) beside ATTITUDE's ``(t, roll, pitch, p, q)``."""
    from aircraft.mavlink.dialect import mavutil

    conn = mavutil.mavlogfile(str(path), notimestamps=False, robust_parsing=True)
    counts = {"ATTITUDE_TARGET": 0, "NAV_CONTROLLER_OUTPUT": 0, "POSITION_TARGET_GLOBAL_INT": 0, "POSITION_TARGET_LOCAL_NED": 0}
    last_t, att, nav, seen = None, [], [], set()
    try:
        while (m := conn.recv_msg()) is not None:
            kind, d = m.get_type(), m.__dict__
            if kind in counts:
                counts[kind] += 1
            if "time_boot_ms" in d:
                last_t = d["time_boot_ms"] * 1e-3
            if kind == "ATTITUDE" and d["time_boot_ms"] not in seen:
                seen.add(d["time_boot_ms"])
                att.append((last_t, m.roll, m.pitch, m.rollspeed, m.pitchspeed))
            elif kind == "NAV_CONTROLLER_OUTPUT" and last_t is not None:
                nav.append((last_t, math.radians(m.nav_roll), math.radians(m.nav_pitch)))
    finally:
        conn.close()
    att_a = np.array(sorted(att))
    nav_a = np.array(nav)
    nav_a = nav_a[np.argsort(nav_a[:, 0], kind="stable")]
    nav_a = nav_a[np.unique(nav_a[:, 0], return_index=True)[1]]
    return {"counts": counts, "attitude": att_a, "nav": nav_a}


def ulog_targets(path: Path = ULOG) -> dict:
    """The ULog's measured rates ``(t, p q r)`` (vehicle_angular_velocity, on its sample times) and
    rate targets (vehicle_rates_setpoint), with each target topic's rate (Hz)."""
    from pyulog import ULog

    names = ["vehicle_rates_setpoint", "vehicle_attitude_setpoint", "vehicle_angular_velocity"]
    topics = {d.name: d.data for d in ULog(str(path), message_name_filter_list=names).data_list if d.multi_id == 0}
    av, rs = topics["vehicle_angular_velocity"], topics["vehicle_rates_setpoint"]
    rate = lambda t: (len(t) - 1) / ((t[-1] - t[0]) * 1e-6)  # noqa: E731
    return {
        "t_meas": av["timestamp_sample"] * 1e-6, "meas": np.stack([av[f"xyz[{i}]"] for i in range(3)], 1),
        "t_target": rs["timestamp"] * 1e-6, "target": np.stack([rs[k] for k in ("roll", "pitch", "yaw")], 1),
        "rates_hz": {n: rate(topics[n]["timestamp"]) for n in names if n in topics},
    }


def lead(t_s: np.ndarray, target: np.ndarray, measured: np.ndarray, max_lag_s: float = 0.3, dt_s: float = 0.001) -> tuple[float, float, float]:
    """``(lead_s, correlation at it, correlation at no lead)``: the shift of ``target`` (ahead of
    ``measured``) that maximises their correlation, both read on a ``dt_s`` grid over ``t_s``."""
    a, b = target - target.mean(), measured - measured.mean()
    n = int(round(max_lag_s / dt_s))
    corr = lambda L: np.corrcoef(a[: len(a) - L], b[L:])[0, 1] if L >= 0 else np.corrcoef(a[-L:], b[: len(b) + L])[0, 1]  # noqa: E731
    lags = range(-n // 3, n + 1)
    cs = [corr(L) for L in lags]
    k = int(np.argmax(cs))
    return lags[k] * dt_s, cs[k], corr(0)


def approach(w_radps: np.ndarray, target_radps: np.ndarray, h_s: float, tau_s: float = TAU_S) -> np.ndarray:
    """The rate ``h_s`` ahead of ``w_radps`` that approaches ``target_radps`` with ``tau_s``."""
    return target_radps + (w_radps - target_radps) * math.exp(-h_s / tau_s)


def ulog_lead_lines(u: dict, window_s: tuple[float, float] = ULOG_WINDOW_S) -> list[str]:
    t0 = u["t_meas"][0]
    t = np.arange(t0 + window_s[0], t0 + window_s[1], 0.001)
    meas = np.column_stack([np.interp(t, u["t_meas"], u["meas"][:, i]) for i in range(3)])
    latest = u["target"][np.clip(np.searchsorted(u["t_target"], t, side="right") - 1, 0, None)]  # as a live link knows it
    lines = ["| axis | target / measured std (rad/s) | lead | corr at lead | corr at 0 | RMS 20 ms ahead: held / target | 50 ms | 100 ms | 200 ms |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for i, name in enumerate("pqr"):
        L, c, c0 = lead(t, latest[:, i], meas[:, i])
        cells = []
        for h_ms in (20, 50, 100, 200):
            ahead, now, tgt = meas[h_ms:, i], meas[:-h_ms, i], latest[:-h_ms, i]
            pred = approach(now, tgt, h_ms * 1e-3)
            cells.append(f"{np.sqrt(np.mean((ahead - now) ** 2)):.3f} / {np.sqrt(np.mean((ahead - pred) ** 2)):.3f}")
        at = f"{L * 1e3:.0f} ms" + (" (the search's edge: none)" if L >= 0.3 - 1e-9 else "")
        lines.append(f"| {name} | {latest[:, i].std():.3f} / {meas[:, i].std():.3f} | {at} | {c:.2f} | {c0:.2f} | " + " | ".join(cells) + " |")
    return lines


def tlog_lead_lines(tl: dict) -> list[str]:
    att, nav = tl["attitude"], tl["nav"]
    t = np.arange(max(att[0, 0], nav[0, 0]) + 1.0, min(att[-1, 0], nav[-1, 0]) - 1.0, 0.001)
    lines = ["| axis | lead of nav_* over ATTITUDE | corr at lead | corr at 0 | rate RMS 100 ms ahead: held / held + k (target - attitude), best k |",
             "| --- | --- | --- | --- | --- |"]
    for i, name in ((1, "roll"), (2, "pitch")):
        tgt, ang = np.interp(t, nav[:, 0], nav[:, i]), np.interp(t, att[:, 0], att[:, i])
        L, c, c0 = lead(t, tgt, ang, max_lag_s=0.5)
        w = np.interp(t, att[:, 0], att[:, i + 2])
        ahead, now, d = w[100:], w[:-100], (tgt - ang)[:-100]
        k = float(np.dot(ahead - now, d) / np.dot(d, d))
        lines.append(f"| {name} | {L * 1e3:.0f} ms | {c:.3f} | {c0:.3f} | {np.sqrt(np.mean((ahead - now) ** 2)):.4f} / {np.sqrt(np.mean((ahead - now - k * d) ** 2)):.4f} (k = {k:.2f}) |")
    return lines


# ============================================================================================
# the cue errors with and without a preview
# ============================================================================================
def causal_frames(params: CueingParams, samples: Sequence[MotionSample], preview_of: PreviewOf | None = None) -> list:
    """The pipeline's frames as a live link runs it with no latency budget: each sample delivered
    at the first tick at or after its time, the cab not delayed; ``preview_of`` (None: none) gives
    each tick's preview."""
    coeffs, st, dt = design(params), initial_state(params), params.dt_s
    t0 = samples[0].t_s
    n = int(math.floor((samples[-1].t_s - t0) / dt + 1e-9)) + 1
    t0_ns, dt_ns = round(t0 * 1e9), round(dt * 1e9)
    frames, i = [], 0
    for k in range(n):
        t = (t0_ns + k * dt_ns) / 1e9
        j = i
        while j < len(samples) and samples[j].t_s <= t + 1e-9:
            j += 1
        preview = preview_of(j, t) if (preview_of is not None and j > 0) else ()
        st, frame = step(params, st, t, samples[i:j], coeffs, preview)
        i = j
        frames.append(frame)
    return frames


def errors_against(frames, samples: Sequence[MotionSample]) -> dict[str, float]:
    """The frames' cab cues against the recorded aircraft at each tick's time (interpolated)."""
    cols = metrics.columns_from_frames(frames)
    t = np.asarray(cols["t"])
    ts_ = np.array([s.t_s for s in samples])
    f = np.array([s.specific_force_body_mps2 for s in samples])
    w = np.array([s.omega_body_radps for s in samples])
    at = lambda x: np.column_stack([np.interp(t, ts_, x[:, i]) for i in range(3)])  # noqa: E731
    cab = lambda names: np.column_stack([cols[c] for c in names])  # noqa: E731
    return metrics.normalised_rms_error(at(f), at(w), cab(metrics.CAB_F_COLUMNS), cab(metrics.CAB_OMEGA_COLUMNS))


def preview(samples: Sequence[MotionSample], j: int, t_s: float, reach_s: float, pq: Callable[[int, int, float], tuple[float, float]] | None) -> list[MotionSample]:
    """A tick's preview once samples ``:j`` arrived: rows at the times of the recorded samples up
    to ``reach_s`` past the tick (as an offline run hands them: every variant sees the same
    length of future), each the latest sample with its p, q from ``pq(latest, row, h)`` (h: the
    row's time past the latest sample; None: held)."""
    last = samples[j - 1]
    out = []
    m = j
    while m < len(samples) and samples[m].t_s <= t_s + reach_s + 1e-9:
        w = last.omega_body_radps if pq is None else (*pq(j - 1, m, samples[m].t_s - last.t_s), last.omega_body_radps[2])
        out.append(MotionSample(samples[m].t_s, last.specific_force_body_mps2, w, last.attitude_rad))
        m += 1
    return out


def recorded(samples: Sequence[MotionSample], j: int, t_s: float, reach_s: float) -> Sequence[MotionSample]:
    """The recorded samples up to ``reach_s`` past the tick, all values known (an offline run)."""
    m = j
    while m < len(samples) and samples[m].t_s <= t_s + reach_s + 1e-9:
        m += 1
    return samples[j:m]


def predictors(samples: Sequence[MotionSample], target_pq: np.ndarray, smooth_hz: float | None = None) -> dict[str, Callable | None]:
    """The preview's p, q per variant: ``held`` (None), ``target`` (:func:`approach` toward the
    latest target ``target_pq[latest]``), ``future p, q`` (the recorded ones) and, with
    ``smooth_hz``, the latest p, q plus the recorded change low-passed at ``smooth_hz``."""
    w = np.array([s.omega_body_radps for s in samples])[:, :2]
    out: dict[str, Callable | None] = {
        "held": None,
        "target": lambda i, m, h: tuple(float(v) for v in approach(w[i], target_pq[i], h)),
        "future p, q": lambda i, m, h: (float(w[m, 0]), float(w[m, 1])),
    }
    if smooth_hz is not None:
        period = float(np.median(np.diff([s.t_s for s in samples])))
        slow = lowpassed(w, 1.0 / period, smooth_hz)
        out[f"future p, q below {smooth_hz:g} Hz"] = lambda i, m, h: tuple(float(v) for v in w[i] + slow[m] - slow[i])
    return out


def lowpassed(x: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    from scipy.signal import butter, filtfilt

    b, a = butter(2, cutoff_hz / (rate_hz / 2))
    return filtfilt(b, a, x, axis=0)


def ulog_runs(params: CueingParams, horizons_s: Sequence[float], log=print) -> list[tuple[str, dict]]:
    samples = list(time_window(read_ulog(ULOG), *ULOG_WINDOW_S).samples)
    u = ulog_targets()
    idx = np.clip(np.searchsorted(u["t_target"], [s.t_s for s in samples], side="right") - 1, 0, None)
    kinds = predictors(samples, u["target"][idx, :2], smooth_hz=5.0)  # the latest target at each sample, as a live link holds it
    p = params.replace(algorithm="mpc")
    runs = [("classical (causal)", params.replace(algorithm="classical"), None), ("mpc causal (connect today)", p.replace(mpc_preview_s=0.0), None)]
    for H in horizons_s:
        ph = p.replace(mpc_preview_s=H)
        reach = preview_window_s(ph)
        runs += [(f"{kind}, {H * 1e3:g} ms", ph, lambda j, t, f=f, r=reach: preview(samples, j, t, r, f)) for kind, f in kinds.items()]
        runs.append((f"future, all, {H * 1e3:g} ms", ph, lambda j, t, r=reach: recorded(samples, j, t, r)))
    out = []
    for name, pr, pv in runs:
        t0 = time.perf_counter()
        out.append((name, errors_against(causal_frames(pr, samples, pv), samples)))
        log(f"  {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return out


def error_table(rows: list[tuple[str, dict]]) -> list[str]:
    lines = ["| run | " + " | ".join(AXES) + " | geometric mean |", "| --- |" + " --- |" * (len(AXES) + 1)]
    for name, e in rows:
        lines.append(f"| {name} | " + " | ".join(f"{e[a]:.3f}" for a in AXES) + f" | {geomean(e[a] for a in AXES):.3f} |")
    return lines


def simulated_table(params: CueingParams, horizons_s: Sequence[float], quick: bool, log=print) -> list[str]:
    """The generated suite with a simulated target: the reference's p, q ``SIM_LEAD_S`` ahead."""
    from bench_latency import generated_suite

    suite = generated_suite(quick)
    p = params.replace(algorithm="mpc")
    kinds = ("held", "target", "future p, q", "future, all")
    names = ["mpc causal"] + [f"{kind}, {H * 1e3:g} ms" for H in horizons_s for kind in kinds]
    errs: dict[tuple[str, str], dict] = {}
    cases = []
    for man, samples in suite.items():
        t0 = time.perf_counter()
        samples = list(samples)
        ts_ = np.array([s.t_s for s in samples])
        w = np.array([s.omega_body_radps for s in samples])
        target = np.column_stack([np.interp(ts_ + SIM_LEAD_S, ts_, w[:, i]) for i in range(2)])
        fns = predictors(samples, target)
        fr = causal_frames(params.replace(algorithm="classical"), samples)
        cols = metrics.columns_from_frames(fr)
        ref_f = np.column_stack([cols[c] for c in metrics.REF_F_COLUMNS])
        ref_w = np.column_stack([cols[c] for c in metrics.REF_OMEGA_COLUMNS])
        cases += [(man, pair, axes) for pair, axes in PAIRS if _pair_excited(axes[0], ref_f, ref_w)]
        errs[("classical", man)] = _errors_of_frames(fr)
        errs[("mpc causal", man)] = _errors_of_frames(causal_frames(p.replace(mpc_preview_s=0.0), samples))
        for H in horizons_s:
            ph = p.replace(mpc_preview_s=H)
            reach = preview_window_s(ph)
            for kind in kinds:
                if kind == "future, all":
                    pv = lambda j, t, s=samples, r=reach: recorded(s, j, t, r)  # noqa: E731
                else:
                    pv = lambda j, t, s=samples, r=reach, f=fns[kind]: preview(s, j, t, r, f)  # noqa: E731
                errs[(f"{kind}, {H * 1e3:g} ms", man)] = _errors_of_frames(causal_frames(ph, samples, pv))
        log(f"  {man}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    lines = ["| run | geometric mean (x classical) | worst case |", "| --- | --- | --- |"]
    for name in names:
        num, den, worst = [], [], 0.0
        for man, pair, axes in cases:
            e, cl = errs[(name, man)], errs[("classical", man)]
            num += [e[a] for a in axes]
            den += [cl[a] for a in axes]
            worst = max(worst, geomean(e[a] for a in axes) / geomean(cl[a] for a in axes))
        lines.append(f"| {name} | {geomean(num) / geomean(den):.3f} | {worst:.3f} |")
    return [f"{len(cases)} cases on {len(suite)} manoeuvres{' (quick: shortened)' if quick else ''}", ""] + lines


#: the causal trade's guard settings (``mpc_guard_least_blend``) and causal rate weights
#: (``mpc_weight_rate``)
LEAST_BLENDS = (0.0, 0.25, 0.5, 1.0)
RATE_WEIGHTS = (1.0, 10.0)
#: the caps on the guard's pull onto the shadow tried beside the default (``mpc_guard_pull_max_radps2``;
#: 1000: in effect none)
PULL_CAPS = (1.0, 1.25, 2.0, 1000.0)


def causal_variants(params: CueingParams) -> dict[str, tuple[CueingParams, float]]:
    """The causal trade's runs: ``name -> (params, held preview s)`` (0: no preview)."""
    p = params.replace(algorithm="mpc", mpc_preview_s=0.0)
    out = {}
    for w in RATE_WEIGHTS:
        for L in LEAST_BLENDS:
            name = f"rate weight {w:g}, least blend {L:g}" + (" (the guard's whole hold)" if L == 0.0 else " (no guard)" if L == 1.0 else "")
            out[name] = (p.replace(mpc_weight_rate=w, mpc_guard_least_blend=L), 0.0)
    for cap in PULL_CAPS:
        name = f"rate weight 1, least blend 0.25, the pull onto the shadow at most {cap:g} rad/s^2" if cap < 1000.0 else "rate weight 1, least blend 0.25, the pull uncapped"
        out[name] = (p.replace(mpc_weight_rate=1.0, mpc_guard_least_blend=0.25, mpc_guard_pull_max_radps2=cap), 0.0)
    out["rate weight 1, least blend 0.25, held 100 ms"] = (p.replace(mpc_weight_rate=1.0, mpc_guard_least_blend=0.25), 0.1)
    return out


def held_frames(params: CueingParams, samples: Sequence[MotionSample], held_s: float) -> list:
    """:func:`causal_frames` with no preview (``held_s`` 0), or a held preview of ``held_s``."""
    if held_s <= 0.0:
        return causal_frames(params, samples)
    ph = params.replace(mpc_preview_s=held_s)
    reach = preview_window_s(ph)
    return causal_frames(ph, samples, lambda j, t: preview(samples, j, t, reach, None))


def _pair(e: dict, axes) -> float:
    """A case's error: the root sum of squares of its pair's threshold RMS (as bench_latency.py)."""
    return math.sqrt(sum(e[a] ** 2 for a in axes))


def suite_ratios(params: CueingParams, suite: dict, variants: dict, log=print) -> dict[str, tuple[float, float]]:
    """Per variant: (geometric mean over the cases, worst case) of a case's error x the causal
    classical washout's, a case a manoeuvre's excited pair scored by :func:`_pair` (as
    ``benchmarks/bench_latency.py`` scores)."""
    ratios: dict[str, list[float]] = {name: [] for name in variants}
    for man, samples in suite.items():
        t0 = time.perf_counter()
        samples = list(samples)
        fr = causal_frames(params.replace(algorithm="classical"), samples)
        cols = metrics.columns_from_frames(fr)
        ref_f = np.column_stack([cols[c] for c in metrics.REF_F_COLUMNS])
        ref_w = np.column_stack([cols[c] for c in metrics.REF_OMEGA_COLUMNS])
        cases = [axes for _, axes in PAIRS if _pair_excited(axes[0], ref_f, ref_w)]
        cl = _errors_of_frames(fr)
        for name, (p, held_s) in variants.items():
            e = _errors_of_frames(held_frames(p, samples, held_s))
            ratios[name] += [_pair(e, axes) / _pair(cl, axes) for axes in cases]
        log(f"  {man}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return {name: (geomean(r), max(r)) for name, r in ratios.items()}


def log_ratios(params: CueingParams, samples: Sequence[MotionSample], variants: dict, log=print) -> dict[str, tuple[float, float]]:
    """Per variant: each pair's error (long: f_x, q; lat: f_y, p; :func:`_pair` of the cue errors
    against the recorded aircraft, :func:`errors_against`) x the causal classical washout's."""
    cl = errors_against(causal_frames(params.replace(algorithm="classical"), samples), samples)
    out = {}
    for name, (p, held_s) in variants.items():
        t0 = time.perf_counter()
        e = errors_against(held_frames(p, samples, held_s), samples)
        out[name] = tuple(_pair(e, axes) / _pair(cl, axes) for _, axes in PAIRS)
        log(f"  {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return out


def causal_trade_lines(params: CueingParams, quick: bool) -> list[str]:
    from bench_latency import generated_suite, independent_suite

    variants = causal_variants(params)
    tune_suite = suite_ratios(params, generated_suite(quick), variants)
    check_suite = suite_ratios(params, independent_suite(), variants)
    tlog = log_ratios(params, list(read_log(TLOG).samples), variants)
    ulog = log_ratios(params, list(time_window(read_ulog(ULOG), *ULOG_WINDOW_S).samples), variants)
    lines = ["| run | generated suite (worst case) | independent flights (worst case) | tlog: long, lat | PX4 ULog: long, lat | the four log pairs' geomean |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name in variants:
        (g, w), (gi, wi) = tune_suite[name], check_suite[name]
        lines.append(f"| {name} | {g:.3f} ({w:.3f}) | {gi:.3f} ({wi:.3f}) | {tlog[name][0]:.3f}, {tlog[name][1]:.3f} "
                     f"| {ulog[name][0]:.3f}, {ulog[name][1]:.3f} | {geomean(tlog[name] + ulog[name]):.3f} |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizons", type=float, nargs="+", default=None, metavar="S", help=f"preview lengths in seconds (default {' '.join(map(str, HORIZONS_S))})")
    ap.add_argument("--simulated", action="store_true", help="also the generated suite with a simulated target (the reference's p, q 50 ms ahead)")
    ap.add_argument("--quick", action="store_true", help="with --simulated or --causal-trade: the shortened manoeuvres")
    ap.add_argument("--causal-trade", action="store_true", help="only the causal MPC's trade of mpc_guard_least_blend against held previews (about 10 minutes)")
    args = ap.parse_args()
    horizons = tuple(args.horizons) if args.horizons else HORIZONS_S
    params = CueingParams()
    if args.causal_trade:
        print(f"the causal MPC, the guard's least blend and held previews (threshold RMS; mpc_guard_least_blend default {params.mpc_guard_least_blend:g}):")
        print("\n".join([""] + causal_trade_lines(params, args.quick)))
        return 0
    tl = tlog_targets()
    print(f"{TLOG.name}: " + ", ".join(f"{k} {v}" for k, v in tl["counts"].items()))
    print("\n".join(["", "NAV_CONTROLLER_OUTPUT (nav_roll, nav_pitch) against ATTITUDE:", ""] + tlog_lead_lines(tl)))
    u = ulog_targets()
    print(f"\n{ULOG.name}: " + ", ".join(f"{k} {v:.1f} Hz" for k, v in u["rates_hz"].items()))
    print("\n".join(["", "vehicle_rates_setpoint against vehicle_angular_velocity (airborne part):", ""] + ulog_lead_lines(u)))
    rows = ulog_runs(params, horizons)
    print("\n".join(["", f"cue errors on {ULOG.name} (threshold RMS against the recorded aircraft, the cab not delayed):", ""] + error_table(rows)))
    if args.simulated:
        print("\n".join(["", f"SIMULATED: the generated suite, the target = the reference's p, q {SIM_LEAD_S * 1e3:g} ms ahead (x classical, undelayed):", ""]
                        + simulated_table(params, horizons, args.quick)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
