"""Peak memory of ``polarstar cue`` against the input's length: it must be flat (the input streams).

    python benchmarks/bench_memory.py                      # 10^5 and 10^6 rows
    python benchmarks/bench_memory.py --rows 1e5,1e6,1e7   # and 10^7 (~290 MB of disk, minutes)
    python benchmarks/bench_memory.py --live 30            # the live loop and the dashboard, 30 s
    python benchmarks/bench_memory.py --algorithm mpc      # cue with another algorithm (default classical)

Each size is a fresh cue CSV in a temporary folder (deleted afterwards), rows at ``--rate-hz``
(default 1000: an IMU log; 10^7 rows are 10^6 ticks). ``polarstar cue`` runs in its own process;
the figure is the peak, sampled every 50 ms, of the resident memory of that process plus its
children (the forked CSV writer), and the kernel's peak for the largest single process (wait4).
The target: 10^7 rows below 300 MB, and no growth with the length.

``--live S``: ``polarstar fly steady-turn`` with the dashboard for S seconds (no browser, normal
priority); the peak resident memory of the loop's process and of the dashboard's, each on its
own (target: at most 150 MB each).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
LIMIT_MB = 300.0


def write_input(path: Path, rows: int, rate_hz: float) -> int:
    """A cue CSV of ``rows`` rows (a slow sway and roll), written in chunks; returns its bytes."""
    import math

    with path.open("w") as fh:
        fh.write("t,p,q,r,fx,fy,fz\n")
        chunk = 100_000
        for start in range(0, rows, chunk):
            lines = []
            for k in range(start, min(rows, start + chunk)):
                t = k / rate_hz
                s = math.sin(0.5 * t)
                lines.append(f"{t:.6f},{0.1 * s:.6f},0.0,0.01,{s:.6f},0.2,-9.81\n")
            fh.write("".join(lines))
    return path.stat().st_size


def _rss_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError):
        pass
    return 0


def _tree(pid: int) -> list[int]:
    pids = [pid]
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            for k in (task / "children").read_text().split():
                pids += _tree(int(k))
    except (FileNotFoundError, ProcessLookupError):
        pass
    return pids


def measure(inp: Path, out: Path, algorithm: str = "classical") -> dict:
    """Run ``polarstar cue --algorithm ALGORITHM`` on ``inp``; its peak tree RSS (MB), the kernel's
    peak (MB), seconds."""
    started = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "app", "-q", "cue", str(inp), "-o", str(out), "--algorithm", algorithm], cwd=ROOT)
    peak_kb = 0
    while True:
        done, status, usage = os.wait4(p.pid, os.WNOHANG)
        if done:
            break
        peak_kb = max(peak_kb, sum(_rss_kb(q) for q in _tree(p.pid)))
        time.sleep(0.05)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise SystemExit(f"polarstar cue failed (exit {p.returncode})")
    return {"tree_mb": peak_kb / 1024, "maxrss_mb": usage.ru_maxrss / 1024, "s": time.perf_counter() - started}


LIVE_LIMIT_MB = 150.0


def measure_live(seconds: float) -> dict:
    """A live run with the dashboard: the peak RSS (MB) of the loop's process and of its largest
    child (the dashboard's process), each sampled every 50 ms."""
    cmd = [sys.executable, "-m", "app", "-q", "fly", "steady-turn", "--duration", str(seconds), "--port", "0", "--rt-priority", "0"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL)
    peaks: dict[int, int] = {}
    while p.poll() is None:
        for q in _tree(p.pid):
            peaks[q] = max(peaks.get(q, 0), _rss_kb(q))
        time.sleep(0.05)
    children = [kb for q, kb in peaks.items() if q != p.pid]
    return {"loop_mb": peaks.get(p.pid, 0) / 1024, "dashboard_mb": max(children, default=0) / 1024, "exit": p.returncode}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--live", type=float, default=None, metavar="S", help="measure the live loop and the dashboard for S seconds instead")
    ap.add_argument("--rows", default="1e5,1e6", help="comma-separated row counts (default 1e5,1e6; add 1e7 for the target)")
    ap.add_argument("--rate-hz", type=float, default=1000.0, help="input rows per second of flight (default 1000)")
    ap.add_argument("--algorithm", default="classical", help="the cue's algorithm (default classical; cue's own default, the MPC, runs in "
                    "the same compiled blocks, some ten times slower a tick)")
    args = ap.parse_args()
    if args.live is not None:
        r = measure_live(args.live)
        ok = r["exit"] == 0 and max(r["loop_mb"], r["dashboard_mb"]) <= LIVE_LIMIT_MB
        print(f"live fly steady-turn with the dashboard, {args.live:g} s: loop process {r['loop_mb']:.0f} MB, dashboard process {r['dashboard_mb']:.0f} MB "
              f"(target <= {LIVE_LIMIT_MB:.0f} MB each: {'yes' if ok else 'NO'}); load average {os.getloadavg()[0]:.2f}")
        return 0 if ok else 1
    sizes = [int(float(x)) for x in args.rows.split(",") if x.strip()]
    from cueing.offline import COMPILE_MIN_TICKS

    print("| rows | input MB | ticks | path | peak RSS, cue + writer (MB) | kernel peak, one process (MB) | s |")
    print("| ---: | ---: | ---: | --- | ---: | ---: | ---: |")
    results = []
    for n in sizes:
        with tempfile.TemporaryDirectory(prefix="polarstar-mem-") as tmp:
            inp, out = Path(tmp) / "in.csv", Path(tmp) / "out.csv"
            size = write_input(inp, n, args.rate_hz)
            r = measure(inp, out, args.algorithm)
            ticks = sum(1 for _ in out.open()) - 1
        # every algorithm runs compiled from COMPILE_MIN_TICKS ticks on (numba and LLVM loaded), in plain Python below
        r["path"] = "compiled" if ticks >= COMPILE_MIN_TICKS else "python"
        results.append(r)
        print(f"| {n:,} | {size / 1e6:.0f} | {ticks:,} | {r['path']} | {r['tree_mb']:.0f} | {r['maxrss_mb']:.0f} | {r['s']:.0f} |", flush=True)
    worst = max(r["tree_mb"] for r in results)
    # flat: no growth with the length among the runs on one path
    flat = all(max(g) <= 1.25 * min(g) + 10 for g in ([r["tree_mb"] for r in results if r["path"] == path] for path in ("python", "compiled")) if g)
    print(f"\nflat (on each path): {'yes' if flat else 'NO'}; worst {worst:.0f} MB (target < {LIMIT_MB:.0f} MB): {'yes' if worst < LIMIT_MB else 'NO'}")
    return 0 if flat and worst < LIMIT_MB else 1


if __name__ == "__main__":
    sys.exit(main())
