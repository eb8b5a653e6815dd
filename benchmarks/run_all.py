"""The performance record: run every benchmark, one after another, and print one table.

    python benchmarks/run_all.py            # the full record (about 8 minutes)
    python benchmarks/run_all.py --quick    # shorter runs, same table (about 2 minutes)

Each benchmark runs in its own process (no two compete for the 2 cores); their whole output goes
to ``benchmarks/last_run.log``. The table gives each figure with its target (issues 3, 4, 6, 7, 9,
28) and whether it was met in this run. Peak memory is ``bench_memory.py``'s: polarstar's own
processes sampled apart (the live loop's, the dashboard's, a cue and its writer), not the
benchmarks' processes, which hold their own workloads besides.

So that a record says how idle the machine was, it prints the load average (1, 5, 15 min) at the
start and at the end, and beside the loop figures the floor: the same figures for an empty 10 ms
loop measured just before at the same priority, the priority the loop ran at, and the load
average before and after each loop run (all from ``bench_loop.py``'s ``record [...]:`` line). A
loop figure near its floor is the machine's, not polarstar's.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import threading
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run(script: str, *args: str, timeout_s: float = 900.0) -> tuple[str, float]:
    """Output and peak RSS (MB) of one benchmark process (its own, not its children's)."""
    proc = subprocess.Popen([sys.executable, str(HERE / script), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=HERE.parent)
    timer = threading.Timer(timeout_s, proc.kill)
    timer.start()
    try:
        out = proc.stdout.read()
        _, status, usage = os.wait4(proc.pid, 0)  # reap it ourselves: its own rusage
    finally:
        timer.cancel()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        out += f"\n[run_all: {script} exited with status {proc.returncode}]\n"
    return out, usage.ru_maxrss / 1024


def loop_record(text: str) -> dict[str, str]:
    """The ``key=value`` fields of bench_loop.py's last ``record [variant]: ...`` line (empty if none)."""
    lines = re.findall(r"^record \[[^\]]*\]: (.*)$", text, re.MULTILINE)
    return dict(re.findall(r"(\w+)=(\S+)", lines[-1])) if lines else {}


def number(fields: dict[str, str], key: str) -> float | None:
    try:
        return float(fields[key])
    except (KeyError, ValueError):
        return None


def find(pattern: str, text: str, group: int = 1) -> float | None:
    m = re.search(pattern, text, re.MULTILINE)
    return float(m.group(group)) if m else None


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    q = args.quick
    load_start = os.getloadavg()
    print(f"load average at the start: {load_start[0]:.2f} {load_start[1]:.2f} {load_start[2]:.2f} (1, 5, 15 min)", file=sys.stderr, flush=True)
    log = [f"load average at the start: {load_start[0]:.2f} {load_start[1]:.2f} {load_start[2]:.2f} (1, 5, 15 min)"]
    rows: list[tuple[str, float | str | None, str, str, str]] = []  # label, value, unit, target-text, met?

    def add(label, value, unit, target=None, ok=None):
        met = "" if ok is None or value is None or isinstance(value, str) else ("yes" if ok(value) else "NO")
        rows.append((label, value, unit, target or "", met))

    steps = [
        ("bench_core.py", ["--hours", "0.25" if q else "1"]),
        ("bench_jsbsim.py", ["--repeat", "1" if q else "3"]),
        ("bench_mavlink.py", ["--seconds", "5" if q else "10"]),
        ("bench_loop.py", ["--seconds", "20" if q else "120", "--baseline-seconds", "5" if q else "10"]),
        ("bench_loop.py", ["--seconds", "10" if q else "30", "--no-view", "--baseline-seconds", "0"]),
        ("bench_mpc.py", []),
        ("bench_memory.py", ["--live", "10" if q else "15"]),
        ("bench_memory.py", ["--rows", "1e6"]),
    ]
    outputs: dict[str, str] = {}
    rss: dict[str, float] = {}
    for script, a in steps:
        if not (HERE / script).exists():
            continue
        key = script + (" --no-view" if "--no-view" in a else " --live" if "--live" in a else "")
        print(f"running {script} {' '.join(a)} ...", file=sys.stderr, flush=True)
        out, mb = run(script, *a)
        outputs[key], rss[key] = out, mb
        log.append(f"===== {script} {' '.join(a)}  (peak RSS {mb:.0f} MB)\n{out}")
    load_end = os.getloadavg()
    log.append(f"load average at the end: {load_end[0]:.2f} {load_end[1]:.2f} {load_end[2]:.2f} (1, 5, 15 min)")
    (HERE / "last_run.log").write_text("\n".join(log))

    core = outputs.get("bench_core.py", "")
    for stage in ("resample \\(read, linear\\)", "ROMA solve_axis x3", "platform limits x3", "continuous inverse kinematics", "cue evaluation at the head"):
        v = find(rf"^\s+{stage}\s+([\d.]+)\s+([\d.]+)", core)
        add(f"stage: {stage.replace(chr(92), '')} (median)", v, "us")
    for alg in ("classical", "roma"):
        med = find(rf"whole chain, {alg}\s+\(aerobatic\)\s+([\d.]+)", core)
        p99 = find(rf"whole chain, {alg}\s+\(aerobatic\)\s+[\d.]+\s+([\d.]+)", core)
        add(f"whole chain per tick, {alg} (median)", med, "us", "<= 50 us", lambda v: v <= 50)
        add(f"whole chain per tick, {alg} (p99)", p99, "us")
    add("live loop: machine floor, yardstick (a fixed pure-Python workload)", find(r"machine floor: load average [\d.]+, yardstick ([\d.]+) us", core), "us")
    for alg, target in (("classical", 20), ("roma", 20), ("mpc", 60)):
        med = find(rf"live loop tick, {alg}\s+([\d.]+)", core)
        add(f"live loop tick, {alg} (median)", med, "us", f"<= {target} us", lambda v, t=target: v <= t)
        add(f"live loop tick, {alg} (p99)", find(rf"live loop tick, {alg}\s+[\d.]+\s+([\d.]+)", core), "us")
    for alg in ("classical", "roma"):  # bench_core's cue lines: "  classical   1.36 s =  2649x real time; yardstick  14.03 s; ratio 0.10 ..."
        cue = rf"^\s+{alg}\s+([\d.]+) s =\s+(\d+)x real time; yardstick\s+([\d.]+) s; ratio ([\d.]+)"
        add(f"polarstar cue, one hour of 30 Hz input, {alg}", find(cue, core, 2), "x real time", ">= 2000x", lambda v: v >= 2000)
        add(f"the same, its time over a plain csv-module yardstick's in the same run ({find(cue, core, 3) or 'n/a'} s)", find(cue, core, 4), "",
            "<= 1", lambda v: v <= 1)
    js = outputs.get("bench_jsbsim.py", "")
    add("JSBSim alone (c172x)", find(r"JSBSim alone.*?(\d+)x real time", js), "x real time")
    add("headless fly with CSV (JSBSim + cueing)", find(r"headless fly \+ cue CSV.*?(\d+)x real time", js), "x real time", ">= 100x", lambda v: v >= 100)
    mav = outputs.get("bench_mavlink.py", "")
    add("MAVLink datagram -> motor command (p50)", find(r"p50 ([\d.]+) ms\s+p99", mav), "ms")
    add("MAVLink datagram -> motor command (p99)", find(r"p99 ([\d.]+) ms\s+max", mav), "ms", "<= 15 ms", lambda v: v <= 15)
    for key, label in (("bench_loop.py", "with JSBSim + dashboard + browser"), ("bench_loop.py --no-view", "with JSBSim, no dashboard")):
        lo = outputs.get(key, "")
        if not lo:
            continue
        rec = loop_record(lo)
        add(f"loop priority, {label}", rec.get("priority"), "")
        add(f"load average before / after the run {label}", f"{rec.get('load_before', 'n/a')} / {rec.get('load_after', 'n/a')}" if rec else None, "")
        if rec.get("floor_p99_us", "n/a") != "n/a":
            add(f"floor: empty 10 ms loop jitter p99 (before the run {label}, same priority)", number(rec, "floor_p99_us"), "us")
            add(f"floor: empty 10 ms loop jitter max (before the run {label}, same priority)", number(rec, "floor_max_us"), "us")
            add(f"floor: empty 10 ms loop missed ticks (before the run {label})", number(rec, "floor_missed"), "")
        add(f"loop jitter p50, {label}", number(rec, "p50_us"), "us")
        add(f"loop jitter p99, {label}", number(rec, "p99_us"), "us", "<= 500 us", lambda v: v <= 500)
        add(f"loop jitter max, {label}", number(rec, "max_us"), "us")
        add(f"loop overruns, {label}", number(rec, "overruns"), "", "0", lambda v: v == 0)
        add(f"loop missed ticks, {label}", number(rec, "missed_ticks"), "", "0", lambda v: v == 0)
        add(f"loop tick duration p99, {label}", number(rec, "tick_p99_us"), "us")
        if "--no-view" not in key:
            add("dashboard refresh", number(rec, "refresh_hz"), "Hz", ">= 30 Hz", lambda v: v >= 30)
            add("CPU of the browser (one headless chromium)", number(rec, "cpu_browser_pct"), "% of a core")
            add("CPU of the dashboard process", number(rec, "cpu_dashboard_pct"), "% of a core")
    mpc = outputs.get("bench_mpc.py", "")
    if mpc:
        add("mpc per tick, both axes (median)", find(r"median\s*[=:]?\s*([\d.]+)\s*(?:us|µs)", mpc), "us", "<= 1000 us", lambda v: v <= 1000)
        add("mpc per tick, both axes (p99)", find(r"p99\s*[=:]?\s*([\d.]+)\s*(?:us|µs)", mpc), "us", "<= 2000 us", lambda v: v <= 2000)
    # peak memory of polarstar's own processes (bench_memory.py samples them apart); the other
    # benchmarks' processes hold their own workloads besides (the MPC benchmark's offline optimum
    # over a whole suite is listed apart, as a benchmark workload)
    live = outputs.get("bench_memory.py --live", "")
    add("peak memory, live loop process (fly with the dashboard, JSBSim, the default algorithm)", find(r"loop process (\d+) MB", live), "MB", "<= 150 MB", lambda v: v <= 150)
    add("peak memory, dashboard process (its own, beside the loop's)", find(r"dashboard process (\d+) MB", live), "MB", "<= 150 MB", lambda v: v <= 150)
    cue_mem = outputs.get("bench_memory.py", "")
    add("peak memory, polarstar cue of 10^6 rows at 1000 Hz (the compiled path; cue + its writer)", find(r"^\| 1,000,000 \|[^|]*\|[^|]*\|[^|]*\| (\d+) \|", cue_mem), "MB", "< 300 MB", lambda v: v < 300)
    if "bench_mpc.py" in rss:
        add("peak memory, MPC benchmark (offline optimum of a 14-flight suite)", rss["bench_mpc.py"], "MB")

    print(
        f"\npolarstar performance record: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"load average (1 min) {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end (5 min: {load_start[1]:.2f}, {load_end[1]:.2f})"
    )
    print("| figure | value | target | met |")
    print("| --- | --- | --- | --- |")
    for label, value, unit, target, met in rows:
        if value is None:
            shown = "n/a"
        elif isinstance(value, str):
            shown = f"{value} {unit}"
        else:
            shown = f"{value:.0f} {unit}" if value >= 100 else f"{value:.3g} {unit}"
        print(f"| {label} | {shown.strip()} | {target} | {met} |")
    print(f"\nfull output: {HERE / 'last_run.log'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
