"""``polarstar connect [LINK]``: cue live from a PX4 or ArduPilot autopilot (SITL or real) over MAVLink.

``LINK`` is parsed by polarstar (:mod:`aircraft.mavlink.link`): ``udpin:HOST:PORT`` (default
``udpin:127.0.0.1:14550``), ``udpout:HOST:PORT``, ``tcp:HOST:PORT`` (ArduPilot SITL: ``tcp:127.0.0.1:5760``),
``tcpin:HOST:PORT`` or a serial device (``/dev/ttyACM0``, ``serial:/dev/ttyACM0:57600``, ``--baud``).
A desktop simulator instead (:mod:`aircraft.simlinks`): ``flightgear:[HOST:]PORT`` (its native FDM
output) or ``xplane:HOST[:PORT]`` (its RREF datarefs; ``--rate`` and ``--reassert`` apply).
Anything else is one line and exit status 2.

Headless (``--no-view``): the 10 ms loop runs for ``--duration`` seconds (or until Ctrl-C), writes
the cue CSV (``-o``) and logs (stderr) what was asked of the autopilot and what arrives, at what
rate. Exit status 2 (an unreachable source), with one line saying for how long it listened, if no autopilot
was ever heard.
"""

from __future__ import annotations

import argparse
import logging
import math

from app.commands.common import LinkSources, add_cueing_arguments, add_force_argument, live_latency_budget, params_from_args, run_link
from app.errors import UsageError

log = logging.getLogger(__name__)


HELP = "cue live from a PX4 / ArduPilot autopilot over MAVLink (default udpin:127.0.0.1:14550)"

DEFAULT_URL = "udpin:127.0.0.1:14550"
#: how often the headless run logs what arrives (s of run time)
REPORT_EVERY_S = 5.0
IMU_NAMES = ("HIGHRES_IMU", "ATTITUDE", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "url", nargs="?", default=DEFAULT_URL, metavar="LINK",
        help=f"udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device /dev/... "
        f"(default {DEFAULT_URL}: where PX4 SITL and sim_vehicle.py --out send); "
        "or flightgear:[HOST:]PORT (fgfs --native-fdm=socket,out,60,HOST,PORT,udp) or xplane:HOST[:PORT] (X-Plane's UDP port, default 49000)",
    )
    parser.add_argument("--baud", type=int, metavar="N", default=None, help="serial baud rate (default 115200; telemetry radios: 57600)")
    parser.add_argument("--no-view", action="store_true", help="run headless (no dashboard)")
    parser.add_argument("--duration", type=float, metavar="S", default=None, help="stop after S seconds (default: until Ctrl-C)")
    parser.add_argument("-o", "--output", metavar="OUT.csv", default=None, help="write the per-tick cue CSV here")
    add_force_argument(parser)
    parser.add_argument("--rate", type=float, metavar="HZ", default=50.0, help="IMU/ATTITUDE rate to ask the autopilot for (default 50)")
    parser.add_argument("--reassert", type=float, metavar="S", default=5.0, help="re-send the stream requests every S seconds (default 5)")
    parser.add_argument("--sysid", type=int, metavar="N", default=None, help="follow the autopilot with this MAVLink system id (default: the first heard)")
    parser.add_argument("--compid", type=int, metavar="N", default=None, help="... and this component id (default: that of its first HEARTBEAT)")
    add_cueing_arguments(parser, preview_default_s=None)  # a live link: no future, but what the latency budget holds
    from app.live_options import add_latency_argument, add_live_arguments

    add_live_arguments(parser)
    add_latency_argument(parser)


def _check_numbers(args: argparse.Namespace) -> None:
    """UsageError for a --duration, --rate, --reassert, --sysid or --compid out of range."""
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be a positive number of seconds, got {args.duration!r}")
    if not (math.isfinite(args.rate) and 0 < args.rate <= 1000):
        raise UsageError(f"--rate must be in (0, 1000] Hz, got {args.rate!r}")
    if not (math.isfinite(args.reassert) and args.reassert > 0):
        raise UsageError(f"--reassert must be > 0 s, got {args.reassert!r}")
    for flag, v in (("--sysid", args.sysid), ("--compid", args.compid)):
        if v is not None and not 1 <= v <= 255:
            raise UsageError(f"{flag} must be a MAVLink id in [1, 255], got {v}")


class _Reporter:
    """The run's ``on_frame``: the autopilot's HEARTBEAT and the streams asked for, once; then a
    line every ``report_every`` frames (the feed's state, samples, rates, the link)."""

    def __init__(self, sources: LinkSources, report_every: int) -> None:
        self.sources, self.report_every = sources, report_every  # sources.current: the source in use
        self.announced = False
        self.frames = 0

    def __call__(self, frame) -> None:
        self.frames += 1
        src = self.sources.current
        if not self.announced and src.heartbeat_seen:
            st = src.stats()
            if st.requests:  # the receiving thread asks right after the HEARTBEAT
                self.announced = True
                log.info("  HEARTBEAT from %s (system %s, component %s)", st.autopilot, st.system_id, st.component_id)
                for r in st.requests:
                    log.info("  asked  %s at %g Hz", r.what, r.rate_hz)
        if self.frames % self.report_every == 0:
            st = src.stats()
            rates = ", ".join(f"{m.name} {m.rate_hz:.1f} Hz" for m in st.messages if m.name in IMU_NAMES)
            state = "STALE (cab fading home)" if frame.stale else "live"
            link = "" if st.link_state == "up" else f"; link {st.link_state} ({st.link_drops} drops)"
            log.info("  t=%7.2f s %s; %d samples from %s; %s%s", frame.t_s, state, st.counters.samples, st.imu_source or "-", rates or "no IMU messages", link)


def run(args: argparse.Namespace) -> int:
    from aircraft.mavlink.link import LinkError, parse_link
    from aircraft.mavlink.receiver import MavlinkSource
    from aircraft.mavlink.stats import format_stats

    _check_numbers(args)
    live_latency_budget(args)  # a bad value is one line before anything opens
    from aircraft.simlinks import SimLinkError, parse_sim_link

    try:
        sim = parse_sim_link(args.url)  # None: a MAVLink link
    except SimLinkError as exc:
        raise UsageError(str(exc)) from None
    if sim is not None:
        from app.commands.connect_sim import run_sim

        return run_sim(args, sim)
    try:
        spec = parse_link(args.url, baud=args.baud)
    except LinkError as exc:
        raise UsageError(str(exc)) from None
    params = params_from_args(args)

    def open_source() -> MavlinkSource:
        try:
            return MavlinkSource(spec, rate_hz=args.rate, reassert_s=args.reassert, system_id=args.sysid, component_id=args.compid)
        except LinkError as exc:
            raise UsageError(str(exc)) from None

    sources = LinkSources(open_source)
    addr = sources.current.local_address
    where = f" (bound to {addr[0]}:{addr[1]})" if addr and spec.listens else ""
    log.info("polarstar connect: %s%s: waiting for an autopilot HEARTBEAT ...", spec, where)
    on_frame = _Reporter(sources, max(1, int(round(REPORT_EVERY_S / params.dt_s))))
    stats, listened_s = run_link(args, sources, str(spec), on_frame)
    log.info("%s", stats.summary())
    log.info("%s", format_stats(sources.current.stats()))
    if args.output:
        log.info("cue CSV -> %s", args.output)
    if not any(src.heartbeat_seen for src in sources.opened):
        log.error(
            "no autopilot HEARTBEAT on %s in %.1f s: is the autopilot sending there (or listening, for udpout:/tcp:)? See docs/mavlink.md",
            spec, listened_s,
        )
        return 2  # an unreachable source, as bad input
    return 0
