"""``polarstar connect [URL]``: cue live from a PX4 or ArduPilot autopilot (SITL or real) over MAVLink.

Headless (``--no-view``): the 10 ms loop runs for ``--duration`` seconds (or until Ctrl-C), writes
the cue CSV (``-o``) and prints what was asked of the autopilot and what arrives, at what rate.
"""

from __future__ import annotations

import argparse
import math
import threading

from app.commands.common import add_cueing_arguments, live_options, params_from_args
from app.errors import UsageError

HELP = "cue live from a PX4 / ArduPilot autopilot over MAVLink (default udpin:127.0.0.1:14550)"

DEFAULT_URL = "udpin:127.0.0.1:14550"
#: how often the headless run prints what arrives (s of run time)
REPORT_EVERY_S = 5.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "url", nargs="?", default=DEFAULT_URL, metavar="URL",
        help=f"pymavlink connection string (default {DEFAULT_URL}: where PX4 SITL and sim_vehicle.py --out send)",
    )
    parser.add_argument("--no-view", action="store_true", help="run headless (no dashboard)")
    parser.add_argument("--duration", type=float, metavar="S", default=None, help="stop after S seconds (default: until Ctrl-C)")
    parser.add_argument("-o", "--output", metavar="OUT.csv", default=None, help="write the per-tick cue CSV here")
    parser.add_argument("--rate", type=float, metavar="HZ", default=50.0, help="IMU/ATTITUDE rate to ask the autopilot for (default 50)")
    parser.add_argument("--reassert", type=float, metavar="S", default=5.0, help="re-send the stream requests every S seconds (default 5)")
    add_cueing_arguments(parser)
    from app.run import add_live_arguments

    add_live_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from aircraft.mavlink_source import MavlinkSource, format_stats
    from app.run import run_live

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be a positive number of seconds, got {args.duration!r}")
    if not (math.isfinite(args.rate) and 0 < args.rate <= 1000):
        raise UsageError(f"--rate must be in (0, 1000] Hz, got {args.rate!r}")
    if not (math.isfinite(args.reassert) and args.reassert > 0):
        raise UsageError(f"--reassert must be > 0 s, got {args.reassert!r}")
    view = not args.no_view
    live = live_options(args)
    params = params_from_args(args)

    def open_source() -> MavlinkSource:
        try:
            return MavlinkSource(args.url, rate_hz=args.rate, reassert_s=args.reassert)
        except ValueError as exc:
            raise UsageError(str(exc).splitlines()[0]) from None

    current = [open_source()]  # opened here so a bad URL or busy port is a one-line error
    used_first = [False]
    lock = threading.Lock()

    def factory() -> MavlinkSource:  # called again by the dashboard's Reset
        with lock:
            if not used_first[0]:
                used_first[0] = True
                return current[0]
            current[0] = open_source()
            return current[0]

    addr = current[0].local_address
    where = f" (bound to {addr[0]}:{addr[1]})" if addr else ""
    print(f"polarstar connect: {args.url}{where}: waiting for an autopilot HEARTBEAT ...", flush=True)
    announced = [False]
    frames = [0]
    report_every = max(1, int(round(REPORT_EVERY_S / params.dt_s)))

    def on_frame(frame) -> None:
        frames[0] += 1
        src = current[0]
        if not announced[0] and src.heartbeat_seen:
            st = src.stats()
            if st.requests:  # the receiving thread asks right after the HEARTBEAT
                announced[0] = True
                print(f"  HEARTBEAT from {st.autopilot} (system {st.system_id}, component {st.component_id})", flush=True)
                for r in st.requests:
                    print(f"  asked  {r.what} at {r.rate_hz:g} Hz", flush=True)
        if frames[0] % report_every == 0:
            st = src.stats()
            live = ", ".join(f"{m.name} {m.rate_hz:.1f} Hz" for m in st.messages if m.name in ("HIGHRES_IMU", "ATTITUDE", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3"))
            state = "STALE (cab fading home)" if frame.stale else "live"
            print(f"  t={frame.t_s:7.2f} s {state}; {st.counters.samples} samples from {st.imu_source or '-'}; {live or 'no IMU messages'}", flush=True)

    try:
        try:
            stats = run_live(
                factory, params, view=view, duration_s=args.duration, record_csv=args.output,
                source_label=args.url, stop_when_finished=False, on_frame=on_frame, **live,
            )
        except ValueError as exc:  # a bad --host or --motor-udp
            raise UsageError(str(exc)) from None
    finally:
        current[0].close()
    print(stats.summary())
    print(format_stats(current[0].stats()))
    if not announced[0] and current[0].stats().autopilot == "none":
        print(f"  no autopilot HEARTBEAT arrived on {args.url}: is the simulator sending there? (see docs/mavlink.md)")
    if args.output:
        print(f"cue CSV -> {args.output}")
    return 0
