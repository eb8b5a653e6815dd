"""Cueing core figures: per-tick cost of each stage and of the whole chain, the live loop's
per-tick cost, `polarstar cue` throughput on one hour of 30 Hz input, the resampler comparison,
peak memory.

    python benchmarks/bench_core.py [--hours 1.0] [--skip-cue]
    python benchmarks/bench_core.py --live-only     # only the live loop's per-tick figures
    python benchmarks/bench_core.py --cue-only [--hours 0.1] [--cue-algorithms classical,roma,mpc]
    python benchmarks/bench_core.py --against DIR   # this tree's chain against another checkout's

``--against`` imports another checkout's ``cueing`` and ``kinematics`` beside this tree's (e.g.
``git archive main | tar -x -C /tmp/base``) and times both chains in one process, alternating
blocks of ticks over the same flight, so both see the same load on a shared machine; ten such
processes, alternating which checkout is imported first, and the median of their differences.

The cue figures run ``polarstar cue`` on generated input, then a plain csv-module yardstick (read
the same input, write as many rows of as many float columns) in the same run, and print the
ratio of the two with the load average beside it. Before them, one run per algorithm on five
minutes of input (long enough for the compiled chain) fills numba's disk cache, as any earlier
run would; its time is printed apart: on a cold cache (a fresh install, ``NUMBA_CACHE_DIR`` a new
folder) it is the one-off compile.

The live-loop figures time ``LivePipeline.step`` (what the live loop runs each tick: the feed,
the chain compiled where numba has it, the frame; cueing/live.py) and the plain-Python
``Pipeline.step`` over the same flight in alternating blocks of ticks, so both see the same load,
with the machine's floor beside them: the load average and a yardstick (a fixed pure-Python
workload, :func:`yardstick_us`) timed the same way in the same run. A figure under load scales
with the yardstick.

Targets (issues 3, 7 and 28): the live loop's tick <= 20 us (classical, roma), <= 60 us (mpc),
median on an idle machine; ``cue`` of one hour at most the yardstick's time, and >= 2000x real
time on an idle machine (classical, roma).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cueing import resample as rs  # noqa: E402
from cueing.columns import frame_values  # noqa: E402
from cueing.limits import limit_axis  # noqa: E402
from cueing.params import DEFAULT_PARAMS  # noqa: E402
from cueing.pipeline import design, initial_state, simulate, step  # noqa: E402
from cueing.roma import solve_axis_scalar  # noqa: E402
from cueing.stages import azimuth_gate  # noqa: E402
from cueing.evaluation.scenarios import aerobatic  # noqa: E402
from cueing.types import MotionSample  # noqa: E402
from kinematics import G_MPS2 as G  # noqa: E402
from kinematics import MotorState, continuous_inverse_step, head_cues  # noqa: E402
from kinematics import drive_limits  # noqa: E402


def timed(fn, n=20000):
    ts = []
    pc = time.perf_counter_ns
    for _ in range(n):
        t0 = pc()
        fn()
        ts.append(pc() - t0)
    ts = np.array(ts) / 1000.0
    return float(np.median(ts)), float(np.percentile(ts, 99))


def arrived(samples, i: int, t_s: float):
    """The samples from index ``i`` that have arrived by ``t_s``, and the index after them."""
    j = i
    while j < len(samples) and samples[j].t_s <= t_s:
        j += 1
    return samples[i:j], j


def chain_cost(params, samples):
    """Median and p99 (us) of one full step over a real flight (samples delivered as they come)."""
    coeffs = design(params)
    st = initial_state(params)
    t0 = samples[0].t_s
    i = 0
    costs = []
    pc = time.perf_counter_ns
    for k in range(int((samples[-1].t_s - t0) / params.dt_s)):
        t = t0 + k * params.dt_s
        batch, i = arrived(samples, i, t)
        a = pc()
        st, _ = step(params, st, t, batch, coeffs)
        costs.append(pc() - a)
    c = np.array(costs) / 1000.0
    return float(np.median(c)), float(np.percentile(c, 99))


def yardstick_us(n: int = 20000) -> float:
    """Median time (us) of a fixed pure-Python workload of about a live tick's Python part (a
    hundred float operations and a frozen dataclass of tuples), timed as the ticks are: the
    machine's floor for the live-loop figures."""
    import math
    from dataclasses import dataclass

    @dataclass(frozen=True, slots=True)
    class Row:
        a: tuple
        b: tuple
        c: float

    def work():
        x = 0.1
        for k in range(25):
            x = math.sqrt(x * x + 0.5 * k) - 0.25 * x
        return Row((x, x, x), (k, k, k), x)

    return timed(work, n)[0]


def live_cost(params, samples, chain, block: int = 100) -> dict[str, tuple[float, float]]:
    """Median and p99 (us) of one tick of the live loop's pipeline (``LivePipeline`` on ``chain``)
    and of the plain-Python ``Pipeline``, stepped over ``samples`` in alternating blocks of
    ``block`` ticks (the same load on both); the MPC with ``mpc_preview_s > 0`` is handed the
    samples of its preview window ahead of each tick, as a scripted flight's runtime hands them.
    Their frames are checked equal."""
    from cueing.live import LivePipeline
    from cueing.pipeline import Pipeline, preview_window_s

    pipes = {"live": LivePipeline(params, chain=chain), "python": Pipeline(params)}
    costs: dict[str, list[int]] = {k: [] for k in pipes}
    t0 = samples[0].t_s
    n_ticks = int((samples[-1].t_s - t0) / params.dt_s)
    index = {k: 0 for k in pipes}
    last = {}
    pc = time.perf_counter_ns
    order = ["live", "python"]
    look = preview_window_s(params)
    for start in range(0, n_ticks, block):
        order.reverse()
        for k in order:
            pipe, cc, i = pipes[k], costs[k], index[k]
            for tick in range(start, min(start + block, n_ticks)):
                t = t0 + tick * params.dt_s
                batch, i = arrived(samples, i, t)
                ahead = samples[i : arrived(samples, i, t + look)[1]] if look > 0.0 else ()
                a = pc()
                frame = pipe.step(t, batch, ahead)
                cc.append(pc() - a)
            index[k], last[k] = i, frame
        if params.algorithm == "mpc":  # its compiled tick agrees within 1e-9, not to the bit (tests/test_live_compiled.py)
            a, b = (np.array([v for v in frame_values(last[k]) if isinstance(v, float)]) for k in ("live", "python"))
            assert np.allclose(a, b, rtol=0, atol=1e-9), "the live pipeline's frames differ from the Python pipeline's"
        else:
            assert last["live"] == last["python"], "the live pipeline's frames differ from the Python pipeline's"
    return {k: (float(np.median(v)) / 1000.0, float(np.percentile(v, 99)) / 1000.0) for k, v in costs.items()}


def live_figures() -> None:
    """The live loop's per-tick figures: classical, roma, the causal mpc and the mpc with 1 s of
    preview on the aerobatic flight."""
    from cueing import live

    a = time.perf_counter()
    chain = live.load(compile=True)
    print(f"\nthe live loop's tick (LivePipeline.step: feed, chain, frame), aerobatic flight (us): median, p99; "
          f"the plain-Python pipeline beside it (alternating blocks); compiled chain {'loaded' if chain is not None else 'NOT available'} in {time.perf_counter() - a:.1f} s")
    print(f"  machine floor: load average {os.getloadavg()[0]:.2f}, yardstick {yardstick_us():.2f} us")
    flight = aerobatic()
    for alg, preview_s, target in (("classical", 0.0, 20), ("roma", 0.0, 20), ("mpc", 0.0, 60), ("mpc", 1.0, 60)):
        res = live_cost(DEFAULT_PARAMS.replace(algorithm=alg, mpc_preview_s=preview_s), flight, chain)
        (med, p99), (py_med, py_p99) = res["live"], res["python"]
        name = f"{alg} {preview_s:g} s" if preview_s > 0.0 else alg
        print(f"  live loop tick, {name:9s} {med:7.2f} {p99:7.2f}   plain Python {py_med:7.2f} {py_p99:7.2f}   target <= {target} us median (idle)")
    print(f"  machine floor after: load average {os.getloadavg()[0]:.2f}, yardstick {yardstick_us():.2f} us")


def _chain_pair_cost(first_tree: str, second_tree: str, block: int = 100) -> dict[str, dict[str, float]]:
    """One process: the chains of two checkouts imported side by side (``first_tree`` first), each
    ``step`` timed over the aerobatic flight in alternating blocks of ``block`` ticks; the median
    per-tick cost (us) per algorithm and tree."""
    import importlib

    def load(tree: str):
        for name in [m for m in sys.modules if m.split(".")[0] in ("cueing", "kinematics")]:
            del sys.modules[name]
        sys.path.insert(0, tree)
        try:
            pipeline = importlib.import_module("cueing.pipeline")
            params = importlib.import_module("cueing.params").DEFAULT_PARAMS
            try:
                flight = importlib.import_module("cueing.evaluation.scenarios").aerobatic()
            except ImportError:  # a checkout from before cueing/evaluation/
                flight = importlib.import_module("cueing.scenarios").aerobatic()
        finally:
            sys.path.remove(tree)
        return pipeline, params, flight

    chains = {tree: load(tree) for tree in (first_tree, second_tree)}
    out: dict[str, dict[str, float]] = {}
    for alg in ("classical", "roma"):
        costs: dict[str, list[int]] = {k: [] for k in chains}
        runs = {}
        for k, (pipeline, defaults, flight) in chains.items():
            p = defaults.replace(algorithm=alg)
            runs[k] = [pipeline.step, p, pipeline.design(p), pipeline.initial_state(p), 0, flight]
        flight = runs[first_tree][5]
        t0 = flight[0].t_s
        n_ticks = int((flight[-1].t_s - t0) / 0.01)
        order = [first_tree, second_tree]
        pc = time.perf_counter_ns
        for start in range(0, n_ticks, block):
            order.reverse()
            for k in order:
                step_fn, p, c, st, i, samples = runs[k]
                cc = costs[k]
                for tick in range(start, min(start + block, n_ticks)):
                    t = t0 + tick * 0.01
                    batch, i = arrived(samples, i, t)
                    a = pc()
                    st, _ = step_fn(p, st, t, batch, c)
                    cc.append(pc() - a)
                runs[k][3], runs[k][4] = st, i
        out[alg] = {k: float(np.median(v)) / 1000.0 for k, v in costs.items()}
    return out


def chain_cost_against(other_tree: str, processes: int = 10) -> dict[str, tuple[float, float, float]]:
    """This tree's ``step`` against ``other_tree``'s: ``processes`` runs of :func:`_chain_pair_cost`,
    each in its own process, alternating which tree is imported first (a fixed order biases the
    comparison by about a microsecond). Per algorithm: median cost here, there (us), and the
    median of the per-process differences."""
    import json
    import subprocess

    here = str(Path(__file__).resolve().parents[1])
    other = str(Path(other_tree).resolve())
    code = "import json, sys; sys.path.insert(0, sys.argv[3]); import bench_core as b; print(json.dumps(b._chain_pair_cost(sys.argv[1], sys.argv[2])))"
    this_c: dict[str, list[float]] = {"classical": [], "roma": []}
    other_c: dict[str, list[float]] = {"classical": [], "roma": []}
    diff: dict[str, list[float]] = {"classical": [], "roma": []}
    for r in range(processes):
        first, second = (other, here) if r % 2 == 0 else (here, other)
        run = subprocess.run([sys.executable, "-c", code, first, second, str(Path(__file__).resolve().parent)], capture_output=True, text=True, check=True)
        res = json.loads(run.stdout.strip().splitlines()[-1])
        for alg, by_tree in res.items():
            this_c[alg].append(by_tree[here])
            other_c[alg].append(by_tree[other])
            diff[alg].append(by_tree[here] - by_tree[other])
    return {alg: (float(np.median(this_c[alg])), float(np.median(other_c[alg])), float(np.median(diff[alg]))) for alg in diff}


def stage_costs():
    rstate = rs.ResamplerState()
    for k in range(4):
        rstate = rs.push(rstate, k / 30, rs.MotionRow(k / 30, 0.1, 0.2, -G, 0.01, 0.02, 0.03))
    rows = {}
    rows["resample (read, linear)"] = timed(lambda: rs.read(rstate, 0.09, "linear"))
    rows["ROMA solve_axis x3"] = timed(lambda: (solve_axis_scalar(0.1, 0.12, 3.0, 0.09, 0.5, 1.0, 0.01), solve_axis_scalar(0.1, 0.12, 3.0, 0.09, 0.5, 1.0, 0.01), solve_axis_scalar(0.1, 0.12, 3.0, 0.09, 0.5, 1.0, 0.01)))
    rows["platform limits x3"] = timed(lambda: (limit_axis(0.2, 0.1, 0.3, 0.5, 1.0, 5.0, 0.01), limit_axis(0.2, 0.1, 0.3, 0.5, 1.0, 5.0, 0.01), limit_axis(0.2, 0.1, 0.3, 0.5, 1.0, 5.0, 0.01)))
    ms = MotorState((0.1, 0.2, 0.3))
    rows["continuous inverse kinematics"] = timed(lambda: continuous_inverse_step(ms, 0.1, 0.12, -0.05, 0.01))
    dp = drive_limits.DEFAULT_DRIVE_PARAMS
    tilted = drive_limits.initial_state(0.1, 0.12, -0.05)._replace(exact=True)
    rows["drive limits (exact tick)"] = timed(lambda: drive_limits.step(dp, tilted, 0.1, 0.1201, -0.05, (0.0, 0.01, 0.0), (0.0, 0.0, 0.0)))
    near = drive_limits.DriveState(tilt_cmd=(0.001, 0.0))
    rows["drive limits (leaving level)"] = timed(lambda: drive_limits.step(dp, near, 0.0, 0.0, 0.01), n=2000)
    swinging = drive_limits.DriveState(m_rad=(0.0, 0.3, 0.3), speed_radps=(0.0, 3.0, 3.0), goal_rad=(0.0, 0.3, 0.3))
    rows["drive limits (azimuth swing, level)"] = timed(lambda: drive_limits.step(dp, swinging, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.5))
    rows["azimuth gate (at rest at level)"] = timed(lambda: azimuth_gate(DEFAULT_PARAMS, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.01), 0.3, 3.0, 4))
    rows["azimuth gate (tilted: no-op)"] = timed(lambda: azimuth_gate(DEFAULT_PARAMS, (0.0, 0.1, 0.0), (0.0, 0.0, 0.0), (0.0, 0.1, 0.01), 0.3, 0.0, 0))
    rows["cue evaluation at the head"] = timed(lambda: head_cues((0.1, 0.12, -0.05), (0.1, 0.2, 0.3), (1.0, 2.0, 3.0), 0.55))
    return rows


#: the links the resampler comparison delivers the samples over (arrival = loop time a sample is
#: seen): "offline" as ``polarstar cue`` (each sample at its own time), "smooth" (1-3 ms transport,
#: as loopback), "bursty" (held and sent every 0.4 s, as a radio link or a busy autopilot does)
LINKS = ("offline", "smooth", "bursty")
BURST_S = 0.4


def _arrivals(src_t: np.ndarray, link: str, rng) -> np.ndarray:
    if link == "smooth":
        return src_t + rng.uniform(0.001, 0.003, src_t.size)
    if link == "bursty":
        return np.ceil(src_t / BURST_S) * BURST_S + 0.001
    raise ValueError(link)


def _over_link(params, samples, arrivals, t_start_s: float, t_end_s: float):
    """The chain ticking on its grid, each sample handed over at the first tick at or after its arrival."""
    coeffs = design(params)
    st = initial_state(params)
    frames = []
    i, n = 0, len(samples)
    while i < n and arrivals[i] < t_start_s:
        i += 1
    for k in range(int(round((t_end_s - t_start_s) / params.dt_s)) + 1):
        t = t_start_s + k * params.dt_s
        j = i
        while j < n and arrivals[j] <= t + 1e-9:
            j += 1
        st, f = step(params, st, t, samples[i:j], coeffs)
        frames.append(f)
        i = j
    return frames


def _lag_s(tt: np.ndarray, y: np.ndarray, t: np.ndarray, sig: np.ndarray) -> float:
    """The delay of ``y`` behind the true signal: the lag (1 ms steps, 0-0.8 s) of best correlation."""
    best, best_lag = -2.0, 0.0
    for lag in np.arange(0.0, 0.8, 0.001):
        c = float(np.corrcoef(y, np.interp(tt - lag, t, sig))[0, 1])
        if c > best:
            best, best_lag = c, float(lag)
    return best_lag


def resampler_comparison(noise_mps2: float = 0.0, link: str = "offline", playout: bool = True, modes=("hold", "linear", "extrapolate"), **playout_params):
    """Each resampler against the true signal: delay (the lag of best correlation), reference
    error, the end-to-end cue difference against the chain fed the true signal at 100 Hz (as
    ``polarstar cue``, no delay), the roughness of the reference (what the high-pass onset channel
    amplifies) and of the cue at the head. ``noise_mps2``: white measurement noise on the source
    samples, as a real IMU has; ``link``: one of :data:`LINKS`; ``playout``: the playout buffer on
    (``playout_params`` override its parameters) or off (``playout_max_s = 0``)."""
    hz_true, hz_src = 1000.0, 30.0
    t = np.arange(0, 60, 1 / hz_true)
    rng = np.random.default_rng(2)
    sig = sum(a * np.sin(w * t + ph) for a, w, ph in zip(rng.uniform(0.2, 1.0, 6), rng.uniform(0.5, 12, 6), rng.uniform(0, 6, 6)))
    sig = sig + 1.5 * (np.sin(0.4 * t) > 0)  # onsets
    src_t = np.arange(0, 60, 1 / hz_src) + rng.uniform(0, 0.004, int(60 * hz_src))  # timestamp jitter 0-4 ms
    src_t.sort()
    src = np.interp(src_t, t, sig) + noise_mps2 * rng.normal(size=src_t.size)
    samples = [MotionSample(float(tt), (float(v), 0.0, -G), (0.0, 0.0, 0.0)) for tt, v in zip(src_t, src)]
    truth = [MotionSample(float(tt), (float(v), 0.0, -G), (0.0, 0.0, 0.0)) for tt, v in zip(t[::10], sig[::10])]
    _, ideal = simulate(DEFAULT_PARAMS.replace(resampler="hold"), truth, t_start_s=1.0, t_end_s=59.0)
    ideal_fx = np.array([f.cab_specific_force_mps2[0] for f in ideal])
    arrivals = None if link == "offline" else _arrivals(src_t, link, np.random.default_rng(3))
    out = {}
    for mode in modes:
        p = DEFAULT_PARAMS.replace(resampler=mode, **(playout_params if playout else {"playout_max_s": 0.0}))
        if arrivals is None:
            _, fr = simulate(p, samples, t_start_s=1.0, t_end_s=59.0)
        else:
            fr = _over_link(p, samples, arrivals, 1.0, 59.0)
        tt = np.array([f.t_s for f in fr])
        ref = np.array([f.ref_specific_force_mps2[0] for f in fr])
        settled = tt >= 5.0  # the playout delay found
        err_ref = float(np.sqrt(np.mean((ref - np.interp(tt, t, sig)) ** 2)))
        cab = np.array([f.cab_specific_force_mps2[0] for f in fr])
        n = min(cab.size, ideal_fx.size)
        err_cue = float(np.sqrt(np.mean((cab[:n] - ideal_fx[:n]) ** 2)))
        rough = float(np.sqrt(np.mean(np.diff(ref, 2) ** 2)))
        rough_cab = float(np.sqrt(np.mean(np.diff(cab, 2) ** 2)))
        playout_ms = 1000.0 * float(np.mean([f.playout_delay_s for f in fr]))
        lag = _lag_s(tt[settled], ref[settled], t, sig)
        shifted = np.interp(tt[settled] - lag, t, sig)
        out[mode] = {
            "delay_ms": 1000.0 * lag,
            "correlation": float(np.corrcoef(ref[settled], shifted)[0, 1]),
            "shape_rmse": float(np.sqrt(np.mean((ref[settled] - shifted) ** 2))),
            "playout_ms": playout_ms,
            "ref_rmse": err_ref,
            "cue_rmse": err_cue,
            "roughness": rough,
            "cab_roughness": rough_cab,
        }
    return out


RESAMPLER_HEADER = "  mode         delay ms (playout)  corr   shape RMSE  ref RMSE  cue RMSE vs 100 Hz input  roughness ref / cue at head"


def resampler_line(mode: str, r: dict) -> str:
    return (
        f"  {mode:12s} {r['delay_ms']:6.0f}   ({r['playout_ms']:4.0f})   {r['correlation']:5.3f}  {r['shape_rmse']:7.3f}    {r['ref_rmse']:7.3f}   {r['cue_rmse']:8.3f}"
        f"                  {r['roughness']:7.4f} / {r['cab_roughness']:.4f}"
    )


def write_cue_input(path: Path, hours: float) -> None:
    """``hours`` of 30 Hz cue CSV input (t p q r fx fy fz): slow sines and noise."""
    n = int(hours * 3600 * 30)
    t = np.arange(n) / 30.0
    rng = np.random.default_rng(0)
    with path.open("w") as fh:
        fh.write("t,p,q,r,fx,fy,fz\n")
        cols = [t, 0.2 * np.sin(0.3 * t), 0.1 * np.sin(0.17 * t), 0.05 * np.sin(0.05 * t), 2 * np.sin(0.11 * t) + 0.3 * rng.normal(size=n), np.sin(0.07 * t), -G + 0.2 * rng.normal(size=n)]
        for row in zip(*cols):
            fh.write(",".join(repr(float(v)) for v in row) + "\n")


def csv_yardstick(src: Path, dst: Path, rows: int, columns: int) -> float:
    """Seconds a plain Python ``csv``-module job takes: read ``src`` (every field as a float), then
    write ``rows`` rows of ``columns`` floats (varied, full-precision values) to ``dst``."""
    import csv

    a = time.perf_counter()
    with src.open(newline="") as fh:
        reader = csv.reader(fh)
        next(reader)
        data = [[float(v) for v in row] for row in reader]
    values = [float(v) for v in np.random.default_rng(1).normal(size=columns)]
    with dst.open("w", newline="") as fh:
        writer = csv.writer(fh)
        for k in range(rows):
            x = data[k % len(data)][1]
            writer.writerow([v * x for v in values])
    return time.perf_counter() - a


def cue_throughput(hours: float, algorithms=("classical", "roma")) -> list[tuple[str, float, float, float, float]]:
    """``polarstar cue`` on ``hours`` of 30 Hz input, and the csv yardstick (:func:`csv_yardstick`,
    as many rows and columns as the cue output) in the same run, after each algorithm. Per
    algorithm: (name, x real time, seconds, yardstick seconds, load average)."""
    from app.cli import main
    from cueing.columns import OUTPUT_COLUMNS
    from cueing.offline import COMPILE_MIN_TICKS

    out = []
    with tempfile.TemporaryDirectory() as d:
        # first, untimed as a figure: a run just long enough for the compiled chain, per algorithm,
        # so that numba's disk cache holds what the timed runs load (a cold cache compiles it once)
        warm, warm_s = Path(d) / "warm.csv", 1.25 * COMPILE_MIN_TICKS * DEFAULT_PARAMS.dt_s
        write_cue_input(warm, warm_s / 3600)
        for alg in algorithms:
            a = time.perf_counter()
            assert main(["cue", str(warm), "-o", str(Path(d) / f"warm-{alg}.csv"), "--algorithm", alg, "-q"]) == 0
            print(f"  {alg:9s} first run of {warm_s:.0f} s of input (loads the compiled chain, or compiles it on a cold cache): {time.perf_counter() - a:.2f} s", flush=True)
        src = Path(d) / "in.csv"
        write_cue_input(src, hours)
        for alg in algorithms:
            dst = Path(d) / f"out-{alg}.csv"
            a = time.perf_counter()
            rc = main(["cue", str(src), "-o", str(dst), "--algorithm", alg, "-q"])
            el = time.perf_counter() - a
            assert rc == 0
            with dst.open() as fh:
                n_rows = sum(1 for _ in fh) - 1
            yard = csv_yardstick(src, Path(d) / "yardstick.csv", n_rows, len(OUTPUT_COLUMNS))
            out.append((alg, hours * 3600 / el, el, yard, os.getloadavg()[0]))
    return out


def cue_figures(args) -> None:
    print(f"\npolarstar cue on {args.hours:g} h of 30 Hz input (CSV in and out), against a plain csv-module yardstick in the same run "
          "(read the input, write as many rows of as many float columns); targets: at most the yardstick's time, >= 2000x real time idle", flush=True)
    for alg, x, el, yard, load in cue_throughput(args.hours, ("classical", "roma") if not args.cue_algorithms else tuple(args.cue_algorithms.split(","))):
        print(f"  {alg:9s} {el:6.2f} s = {x:5.0f}x real time; yardstick {yard:6.2f} s; ratio {el / yard:.2f} of the yardstick   (load average {load:.2f})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--skip-cue", action="store_true")
    ap.add_argument("--cue-only", action="store_true", help="only the polarstar cue figures (and the yardstick)")
    ap.add_argument("--cue-algorithms", default="", metavar="A,B", help="the algorithms of the cue figures (default classical,roma)")
    ap.add_argument("--live-only", action="store_true", help="only the live loop's per-tick figures")
    ap.add_argument("--against", metavar="DIR", help="time this tree's chain against the checkout in DIR (one process, alternating), and stop")
    args = ap.parse_args()
    if args.against:
        print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; per-tick median (us), this tree vs {args.against}")
        for alg, (this, other, difference) in chain_cost_against(args.against).items():
            print(f"  whole chain, {alg:9s} (aerobatic)  this {this:7.2f}  other {other:7.2f}  difference (median of 10 processes) {difference:+.2f}")
        return
    print(f"machine: {os.cpu_count()} cores, python {sys.version.split()[0]}, load average {os.getloadavg()[0]:.2f}")
    if args.cue_only:
        cue_figures(args)
        return
    if args.live_only:
        live_figures()
        return
    print("\nper-tick cost of each stage (us): median, p99")
    for name, (med, p99) in stage_costs().items():
        print(f"  {name:32s} {med:7.2f} {p99:7.2f}")
    flight = aerobatic()
    for alg in ("classical", "roma"):
        med, p99 = chain_cost(DEFAULT_PARAMS.replace(algorithm=alg), flight)
        print(f"  whole chain, {alg:9s} (aerobatic)  {med:7.2f} {p99:7.2f}   target <= 50 us median")
        med, p99 = chain_cost(DEFAULT_PARAMS.replace(algorithm=alg, motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0), flight)
        print(f"    the same, drive limits off       {med:7.2f} {p99:7.2f}")
    live_figures()
    for noise in (0.0, 0.1, 0.3):
        print(f"\nresampler, offline (30 Hz source, 0-4 ms timestamp jitter, onset-rich signal, noise {noise} m/s^2 RMS):")
        print(RESAMPLER_HEADER)
        for mode, r in resampler_comparison(noise).items():
            print(resampler_line(mode, r))
    for link in ("smooth", "bursty"):
        for noise in (0.0, 0.1):
            for playout in (False, True):
                print(f"\nresampler over a {link} link{' (every %g s)' % BURST_S if link == 'bursty' else ' (1-3 ms)'}, noise {noise} m/s^2, playout buffer {'on' if playout else 'off'}:")
                print(RESAMPLER_HEADER)
                for mode, r in resampler_comparison(noise, link, playout).items():
                    print(resampler_line(mode, r))
    print(f"\nresampler over a bursty link (every {BURST_S:g} s), noise 0.1 m/s^2, linear, the playout buffer bounded by playout_max_s:")
    print(RESAMPLER_HEADER)
    for bound in (0.1, 0.2, 0.3):
        print(resampler_line(f"max {bound:g} s", resampler_comparison(0.1, "bursty", True, modes=("linear",), playout_max_s=bound)["linear"]))
    if not args.skip_cue:
        cue_figures(args)
    print(f"\npeak memory (max RSS): {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
