"""Real-time loop with JSBSim and one browser attached: tick jitter, overruns, dashboard refresh.

    python benchmarks/bench_loop.py                 # 2 minutes, JSBSim steady turn, headless chromium
    python benchmarks/bench_loop.py --seconds 20    # shorter
    python benchmarks/bench_loop.py --no-browser    # the loop and the dashboard server alone
    python benchmarks/bench_loop.py --no-view       # the loop alone
    python benchmarks/bench_loop.py --compare-nice  # A/B in one invocation: dashboard at nice 0, then niced
    python benchmarks/bench_loop.py --rt-priority 0 # the loop at normal priority (default: auto, as polarstar fly)
    python benchmarks/bench_loop.py --record        # every frame recorded to a CSV as well, as fly -o does
    python benchmarks/bench_loop.py --source px4    # a PX4-like autopilot on loopback instead of JSBSim, as connect

Prints, for each run, the machine's floor (an empty 10 ms loop timed just before, at the same
priority) and the load average beside the tick jitter (lateness of each tick's start against its
absolute deadline: p50, p99, max), the overruns and missed ticks, the tick duration, the dashboard
refresh rate, the priority the loop ran at, and whether the target holds (p99 <= 1 ms, no
overruns, refresh >= 30 Hz). On a shared machine compare variants within one invocation
(``--compare-nice``, ``--ab``), never across invocations.

Each run ends with one ``record [variant]: key=value ...`` line (what ``run_all.py`` reads and the
performance record needs): ``priority`` (``fifo:N`` or ``normal``), ``floor_p99_us``,
``floor_max_us``, ``floor_missed``, ``p50_us``, ``p99_us``, ``max_us``, ``overruns``,
``missed_ticks``, ``tick_p99_us``, ``refresh_hz``, ``cpu_dashboard_pct``, ``cpu_browser_pct``
(of one core), ``load_before`` and ``load_after`` (1/5/15 min).
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path


def _meter_main(parent: int, every_s: float) -> int:
    """The meter's process: reads ``browser SID`` and ``stop`` lines on stdin; at ``stop`` prints the
    CPU seconds of the browser's session and of ``parent``'s dashboard child."""
    import select

    tick = os.sysconf("SC_CLK_TCK")
    seen: dict[tuple[str, int], float] = {}
    browser_sid: int | None = None

    def sample() -> None:
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                ppid, sid = int(fields[1]), int(fields[3])
                cpu = (int(fields[11]) + int(fields[12])) / tick
                kind = None
                if browser_sid is not None and sid == browser_sid:
                    kind = "browser"
                elif ppid == parent:
                    with open(f"/proc/{entry}/cmdline", "rb") as f:
                        if b"\x00-m\x00app.dashboard\x00" in f.read():
                            kind = "dashboard"
            except (OSError, ValueError, IndexError):
                continue
            if kind is not None:
                seen[(kind, int(entry))] = max(cpu, seen.get((kind, int(entry)), 0.0))

    while True:
        ready, _, _ = select.select([sys.stdin], [], [], every_s)
        line = sys.stdin.readline() if ready else None
        if line is not None and line.startswith("browser "):
            browser_sid = int(line.split()[1])
        sample()
        if line == "" or (line is not None and line.strip() == "stop"):
            break
    totals = {"browser": 0.0, "dashboard": 0.0}
    for (kind, _), cpu in seen.items():
        totals[kind] += cpu
    print(f"{totals['browser']} {totals['dashboard']}", flush=True)
    return 0


if __name__ == "__main__" and sys.argv[1:2] == ["--cpu-meter-of"]:  # _CpuMeter's process: it needs none of
    raise SystemExit(_meter_main(int(sys.argv[2]), float(sys.argv[4])))  # polarstar's imports below

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.run import RunConfig, loop_rt_priority, parse_rt_priority, realtime, run_live  # noqa: E402
from cueing.params import DEFAULT_PARAMS  # noqa: E402

CHROMIUM = "/usr/bin/chromium"


def _start_browser(url: str, profile: str, size: str) -> subprocess.Popen:
    flags = [
        "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={profile}", f"--window-size={size}", "--remote-debugging-port=0",
    ]  # fmt: skip
    return subprocess.Popen([CHROMIUM, *flags, url], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def _load_key() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def _floor(seconds: float, rt_priority) -> dict:
    """The machine's own jitter: an empty 10 ms loop at the priority the run's loop asks for (the same
    request, ``app.run.realtime``), nothing else of polarstar running."""
    from app.loop import LoopMonitor, MonotonicClock, run_loop

    n = int(seconds * 100)
    with realtime(loop_rt_priority(rt_priority), report=False) as prio:
        base = run_loop(MonotonicClock(), 10_000_000, lambda k, t: None, lambda k: k >= n, monitor=LoopMonitor())
    return {"seconds": seconds, "p50_us": base.jitter_p50_ns / 1e3, "p99_us": base.jitter_p99_ns / 1e3, "max_us": base.jitter_max_ns / 1e3,
            "overruns": base.overruns, "missed": base.missed_ticks, "priority": prio, "load": _load()}


def _floor_text(f: dict | None) -> str:
    if f is None:
        return "floor not measured"
    return (f"floor (empty 10 ms loop, {f['seconds']:g} s, {_priority(f['priority'])}): p99 {f['p99_us']:.0f} us, max {f['max_us']:.0f} us, "
            f"{f['overruns']} overruns ({f['missed']} missed); {f['load']}")


def _priority(prio: int | None) -> str:
    return f"fifo:{prio}" if prio is not None else "normal"


class _CpuMeter:
    """CPU seconds used by the browser (its session) and by the dashboard process, sampled from
    /proc every ``every_s`` while they live (and at the end): the work they cost, a figure the
    machine's load does not move much.

    The sampling runs in a process of its own (this file, ``--cpu-meter-of PID``), never on a thread
    of the loop's process: a normal-priority thread there, preempted by the browser while holding
    the GIL, keeps the real-time loop waiting for as long as the scheduler takes to run it again
    (measured: ticks 10-20 ms late, two overruns in ten minutes, at the moments it sampled)."""

    def __init__(self, every_s: float = 5.0) -> None:
        self._proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--cpu-meter-of", str(os.getpid()), "--cpu-meter-every", str(every_s)],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def watch_browser(self, sid: int) -> None:
        """Count the processes of session ``sid`` (the browser's) from now on."""
        self._proc.stdin.write(f"browser {int(sid)}\n")
        self._proc.stdin.flush()

    def stop(self) -> dict[str, float]:
        out, _ = self._proc.communicate("stop\n", timeout=30)
        browser, dashboard = (float(x) for x in out.split())
        return {"browser": browser, "dashboard": dashboard}


#: the autopilot of ``--source px4``, in a process of its own as PX4 SITL would be: the test suite's
#: PX4-like peer (HEARTBEAT, then HIGHRES_IMU and ATTITUDE at the rate asked), flying a gentle weave
PEER_SCRIPT = r"""
import math, sys, time
sys.path[:0] = [{root!r}, {tests!r}]
from mavlink_peers import G0, AutopilotPeer
def weave(t):
    return (0.8 * math.sin(0.4 * t), 1.5 * math.sin(0.25 * t), -G0), (0.15 * math.sin(0.25 * t), 0.05 * math.sin(0.4 * t), 0.12 * math.sin(0.25 * t)), (0.0, 0.0, 0.0)
seconds = float(sys.argv[2])
peer = AutopilotPeer(int(sys.argv[1]), kind="px4", motion=weave, max_lifetime_s=seconds)
time.sleep(seconds)
peer.close()
"""


class _Px4Feed:
    """The source factory of ``--source px4``: a MAVLink source on a free loopback port, and the peer
    process started towards it once it listens (:meth:`close` ends the peer)."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.peer: subprocess.Popen | None = None

    def __call__(self):
        from aircraft.mavlink.receiver import MavlinkSource

        self.close()  # a reset from the dashboard builds the source again
        src = MavlinkSource("udpin:127.0.0.1:0")
        root = Path(__file__).resolve().parents[1]
        self.peer = subprocess.Popen([sys.executable, "-c", PEER_SCRIPT.format(root=str(root), tests=str(root / "tests")), str(src.local_address[1]), str(self.seconds)])
        if not src.wait_heartbeat(10.0):
            self.close()
            src.close()
            raise RuntimeError("no HEARTBEAT from the PX4-like peer within 10 s")
        return src

    def close(self) -> None:
        if self.peer is not None:
            self.peer.kill()
            self.peer.wait(timeout=10)
            self.peer = None


def run_once(args, factory, dashboard_options: dict, label: str):
    """One run of the loop with the dashboard (and a browser, unless told otherwise); returns its stats."""
    browser: subprocess.Popen | None = None
    profile = tempfile.mkdtemp(prefix="polarstar-bench-chromium-")
    with_browser = args.browser and not args.no_view

    def attach(url: str) -> None:
        nonlocal browser
        if with_browser:
            if not os.path.exists(CHROMIUM):
                print(f"no {CHROMIUM}: running without a browser", file=sys.stderr)
            else:
                browser = _start_browser(url, profile, args.window_size)
                meter.watch_browser(browser.pid)  # its own session (start_new_session)

    class _Out:
        """Catches the URL line run_live prints, to attach the browser."""

        def write(self, s: str) -> int:
            sys.stdout.write(s)
            if "dashboard at " in s:
                attach(s.split("dashboard at ", 1)[1].split()[0])
            return len(s)

        def flush(self) -> None:
            sys.stdout.flush()

    what = f"JSBSim {args.manoeuvre}" if args.source == "jsbsim" else "a PX4-like peer on loopback (MAVLink, 50 Hz)"
    print(f"[{label}] {args.seconds:g} s, {what}, view={'no' if args.no_view else 'yes'}, "
          f"browser={'chromium ' + args.window_size if with_browser else 'no'}, rt_priority asked {args.rt_priority}, "
          f"dashboard options {dashboard_options}; {_load()}", flush=True)
    meter = _CpuMeter()
    record_csv = os.path.join(profile, "record.csv") if args.record else None  # removed with the profile
    try:
        stats = run_live(factory, DEFAULT_PARAMS, RunConfig(view=not args.no_view, port=args.port, duration_s=args.seconds, source_label=what,
                                                             rt_priority=args.rt_priority, dashboard_options=dashboard_options, record_csv=record_csv,
                                                             **({} if args.switch_interval is None else {"switch_interval_s": args.switch_interval})), out=_Out())
        print(f"[{label}] source {stats.source.name}: {stats.source.samples} samples, {stats.source.rejected} rejected"
              + (f"; recorded {stats.csv_rows} rows" if record_csv is not None else ""), flush=True)
    finally:
        cpu = meter.stop()
        if browser is not None:
            os.killpg(browser.pid, signal.SIGTERM)
            try:
                browser.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(browser.pid, signal.SIGKILL)
        shutil.rmtree(profile, ignore_errors=True)
    return stats, _load(), cpu


def _record(label: str, stats, floor: dict | None, seconds: float, cpu: dict, load_before: str, load_after: str) -> str:
    """The one machine-readable line of a run (module docstring)."""
    lp = stats.loop
    f = floor or {}
    fields = {
        "priority": _priority(stats.rt_priority),
        "floor_p99_us": f"{f['p99_us']:.0f}" if f else "n/a", "floor_max_us": f"{f['max_us']:.0f}" if f else "n/a",
        "floor_missed": str(f["missed"]) if f else "n/a",
        "p50_us": f"{lp.jitter_p50_ns / 1e3:.0f}", "p99_us": f"{lp.jitter_p99_ns / 1e3:.0f}", "max_us": f"{lp.jitter_max_ns / 1e3:.0f}",
        "overruns": str(lp.overruns), "missed_ticks": str(lp.missed_ticks), "tick_p99_us": f"{lp.tick_p99_ns / 1e3:.0f}",
        "refresh_hz": f"{stats.dashboard_refresh_hz:.1f}", "seconds": f"{seconds:g}",
        "cpu_dashboard_pct": f"{100 * cpu['dashboard'] / seconds:.0f}", "cpu_browser_pct": f"{100 * cpu['browser'] / seconds:.0f}",
        "load_before": load_before, "load_after": load_after,
    }  # fmt: skip
    return f"record [{label}]: " + " ".join(f"{k}={v}" for k, v in fields.items())


def _line(label: str, stats, load: str, seconds: float, cpu: dict) -> str:
    lp = stats.loop
    return (f"{label:<26} p99 {lp.jitter_p99_ns / 1e3:6.0f} us  max {lp.jitter_max_ns / 1e3:7.0f} us  overruns {lp.overruns:4d} "
            f"({lp.missed_ticks} missed)  p50 {lp.jitter_p50_ns / 1e3:4.0f} us  tick p99 {lp.tick_p99_ns / 1e3:5.0f} us  "
            f"refresh {stats.dashboard_refresh_hz:5.1f} Hz  {lp.ticks / seconds:5.1f} Hz  loop priority {_priority(stats.rt_priority)}  "
            f"CPU: dashboard {100 * cpu['dashboard'] / seconds:4.0f} %, browser {100 * cpu['browser'] / seconds:4.0f} % of a core; after: {load}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120.0, help="length of each run (default 120)")
    ap.add_argument("--manoeuvre", default="steady-turn")
    ap.add_argument("--source", choices=("jsbsim", "px4"), default="jsbsim",
                    help="what feeds the loop: JSBSim flying --manoeuvre (default), or a PX4-like autopilot in its own process on loopback (as polarstar connect)")
    ap.add_argument("--browser", dest="browser", action="store_true", default=True,
                    help="attach one headless chromium to the dashboard (the default)")
    ap.add_argument("--no-browser", dest="browser", action="store_false", help="serve the dashboard but attach no browser")
    ap.add_argument("--no-view", action="store_true", help="no dashboard at all")
    ap.add_argument("--window-size", default="1280,800", help="browser window (default 1280,800)")
    ap.add_argument("--rt-priority", default="auto",
                    help="SCHED_FIFO priority of the loop thread: auto (default, as polarstar fly: 50 where the OS allows it), 1-99, 0 for normal priority")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--switch-interval", type=float, metavar="S", default=None, help="Python's GIL switch interval during the run (default: the run's own, RunConfig.switch_interval_s)")
    ap.add_argument("--record", action="store_true", help="record every frame to a CSV as well (a temporary file, removed after)")
    ap.add_argument("--baseline-seconds", type=float, default=10.0, help="time an empty loop first: the machine's own jitter (0: skip)")
    ap.add_argument("--compare-nice", action="store_true",
                    help="A/B in one invocation: the dashboard process at nice 0 (A), then at its default niceness (B)")
    ap.add_argument("--ab", nargs=2, metavar=("A", "B"), default=None,
                    help='A/B in one invocation: two JSON dicts of dashboard options, e.g. \'{"plot_send_hz": 25}\' \'{}\'')
    args = ap.parse_args()
    try:
        args.rt_priority = parse_rt_priority(args.rt_priority)
    except ValueError as exc:
        ap.error(str(exc))

    from aircraft.manoeuvres import make_manoeuvre_source
    from app.dashboard import DASHBOARD_NICE

    duration = args.seconds + 30.0  # the flight outlasts the run

    px4 = _Px4Feed(duration) if args.source == "px4" else None
    factory = px4 or functools.partial(make_manoeuvre_source, args.manoeuvre, duration_s=duration)

    variants = [("B: dashboard default", {})]
    if args.compare_nice:
        variants = [("A: dashboard nice 0", {"nice": 0}), (f"B: dashboard nice {DASHBOARD_NICE}", {})]
    elif args.ab:
        import json

        variants = [(f"{k}: {v}", json.loads(v)) for k, v in zip("AB", args.ab)]
    results = []
    for label, options in variants:
        load_before = _load_key()
        floor = _floor(args.baseline_seconds, args.rt_priority) if args.baseline_seconds > 0 else None
        try:
            stats, load, cpu = run_once(args, factory, options, label)
        finally:
            if px4 is not None:
                px4.close()
        results.append((label, stats, load, floor, cpu, load_before, _load_key()))
    print()
    for label, stats, load, floor, cpu, load_before, load_after in results:
        print(f"{label:<26} {_floor_text(floor)}")
        print(_line(label, stats, load, args.seconds, cpu))
        lp = stats.loop
        ok = lp.jitter_p99_ns <= 1_000_000 and lp.missed_ticks == 0 and (args.no_view or stats.dashboard_refresh_hz >= 30.0)
        print(f"{label:<26} target (p99 <= 1 ms, no overruns, refresh >= 30 Hz): {'MET' if ok else 'NOT MET'}")
    for label, stats, load, floor, cpu, load_before, load_after in results:
        print(_record(label, stats, floor, args.seconds, cpu, load_before, load_after))
    return 0


if __name__ == "__main__":
    sys.exit(main())
