"""Argument and parameter handling shared by the sub-commands."""

from __future__ import annotations

import argparse

from app.errors import UsageError
from cueing.params import ALGORITHMS, DEFAULT_PARAMS, CueingParams, ParamsError, load_params


def add_cueing_arguments(parser: argparse.ArgumentParser) -> None:
    """``--algorithm`` and ``--config``, the same in every command."""
    parser.add_argument("--algorithm", choices=ALGORITHMS, default=None, help="cueing algorithm (default: the config's, else roma)")
    parser.add_argument("--config", metavar="FILE", default=None, help="TOML file of cueing parameters (see docs/cueing.md)")


def add_force_argument(parser: argparse.ArgumentParser) -> None:
    """``--force``: let ``-o`` replace an existing file (never the command's input; app/output_files.py)."""
    parser.add_argument("--force", action="store_true", help="replace an existing -o output (never the input itself)")


def params_from_args(args: argparse.Namespace) -> CueingParams:
    """The parameters a command runs with: defaults, then ``--config``, then ``--algorithm``."""
    try:
        params = load_params(args.config) if getattr(args, "config", None) else DEFAULT_PARAMS
        if getattr(args, "algorithm", None):
            params = params.replace(algorithm=args.algorithm)
    except ParamsError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:  # a folder, an unreadable file
        raise UsageError(f"--config {args.config}: cannot read ({exc.strerror or exc})") from None
    return params


def live_options(args: argparse.Namespace) -> dict:
    """``run_live``'s keywords for ``--host``/``--port``/``--motor-udp``/``--rt-priority`` and
    ``--dashboard-mavlink`` (the dashboard's MAVLink link policy), with bad values reported as one
    line (exit 2)."""
    from app.run import live_kwargs

    from aircraft.mavlink_link import LinkPolicy

    try:
        kwargs = live_kwargs(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    kwargs["link_policy"] = LinkPolicy(anywhere=getattr(args, "dashboard_mavlink", "loopback") == "any")
    return kwargs


class Progress:
    """A progress bar with an ETA on stderr (tqdm) for a long headless run, or nothing.

    ``to(done)`` moves it to ``done`` (of ``total``; sim seconds, algorithms...), ``close()`` ends
    it. Shown when ``--progress always``, or with ``auto`` (the default) when stderr is a terminal
    and ``-q`` was not given; ``--progress never`` hides it.
    """

    def __init__(self, args: argparse.Namespace | None, *, total: float | None, desc: str, unit: str = "s") -> None:
        import sys

        mode = getattr(args, "progress", "auto")
        quiet = getattr(args, "verbosity", 0) < 0
        on = mode == "always" or (mode == "auto" and not quiet and sys.stderr.isatty())
        self._bar = None
        self._done = 0.0
        if not on:
            return
        from tqdm import tqdm

        fmt = None
        if total is not None:
            fmt = "{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} " + unit + " [{elapsed}<{remaining}, {rate_fmt}]"
        self._bar = tqdm(total=total, desc=desc, unit=f" {unit}", file=sys.stderr, dynamic_ncols=True, bar_format=fmt, leave=False, mininterval=0.25)

    @property
    def shown(self) -> bool:
        return self._bar is not None

    def set_total(self, total: float) -> None:
        """A better estimate of the total (a streamed input: its length is known only at its end)."""
        if self._bar is not None and total > 0:
            self._bar.total = total
            self._bar.refresh()

    def to(self, done: float) -> None:
        if self._bar is not None and done > self._done:
            self._bar.update(done - self._done)
            self._done = done

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
