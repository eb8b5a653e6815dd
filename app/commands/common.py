"""Argument and parameter handling shared by the sub-commands."""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

from app.errors import UsageError
from cueing.params import ALGORITHMS, DEFAULT_PARAMS, CueingParams, ParamsError, load_params, params_from_mapping

log = logging.getLogger(__name__)

#: seconds of the known future an offline run (and a scripted flight or a log replay, which know
#: theirs) hands the MPC by default: the value that measured best (docs/mpc.md)
DEFAULT_PREVIEW_S = 1.0
#: the algorithm a command runs when neither ``--algorithm`` nor the config names one: the MPC,
#: the best measured for every job (scripted flights and logs with their preview, live links
#: causal; README "Which algorithm"). The library's own default (``CueingParams``) stays ROMA,
#: the paper's method.
DEFAULT_ALGORITHM = "mpc"


def add_cueing_arguments(parser: argparse.ArgumentParser, *, preview_default_s: float | None = DEFAULT_PREVIEW_S) -> None:
    """``--algorithm``, ``--config`` and ``--preview``, the same in every command.

    ``preview_default_s``: the command's default preview (``None``: a live link, which knows no
    future: only ``--preview 0`` is accepted)."""
    parser.add_argument("--algorithm", choices=ALGORITHMS, default=None, help=f"cueing algorithm (default: the config's, else {DEFAULT_ALGORITHM})")
    parser.add_argument("--config", metavar="FILE", default=None, help="TOML file of cueing parameters (see docs/cueing.md)")
    add_preview_argument(parser, preview_default_s)


def add_preview_argument(parser: argparse.ArgumentParser, default_s: float | None = DEFAULT_PREVIEW_S) -> None:
    """``--preview S``: seconds of the known future the cueing may use."""
    if default_s is None:
        text = "seconds of the known future the cueing may use; a live link knows none, so only 0 (the default) is accepted"
    else:
        text = (
            f"seconds of the known future the cueing may use (default: the config's mpc_preview_s, else {default_s:g}; "
            "0 = causal, as a live link). Used by --algorithm mpc only: classical and roma ignore it"
        )
    parser.add_argument("--preview", type=float, default=None, metavar="S", help=text)
    parser.set_defaults(preview_default_s=default_s)


def input_path(text: str | None) -> str | None:
    """A command's input file as given, or the shipped sample's path for ``sample:NAME``
    (aircraft/samples). An unknown sample, or a file that does not exist, is a UsageError, raised
    before the command loads its numeric modules (a typo fails at once)."""
    from aircraft.samples import resolve

    if text is None:
        return None
    try:
        path = resolve(text)
    except KeyError as exc:
        raise UsageError(exc.args[0]) from None
    if not Path(path).exists():
        raise UsageError(f"{path}: no such file")
    return path


def add_force_argument(parser: argparse.ArgumentParser) -> None:
    """``--force``: let ``-o`` replace an existing file (never the command's input; app/output_files.py)."""
    parser.add_argument("--force", action="store_true", help="replace an existing -o output (never the input itself)")


def params_from_args(args: argparse.Namespace) -> CueingParams:
    """The parameters a command runs with: defaults (with the command's default preview), then
    ``--config``, then ``--algorithm`` and ``--preview``."""
    default_s = getattr(args, "preview_default_s", None)
    preview = getattr(args, "preview", None)
    if preview is not None and not (math.isfinite(preview) and preview >= 0.0):
        raise UsageError(f"--preview must be >= 0 seconds (0 = causal), got {preview!r}")
    if default_s is None and preview:
        raise UsageError(f"--preview {preview:g}: a live link knows no future; only --preview 0 is accepted here")
    base = DEFAULT_PARAMS.replace(algorithm=DEFAULT_ALGORITHM, mpc_preview_s=default_s or 0.0)
    try:
        params = load_config(args.config, base) if getattr(args, "config", None) else base
        if default_s is None and params.mpc_preview_s > 0.0:
            raise ParamsError(f"{args.config}: mpc_preview_s = {params.mpc_preview_s:g}: a live link knows no future; set it to 0")
        if getattr(args, "algorithm", None):
            params = params.replace(algorithm=args.algorithm)
        if preview is not None:
            try:
                params = params.replace(mpc_preview_s=preview)
            except ParamsError as exc:
                raise ParamsError(f"--preview: {exc}") from None
    except ParamsError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:  # a folder, an unreadable file
        raise UsageError(f"--config {args.config}: cannot read ({exc.strerror or exc})") from None
    return params


def load_config(path: str | Path, base: CueingParams) -> CueingParams:
    """A config file's cueing parameters (:func:`cueing.params.load_params`); the rig outputs'
    tables under ``[rig]`` (``[rig.output]``, :func:`app.rig.options.output_tables`) are the
    outputs' own, read by them and left out here."""
    import tomllib

    from app.rig.options import output_tables

    try:
        with Path(path).open("rb") as fh:
            rest, tables = output_tables(tomllib.load(fh))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        rest, tables = {}, {}
    run_only = rest.pop(LATENCY_BUDGET_KEY, None) is not None
    if not tables and not run_only:
        return load_params(path, base)  # its own messages for a missing or invalid file
    try:
        return params_from_mapping(rest, base)
    except ParamsError as exc:
        raise ParamsError(f"{path}: {exc}") from None


#: the config key of the live links' latency budget (a run's setting, not a cueing parameter)
LATENCY_BUDGET_KEY = "latency_budget_s"


def config_latency_budget(path: str | Path | None) -> float | None:
    """The config file's ``latency_budget_s`` (None: no file, or no such key; the file's other
    problems are :func:`load_config`'s to report)."""
    import tomllib

    if not path:
        return None
    try:
        with Path(path).open("rb") as fh:
            return tomllib.load(fh).get(LATENCY_BUDGET_KEY)
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return None


def live_latency_budget(args: argparse.Namespace) -> float:
    """The run's latency budget from ``--latency-budget`` and the config (UsageError, one line, when bad)."""
    from app.live_options import latency_budget

    try:
        return latency_budget(getattr(args, "latency_budget", None), config_latency_budget(getattr(args, "config", None)))
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def preview_note(params: CueingParams) -> str:
    """One line on the preview a run used (for logs and reports)."""
    if params.algorithm != "mpc":
        return f"preview: not used ({params.algorithm} is causal by construction)"
    if params.mpc_preview_s <= 0.0:
        return "preview: 0 s (causal, as a live link)"
    return f"preview: {params.mpc_preview_s:g} s of the known future"


def live_options(args: argparse.Namespace):
    """The :class:`app.run.RunConfig` of ``--host``/``--port``/the output flags/``--rt-priority``/the
    folders and ``--dashboard-mavlink`` (the dashboard's MAVLink link policy), with bad values
    reported as one line (exit 2). A command adds its own with ``dataclasses.replace``."""
    from app.run import live_config

    from aircraft.mavlink.link import LinkPolicy

    try:
        return live_config(args, link_policy=LinkPolicy(anywhere=getattr(args, "dashboard_mavlink", "loopback") == "any"))
    except ValueError as exc:
        raise UsageError(str(exc)) from None


class Progress:
    """A progress bar with an ETA on stderr (tqdm) for a long headless run, or nothing.

    ``to(done)`` moves it to ``done`` (of ``total``; sim seconds, algorithms...), ``close()`` ends
    it. Shown when ``--progress always``, or with ``auto`` (the default) when stderr is a terminal
    and ``-q`` was not given; ``--progress never`` hides it. ``smoothing``: tqdm's (0: the ETA from
    the mean rate since the start, for work that comes in even steps; 0.3, tqdm's default, follows
    the recent rate).
    """

    def __init__(self, args: argparse.Namespace | None, *, total: float | None, desc: str, unit: str = "s", smoothing: float = 0.3) -> None:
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
        self._bar = tqdm(total=total, desc=desc, unit=f" {unit}", file=sys.stderr, dynamic_ncols=True, bar_format=fmt, leave=False, mininterval=0.25, smoothing=smoothing)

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


def sidecar_path(output_csv: str | Path) -> Path:
    """Where a cue CSV's run description goes: ``OUT.csv.run.json`` beside it (the CSV itself
    stays plain: no comment line a CSV reader would trip on, no constant column)."""
    p = Path(output_csv)
    return p.with_name(p.name + ".run.json")


def write_run_sidecar(output_csv: str | Path, params: CueingParams) -> Path:
    """Record beside ``output_csv`` what the run used: the algorithm and its preview (seconds of
    the known future; 0 = causal). Written for ``mpc`` runs (classical and roma are causal by
    construction: no sidecar). Returns the sidecar's path."""
    import json

    path = sidecar_path(output_csv)
    used = params.mpc_preview_s if params.algorithm == "mpc" else 0.0
    text = json.dumps({"algorithm": params.algorithm, "preview_s": used, "causal": used <= 0.0, "note": preview_note(params)}, indent=1)
    try:
        path.write_text(text + "\n", encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{path}: cannot write ({exc.strerror})") from None
    return path


class LinkSources:
    """A live link's sources: the first opened at once (so a busy port or a refused connection is
    a one-line error before anything runs), and a fresh one each time the dashboard's Reset asks
    the factory again. ``opened`` keeps every source, to close and to ask whether any heard a peer."""

    def __init__(self, open_source) -> None:
        import threading

        self._open, self._lock, self._used_first = open_source, threading.Lock(), False
        self.opened: list = []
        self.current = self._open_one()

    def _open_one(self):
        src = self._open()
        self.opened.append(src)
        return src

    def factory(self):  # the run's source factory
        with self._lock:
            if not self._used_first:
                self._used_first = True
                return self.current
            self.current = self._open_one()
            return self.current


def run_link(args: argparse.Namespace, sources: LinkSources, label: str, on_frame) -> tuple[object, float]:
    """Run the cueing live from ``sources`` as ``connect`` does (the dashboard or ``--no-view``,
    ``--duration``, ``-o``, the outputs), closing every source at the end. Returns the run's
    stats and how long it listened (s)."""
    import contextlib
    import dataclasses
    import time

    from app.errors import UsageError
    from app.output_files import AtomicOutput
    from app.run import run_live

    started = time.monotonic()
    try:
        live, params = live_options(args), params_from_args(args)
        budget = live_latency_budget(args)
        if budget > 0.0 and params.algorithm == "mpc":  # the held samples are the MPC's preview
            params = params.replace(mpc_preview_s=budget)
            log.info("latency budget %g ms: the cab runs %g ms behind the link, the MPC sees that far ahead", budget * 1e3, budget * 1e3)
        elif budget > 0.0:
            log.info("latency budget %g ms not used: %s is causal by construction (the cab is not delayed)", budget * 1e3, params.algorithm)
        output = AtomicOutput(args.output, force=getattr(args, "force", False), inputs=[getattr(args, "config", None)]) if args.output else None
        with output if output is not None else contextlib.nullcontext():
            try:
                config = dataclasses.replace(live, view=not args.no_view, duration_s=args.duration, record_csv=output.path if output is not None else None,
                                             source_label=label, stop_when_finished=False, latency_budget_s=budget)
                stats = run_live(sources.factory, params, config, on_frame=on_frame)
            except ValueError as exc:  # a bad --host or --motor-udp
                raise UsageError(str(exc)) from None
    finally:
        for src in sources.opened:
            src.close()
    return stats, time.monotonic() - started


class RunSink:
    """Where a headless run's ticks go: a summary (``add(frame)``, ``add_block(block)``) and the
    cue CSV writer, if any (``write``, ``write_block``); ``ticks`` counts them. :meth:`frame` takes
    the live path's frames, :meth:`block` the compiled chain's blocks (:mod:`cueing.offline`)."""

    def __init__(self, summary, writer=None) -> None:
        self.summary, self.writer, self.ticks = summary, writer, 0

    def frame(self, f) -> None:
        self.ticks += 1
        self.summary.add(f)
        if self.writer is not None:
            self.writer.write(f)

    def block(self, block) -> None:
        self.ticks += len(block.t)
        self.summary.add_block(block)
        if self.writer is not None:
            self.writer.write_block(block)
