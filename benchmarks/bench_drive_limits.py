"""Drive limits (kinematics/drive_limits.py): what the motors are asked for, and what holding them to
a real drive's limits costs in attitude and in cue error at the head.

    python benchmarks/bench_drive_limits.py                  # every input, every algorithm
    python benchmarks/bench_drive_limits.py --quick          # a few inputs, classical and roma
    python benchmarks/bench_drive_limits.py --fly-dir DIR    # also the JSBSim cue CSVs in DIR
                                                             # (polarstar fly NAME --no-view -o DIR/NAME.csv --duration 30)
    python benchmarks/bench_drive_limits.py --set azimuth_gate_max_s=0   # another CueingParams field (limits-on run)

For each input and algorithm the cueing chain runs offline; its commanded cab attitudes go
through the drive stage. Per row: the largest motor speed (deg/s) and acceleration (deg/s^2)
over the three motors, exact continuous inverse ("before") and drive-limited ("after"); the
worst and RMS angle between the realised and the commanded attitude (deg); and the
threshold-normalised RMS cue error at the head (geometric mean over fx, fy, p, q, r, as
``polarstar compare`` scores it), computed by finite differences from the commanded attitude
(limits off) and from the realised one (limits on), and the same five normalised errors combined
in quadrature ("combined"; the geometric mean is hypersensitive to an axis whose error is near
zero with the limits off, e.g. surge on a pure sway input). Prints figures only (no assertions).
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cueing.evaluation.metrics import geometric_mean, normalised_rms_error  # noqa: E402
from cueing.evaluation.optimum import manoeuvre_suite  # noqa: E402
from cueing.params import CueingParams  # noqa: E402
from cueing.pipeline import simulate  # noqa: E402
from cueing.evaluation.scenarios import BUILTIN, onset_suite  # noqa: E402
from cueing.types import MotionSample  # noqa: E402
from kinematics import drive_limits  # noqa: E402
from kinematics.head import G_MPS2, head_cues_from_history  # noqa: E402

from bench_mpc import fly_suite  # noqa: E402  (the cue CSVs' reference columns as samples: one reader for both benchmarks)

D = math.degrees


def _samples(t, fx, fy, fz, p, q, r):
    return [MotionSample(float(t[k]), (float(fx[k]), float(fy[k]), float(fz[k])), (float(p[k]), float(q[k]), float(r[k]))) for k in range(t.size)]


def synthetic_suite(rate_hz: float = 30.0) -> dict[str, list[MotionSample]]:
    """Inputs the other suites do not have: a sway sine and a saturating input."""
    t = np.arange(0.0, 20.0, 1.0 / rate_hz)
    z = np.zeros_like(t)
    g = np.full_like(t, -G_MPS2)
    out = {"sway-sine": _samples(t, z, 2.0 * np.sin(2 * math.pi * 0.4 * t), g, z, z, z)}
    # saturating: large random steps in surge and sway, held 0.3-1.5 s, with body-rate bursts
    rng = np.random.default_rng(7)
    fx, fy, p, q, r = (np.zeros_like(t) for _ in range(5))
    k = 0
    while k < t.size:
        n = int(rng.uniform(0.3, 1.5) * rate_hz)
        fx[k : k + n] = rng.uniform(-15.0, 15.0)
        fy[k : k + n] = rng.uniform(-15.0, 15.0)
        p[k : k + n], q[k : k + n], r[k : k + n] = rng.uniform(-1.5, 1.5, size=3)
        k += n
    out["saturating"] = _samples(t, fx, fy, g, p, q, r)
    return out


def suites(quick: bool, fly_dir: Path | None) -> dict[str, list[MotionSample]]:
    out: dict[str, list[MotionSample]] = {}
    man = manoeuvre_suite()
    if quick:
        ons = onset_suite()
        out["sway-step"] = ons["sway-step"]
        out["surge-pulse-0.3s"] = ons["surge-pulse-0.3s"]
        out["turns"] = man["turns"]
        out["random"] = man["random"][: 30 * 30]
        out["saturating"] = synthetic_suite()["saturating"]
    else:
        for name, fn in BUILTIN.items():
            out[name] = fn()
        out.update(onset_suite())
        out.update({f"man:{k}": v for k, v in man.items()})
        out.update(synthetic_suite())
    if fly_dir is not None:
        out.update(fly_suite(fly_dir))
    return out


def realised_bounds(att, params: CueingParams) -> dict:
    """The realised cab motion against the platform bounds: the worst angle, XYZ rate (backward
    difference) and acceleration (second difference) over the three axes as a share of its bound,
    and the ticks where the rate is over 1.02x or the acceleration over 1.05x its bound."""
    dt = params.dt_s
    p = params
    B = np.array([p.yaw_bound_rad, p.pitch_bound_rad, p.roll_bound_rad])
    V = np.array([p.yaw_rate_bound_radps, p.pitch_rate_bound_radps, p.roll_rate_bound_radps])
    A = np.array([p.yaw_accel_bound_radps2, p.pitch_accel_bound_radps2, p.roll_accel_bound_radps2])
    x = np.vstack([np.zeros(3), att])  # from home, at rest
    v = np.diff(x, axis=0) / dt
    a = np.diff(np.vstack([np.zeros(3), v]), axis=0) / dt
    return {
        "angle_share": float(np.max(np.abs(att) / B)),
        "rate_share": float(np.max(np.abs(v) / V)),
        "accel_share": float(np.max(np.abs(a) / A)),
        "rate_over": int(np.sum(np.any(np.abs(v) > 1.02 * V, axis=1))),
        "accel_over": int(np.sum(np.any(np.abs(a) > 1.05 * A, axis=1))),
    }


def evaluate(frames_off, frames_on, params: CueingParams) -> dict:
    """Figures of one input and algorithm: ``frames_off`` the chain with the drive limits off (the
    exact inverse), ``frames_on`` with them on (see the module docstring)."""
    dt = params.dt_s
    cmd = np.array([fr.cab_rad for fr in frames_off])
    att = np.array([fr.cab_rad for fr in frames_on])
    ref_f = np.array([fr.ref_specific_force_mps2 for fr in frames_off])
    ref_w = np.array([fr.ref_omega_radps for fr in frames_off])
    m_before = np.array([fr.motors_rad for fr in frames_off])
    motors = np.array([fr.motors_rad for fr in frames_on])
    err = np.array([fr.motor_attitude_error_rad for fr in frames_on])
    # the motors start at home, at rest (the chain's initial state)
    v_before = np.diff(np.vstack([np.zeros(3), m_before]), axis=0) / dt
    a_before = np.diff(np.vstack([np.zeros(3), v_before]), axis=0) / dt
    v_after = np.diff(np.vstack([np.zeros(3), motors]), axis=0) / dt
    a_after = np.diff(np.vstack([np.zeros(3), v_after]), axis=0) / dt
    lim_v, lim_a = params.motor_speed_limit_radps, params.motor_accel_limit_radps2
    over = bool(np.any(np.abs(v_after) > lim_v * (1 + 1e-9)) or np.any(np.abs(a_after) > lim_a * (1 + 1e-9)))
    l = params.head_offset_m
    f0, w0 = head_cues_from_history(cmd[:, 0], cmd[:, 1], cmd[:, 2], dt, l)
    f1, w1 = head_cues_from_history(att[:, 0], att[:, 1], att[:, 2], dt, l)
    # the drive's own false cue: the realised attitude's specific force at the head against the
    # commanded attitude's, in the same run (largest |fx| or |fy| difference, and when)
    cmd_on = np.array([fr.cab_cmd_rad for fr in frames_on])
    fc, _ = head_cues_from_history(cmd_on[:, 0], cmd_on[:, 1], cmd_on[:, 2], dt, l)
    jolt = np.max(np.abs(f1[:, :2] - fc[:, :2]), axis=1)
    k_jolt = int(np.argmax(jolt))
    n_off = normalised_rms_error(ref_f, ref_w, f0, w0)
    n_on = normalised_rms_error(ref_f, ref_w, f1, w1)
    g_off, g_on = geometric_mean(n_off.values()), geometric_mean(n_on.values())
    # the five axes' normalised errors combined in quadrature (not hypersensitive to an axis whose
    # error is near zero with the limits off, as the geometric mean is)
    c_off = math.sqrt(sum(v * v for v in n_off.values()))
    c_on = math.sqrt(sum(v * v for v in n_on.values()))
    bounds = realised_bounds(att, params)
    return {
        **bounds,
        "v_before": D(np.max(np.abs(v_before))),
        "a_before": D(np.max(np.abs(a_before))),
        "v_after": D(np.max(np.abs(v_after))),
        "a_after": D(np.max(np.abs(a_after))),
        "over": over,
        "err_max": D(float(np.max(err))),
        "err_rms": D(float(np.sqrt(np.mean(err**2)))),
        "cue_off": g_off,
        "cue_on": g_on,
        "comb_off": c_off,
        "comb_on": c_on,
        "axes_off": n_off,
        "axes_on": n_on,
        "jolt_mps2": float(jolt[k_jolt]),
        "jolt_t_s": float(frames_on[k_jolt].t_s),
    }


def before_after(before: dict, after: dict) -> None:
    """Each run's normalised errors at the head (limits on) in another version (``before``) and in
    this one, per axis and combined in quadrature, with the rise; then the worst rise of a
    run's combined error and how many axes rose by more than 5 %."""
    print("\n| input | alg | " + " | ".join(f"{k} before -> after" for k in ("fx", "fy", "p", "q", "r")) + " | combined | rise |")
    print("| --- | --- |" + " --- |" * 7)
    rises, axes_over, axes = [], 0, 0
    for key, new in after.items():
        old = before.get(key)
        if old is None:
            continue
        name, alg = key.split("|")
        cells = []
        for k in ("fx", "fy", "p", "q", "r"):
            cells.append(f"{old[k]:.4f} -> {new[k]:.4f}")
            axes += 1
            axes_over += new[k] > 1.05 * old[k] + 1e-4
        rise = new["combined"] / old["combined"] - 1.0
        rises.append(rise)
        print(f"| {name} | {alg} | " + " | ".join(cells) + f" | {old['combined']:.4f} -> {new['combined']:.4f} | {100 * rise:+.1f} % |")
    if rises:
        print(f"\n{len(rises)} runs against the other version: combined error rose at most {100 * max(rises):+.1f} %, "
              f"geometric mean {100 * (float(np.exp(np.mean(np.log1p(rises)))) - 1):+.2f} %; "
              f"{axes_over} of {axes} axes rose by more than 5 % (and 1e-4)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a few inputs, classical and roma only")
    ap.add_argument("--only", default=None, help="comma-separated input names to run (after the suites are built)")
    ap.add_argument("--fly-dir", type=Path, default=None, help="folder of JSBSim cue CSVs")
    ap.add_argument("--algorithms", default=None, help="comma-separated (default: classical,roma,mpc; --quick: classical,roma)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="another CueingParams field for the limits-on run (a Python literal), repeatable")
    ap.add_argument("--axes", action="store_true", help="also print each run's five normalised errors, off -> on")
    ap.add_argument("--save", type=Path, default=None, help="write each run's five normalised errors (limits on) to this JSON file")
    ap.add_argument("--against", type=Path, default=None, help="a --save file of another version: print each run's errors before (that file) -> after (this run)")
    args = ap.parse_args(argv)
    algs = (args.algorithms or ("classical,roma" if args.quick else "classical,roma,mpc")).split(",")
    kw = {}
    for item in args.set:
        name, _, value = item.partition("=")
        kw[name] = ast.literal_eval(value)
    on = CueingParams(**kw)
    inputs = suites(args.quick, args.fly_dir)
    if args.only:
        keep = args.only.split(",")
        inputs = {k: v for k, v in inputs.items() if k in keep}
    print(
        f"drive limits {D(on.motor_speed_limit_radps):.0f} deg/s, {D(on.motor_accel_limit_radps2):.0f} deg/s^2; "
        f"azimuth gate {on.azimuth_gate_max_s:g} s; exact below {drive_limits.EXACT_AZIMUTH_SHARE:g} of the azimuth speed"
    )
    print("| input | alg | realised angle / rate / accel share of bound (ticks over) |  max speed deg/s before -> after | max accel deg/s^2 before -> after | att err max / rms deg | cue geomean off -> on | rise | combined off -> on | rise |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    ratios, cratios, worst, any_over, ticks_us = [], [], 0.0, False, []
    shares = [0.0, 0.0, 0.0, 0, 0]
    jolt = (0.0, "", "", 0.0)
    saved: dict[str, dict[str, float]] = {}
    for name, samples in inputs.items():
        for alg in algs:
            # the chain with the drive limits off (the exact inverse) and on (what the motors realise)
            p_on = on.replace(algorithm=alg)
            _, frames_off = simulate(p_on.replace(motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0), samples)
            t0 = time.perf_counter()
            _, frames_on = simulate(p_on, samples)
            ticks_us.append((time.perf_counter() - t0) / len(frames_on) * 1e6)
            r = evaluate(frames_off, frames_on, p_on)
            saved[f"{name}|{alg}"] = {**r["axes_on"], "combined": r["comb_on"]}
            ratios.append(r["cue_on"] / r["cue_off"])
            cratios.append(r["comb_on"] / r["comb_off"])
            worst = max(worst, r["err_max"])
            any_over |= r["over"]
            shares = [max(shares[0], r["angle_share"]), max(shares[1], r["rate_share"]), max(shares[2], r["accel_share"]), shares[3] + r["rate_over"], shares[4] + r["accel_over"]]
            if r["jolt_mps2"] > jolt[0] or not jolt[1]:
                jolt = (r["jolt_mps2"], name, alg, r["jolt_t_s"])
            print(
                f"| {name} | {alg} | {r['angle_share']:.2f} / {r['rate_share']:.2f} ({r['rate_over']}) / {r['accel_share']:.2f} ({r['accel_over']}) | {r['v_before']:.0f} -> {r['v_after']:.0f} | {r['a_before']:.0f} -> {r['a_after']:.0f} | "
                f"{r['err_max']:.2f} / {r['err_rms']:.3f} | {r['cue_off']:.3f} -> {r['cue_on']:.3f} | {100 * (ratios[-1] - 1):+.1f} % | "
                f"{r['comb_off']:.3f} -> {r['comb_on']:.3f} | {100 * (cratios[-1] - 1):+.1f} % |",
                flush=True,
            )
            if args.axes:
                print("    " + ", ".join(f"{k} {r['axes_off'][k]:.4f} -> {r['axes_on'][k]:.4f}" for k in r["axes_off"]) + f"; drive's false fx/fy at most {r['jolt_mps2']:.2f} m/s^2 (t = {r['jolt_t_s']:.2f} s)")
    if args.save is not None:
        args.save.write_text(json.dumps(saved, indent=1))
    if args.against is not None:
        before_after(json.loads(args.against.read_text()), saved)
    gm = float(np.exp(np.mean(np.log(ratios))))
    cm = float(np.exp(np.mean(np.log(cratios))))
    print(
        f"\n{len(ratios)} runs: realised motion at most {shares[0]:.2f} of its angle bound, {shares[1]:.2f} of its rate bound "
        f"({shares[3]} ticks over 1.02x), {shares[2]:.2f} of its acceleration bound ({shares[4]} ticks over 1.05x); "
        f"any motor above its limit: {'YES' if any_over else 'no'}; worst attitude error {worst:.2f} deg; "
        f"cue geomean ratio on/off: geometric mean {100 * (gm - 1):+.2f} %, worst {100 * (max(ratios) - 1):+.1f} %; "
        f"combined ratio: geometric mean {100 * (cm - 1):+.2f} %, worst {100 * (max(cratios) - 1):+.1f} %; "
        f"the drive's largest false fx/fy at the head {jolt[0]:.1f} m/s^2 ({jolt[1]}, {jolt[2]}, t = {jolt[3]:.2f} s); "
        f"chain with limits on {np.mean(ticks_us):.0f} us/tick (offline simulate, machine under load)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
