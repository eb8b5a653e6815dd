"""Real-time loop with JSBSim and one browser attached: tick jitter, overruns, dashboard refresh.

    python benchmarks/bench_loop.py                 # 2 minutes, JSBSim steady turn, headless chromium
    python benchmarks/bench_loop.py --seconds 20    # shorter
    python benchmarks/bench_loop.py --no-browser    # the loop and the dashboard server alone
    python benchmarks/bench_loop.py --no-view       # the loop alone

Prints the tick jitter (lateness of each tick's start against its absolute deadline: p50, p99,
max), the overruns and missed ticks, the tick duration, the dashboard refresh rate, and whether
the target holds (p99 <= 1 ms, no overruns, refresh >= 30 Hz).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.run import run_live  # noqa: E402
from cueing.params import DEFAULT_PARAMS  # noqa: E402

CHROMIUM = "/usr/bin/chromium"


def _start_browser(url: str, profile: str, size: str) -> subprocess.Popen:
    flags = [
        "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={profile}", f"--window-size={size}", "--remote-debugging-port=0",
    ]  # fmt: skip
    return subprocess.Popen([CHROMIUM, *flags, url], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120.0, help="length of the run (default 120)")
    ap.add_argument("--manoeuvre", default="steady-turn")
    ap.add_argument("--no-browser", action="store_true", help="serve the dashboard but attach no browser")
    ap.add_argument("--no-view", action="store_true", help="no dashboard at all")
    ap.add_argument("--window-size", default="1280,800", help="browser window (default 1280,800)")
    ap.add_argument("--rt-priority", type=int, default=None, help="SCHED_FIFO priority for the loop thread (needs CAP_SYS_NICE)")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--baseline-seconds", type=float, default=10.0, help="first time an empty loop: the machine's own jitter (0: skip)")
    args = ap.parse_args()

    from aircraft.manoeuvres import make_manoeuvre_source

    duration = args.seconds + 30.0  # the flight outlasts the run

    def factory():
        return make_manoeuvre_source(args.manoeuvre, duration_s=duration)

    browser: subprocess.Popen | None = None
    profile = tempfile.mkdtemp(prefix="polarstar-bench-chromium-")
    started = threading.Event()

    def attach(url: str) -> None:
        nonlocal browser
        if not args.no_view and not args.no_browser:
            if not os.path.exists(CHROMIUM):
                print(f"no {CHROMIUM}: running without a browser", file=sys.stderr)
            else:
                browser = _start_browser(url, profile, args.window_size)
        started.set()

    class _Out:
        """Catches the URL line run_live prints, to attach the browser."""

        def write(self, s: str) -> int:
            sys.stdout.write(s)
            if "dashboard at " in s:
                attach(s.split("dashboard at ", 1)[1].split()[0])
            return len(s)

        def flush(self) -> None:
            sys.stdout.flush()

    if args.baseline_seconds > 0:
        from app.loop import LoopMonitor, MonotonicClock, run_loop

        n = int(args.baseline_seconds * 100)
        old = None
        if args.rt_priority is not None:
            old = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        base = run_loop(MonotonicClock(), 10_000_000, lambda k, t: None, lambda k: k >= n, monitor=LoopMonitor())
        if old is not None:
            os.sched_setscheduler(0, *old)
        print(f"machine floor (an empty 10 ms loop, {args.baseline_seconds:g} s, same priority, nothing else of polarstar): jitter p50 {base.jitter_p50_ns / 1e3:.0f} us, "
              f"p99 {base.jitter_p99_ns / 1e3:.0f} us, max {base.jitter_max_ns / 1e3:.0f} us, {base.missed_ticks} missed ticks")
    print(f"bench_loop: {args.seconds:g} s, JSBSim {args.manoeuvre}, view={'no' if args.no_view else 'yes'}, "
          f"browser={'no' if args.no_view or args.no_browser else 'chromium ' + args.window_size}, rt_priority={args.rt_priority}")
    t0 = time.monotonic()
    try:
        stats = run_live(
            factory, DEFAULT_PARAMS, view=not args.no_view, port=args.port, duration_s=args.seconds,
            source_label=f"manoeuvre {args.manoeuvre}", out=_Out(), rt_priority=args.rt_priority,
        )
    finally:
        if browser is not None:
            os.killpg(browser.pid, signal.SIGTERM)
            try:
                browser.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(browser.pid, signal.SIGKILL)
        shutil.rmtree(profile, ignore_errors=True)
    wall = time.monotonic() - t0
    lp = stats.loop
    print(f"wall time               {wall:8.1f} s")
    print(f"ticks                   {lp.ticks:8d}   ({lp.ticks / args.seconds:.1f} Hz)")
    print(f"overruns / missed ticks {lp.overruns:8d} / {lp.missed_ticks}")
    print(f"tick jitter p50         {lp.jitter_p50_ns / 1e3:8.0f} us")
    print(f"tick jitter p99         {lp.jitter_p99_ns / 1e3:8.0f} us")
    print(f"tick jitter max         {lp.jitter_max_ns / 1e3:8.0f} us")
    print(f"tick duration p99 / max {lp.tick_p99_ns / 1e3:8.0f} / {lp.tick_max_ns / 1e3:.0f} us")
    print(f"source                  {stats.source.samples} samples ({stats.source.rate_hz:.1f} Hz), {stats.source.rejected} rejected")
    if not args.no_view:
        print(f"dashboard refresh       {stats.dashboard_refresh_hz:8.1f} Hz (mean over the run; in its own process)")
    ok = lp.jitter_p99_ns <= 1_000_000 and lp.missed_ticks == 0 and (args.no_view or stats.dashboard_refresh_hz >= 30.0)
    print(f"target (p99 <= 1 ms, no overruns, refresh >= 30 Hz): {'MET' if ok else 'NOT MET'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
