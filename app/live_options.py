"""The live commands' options (fly, connect, replay): ``--host``, ``--port``, the rig outputs' flags,
``--rt-priority``, the dashboard's folders. Light to import (no numpy, no dashboard): the command
line builds its parser from it; :func:`app.run.live_config` turns the parsed options into a run.
"""

from __future__ import annotations

from app.rig.options import OUTPUT_OPTIONS

#: the latency budget of a live link when neither ``--latency-budget`` nor the config's
#: ``latency_budget_s`` names one (s; docs/mpc.md, "The latency budget")
DEFAULT_LATENCY_BUDGET_S = 0.0

#: the largest latency budget the options take (s)
MAX_LATENCY_BUDGET_S = 1.0

#: the loop thread's SCHED_FIFO priority when none is named (``rt_priority="auto"``, the default of
#: the live commands); the dashboard bridge runs one below it
AUTO_RT_PRIORITY = 50


def add_live_arguments(parser) -> None:
    """``--host``, ``--port``, the outputs' flags (``--motor-udp``, :data:`app.rig.options.OUTPUT_OPTIONS`),
    ``--rt-priority`` for a command that calls :func:`run_live`."""
    parser.add_argument("--host", default="127.0.0.1", help="dashboard address to bind (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8080, help="dashboard port (default 8080; the next free one if busy)")
    for opt in OUTPUT_OPTIONS:
        parser.add_argument(opt.flag, metavar=opt.metavar, default=None, help=opt.help)
        for sub in opt.options:
            parser.add_argument(sub.flag, metavar=sub.metavar, default=None, help=sub.help)
    parser.add_argument("--rt-priority", default="auto", metavar="N", type=_rt_priority_option,
                        help=f"SCHED_FIFO priority of the 10 ms loop thread: auto (default: {AUTO_RT_PRIORITY} where the OS allows it, "
                        "else normal priority with one log line), 1-99, or 0 for normal priority "
                        "(needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO >= N)")
    parser.add_argument("--dashboard-mavlink", choices=("loopback", "any"), default="loopback",
                        help="MAVLink links the dashboard may switch to: loopback (default: udpin:/tcpin: on 127.0.0.1 only) "
                        "or any (other hosts, all interfaces, outbound tcp:/udpout:, serial devices)")
    parser.add_argument("--record-dir", metavar="DIR", default=".",
                        help="folder the dashboard's recordings go to, by plain file name, never overwriting (default: the current one)")
    parser.add_argument("--log-dir", metavar="DIR", default=None,
                        help="folder whose logs the dashboard may replay (default: none, and the dashboard has no log field)")


def add_latency_argument(parser) -> None:
    """``--latency-budget S`` (live links: connect, and fly's dashboard switches to one)."""
    parser.add_argument(
        "--latency-budget", type=float, default=None, metavar="S",
        help=f"hold a live link's samples S seconds and give them to --algorithm mpc as its preview; the cab is then S late "
        f"(default: the config's latency_budget_s, else {DEFAULT_LATENCY_BUDGET_S:g}; 0 = causal; at most {MAX_LATENCY_BUDGET_S:g}). "
        "A scripted flight or a replay keeps its whole known future (--preview)",
    )


def latency_budget(option: float | None, config_value: float | None) -> float:
    """The run's latency budget (s): ``--latency-budget``, else the config's ``latency_budget_s``,
    else :data:`DEFAULT_LATENCY_BUDGET_S`. ValueError (naming the source) outside 0..MAX."""
    for what, v in (("--latency-budget", option), ("latency_budget_s", config_value)):
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0.0 <= v <= MAX_LATENCY_BUDGET_S):
            raise ValueError(f"{what} must be a number of seconds in [0, {MAX_LATENCY_BUDGET_S:g}] (0 = causal), got {v!r}")
        return float(v)
    return DEFAULT_LATENCY_BUDGET_S


def parse_rt_priority(value: int | str | None) -> int | str | None:
    """``--rt-priority``'s value: ``"auto"``, or an integer 0..99 (0: normal priority); None stays None
    (nothing asked). ValueError otherwise."""
    if value is None or value == "auto":
        return value
    try:
        n = int(value)
    except (TypeError, ValueError):
        n = -1
    if not 0 <= n <= 99 or isinstance(value, bool):
        raise ValueError(f"--rt-priority must be auto, 0 (normal priority) or 1..99, got {value}")
    return n


def _rt_priority_option(text: str) -> int | str:
    """argparse's type for ``--rt-priority``: a bad value is refused whatever the mode (exit 2)."""
    import argparse

    try:
        return parse_rt_priority(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def device_flags(args) -> list[str]:
    """The device outputs (:attr:`app.rig.options.OutputOption.device`) asked for on the command line:
    such a run is always paced in real time."""
    return [opt.flag for opt in OUTPUT_OPTIONS if opt.device and getattr(args, opt.dest, None) is not None]
