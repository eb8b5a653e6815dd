"""The ``polarstar`` command: one sub-command per module, each with ``add_arguments`` and ``run``.

A sub-command module exposes ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int`` (the exit status). Errors a user can fix (a missing file, a bad value) are
raised as :class:`UsageError` and printed as one line with exit status 2, never a traceback.

Global options, accepted before *or* after the sub-command (``polarstar -q cue ...`` and
``polarstar cue ... -q`` are the same):

- ``--version``: the installed version (from the package metadata; a source checkout that is not
  installed says so and reads ``pyproject.toml``).
- ``-v`` / ``-q``: more / less on stderr. Diagnostics go through the ``logging`` module to stderr:
  by default polarstar's INFO messages (what runs, summaries), ``-v`` adds polarstar's DEBUG,
  ``-vv`` every library's DEBUG, ``-q`` only warnings and errors (and no progress bar).
- ``--progress {auto,always,never}``: the progress bar of a long headless run (stderr); ``auto``
  (default) shows it only when stderr is a terminal and ``-q`` is not given.

stdout carries only what a command produces for the user to read or pipe: ``fly --list``, the
comparison table of ``compare``, and the dashboard's URL line (``polarstar: dashboard at URL``).
``python -m app`` is this same command (same parser, same exit statuses).
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import difflib
import gc
import importlib
import logging
import signal
import sys
import threading
from pathlib import Path

#: sub-command name -> module implementing it
COMMANDS: dict[str, str] = {
    "cue": "app.commands.cue",
    "compare": "app.commands.compare",
    "fly": "app.commands.fly",
    "connect": "app.commands.connect",
    "replay": "app.commands.replay",
    "tune": "app.commands.tune",
    "yawvr": "app.commands.yawvr",
}

#: the loggers of polarstar's own packages (``-v``/``-q`` set their level)
PACKAGES: tuple[str, ...] = ("app", "aircraft", "cueing", "kinematics")

from app.errors import UsageError  # noqa: E402  (re-exported: ``from app.cli import UsageError``)


def version() -> str:
    """``polarstar``'s version from the installed metadata; from ``pyproject.toml`` (said so) when
    running from a source checkout that is not installed."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("polarstar")
    except PackageNotFoundError:
        pass
    root = Path(__file__).resolve().parents[1]
    try:
        import tomllib

        with open(root / "pyproject.toml", "rb") as f:
            v = tomllib.load(f)["project"]["version"]
        return f"{v} (source checkout {root}, not installed)"
    except (OSError, KeyError, ValueError):
        return f"unknown (not installed; no pyproject.toml in {root})"


class _VersionAction(argparse.Action):
    """``--version``: the version is looked up (importlib.metadata) only when asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help="show the version and exit")

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"polarstar {version()}")
        parser.exit()


def _global_options(parser: argparse.ArgumentParser, top: bool) -> None:
    """-v/-q/--progress on the top parser and on every sub-parser (SUPPRESS: absent stays absent)."""
    suffix = "top" if top else "sub"
    parser.add_argument("-v", "--verbose", action="count", dest=f"verbose_{suffix}", default=argparse.SUPPRESS,
                        help="more diagnostics on stderr (-vv: libraries' too)")
    parser.add_argument("-q", "--quiet", action="count", dest=f"quiet_{suffix}", default=argparse.SUPPRESS,
                        help="only warnings and errors on stderr, no progress bar")
    parser.add_argument("--progress", choices=("auto", "always", "never"), dest=f"progress_{suffix}", default=argparse.SUPPRESS,
                        help="progress bar of a long headless run, on stderr (default auto: when stderr is a terminal)")


class _Parser(argparse.ArgumentParser):
    """argparse with a "did you mean" for a mistyped choice (a sub-command, ``--algorithm``) and,
    through :func:`_unrecognised`, for a mistyped option."""

    def _check_value(self, action, value):
        if action.choices is not None and value not in action.choices:
            close = difflib.get_close_matches(str(value), [str(c) for c in action.choices], n=1)
            if close:
                choices = ", ".join(map(repr, action.choices))
                raise argparse.ArgumentError(action, f"invalid choice: {value!r}; did you mean {close[0]!r}? (choose from {choices})")
        super()._check_value(action, value)


def _unrecognised(parser: argparse.ArgumentParser, extras: list[str]) -> str:
    """The error for arguments ``parser`` does not know, with the closest option it does know."""
    known = [o for a in parser._actions for o in a.option_strings if o.startswith("--")]
    hints = []
    for word in extras:
        if word.startswith("--"):
            close = difflib.get_close_matches(word.split("=", 1)[0], known, n=1)
            if close:
                hints.append(f"{word.split('=', 1)[0]}: did you mean {close[0]}?")
    return f"unrecognized arguments: {' '.join(extras)}" + ("; " + "; ".join(hints) if hints else "")


def build_parser() -> argparse.ArgumentParser:
    """The whole command line. Built from light modules only (no numpy, scipy, jsbsim, viser,
    numba): a command imports what it needs when it runs, so ``--help`` and a mistyped command
    answer at once (tests/test_cli.py checks what the parser imports)."""
    parser = _Parser(prog="polarstar", description="Motion cueing for 3-DOF rotational motion simulators.")
    parser.add_argument("--version", action=_VersionAction)
    _global_options(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        _global_options(p, top=False)
        p.set_defaults(_run=module.run)
    return parser


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _settle_globals(args: argparse.Namespace) -> None:
    """One ``verbosity`` (-q = -1, default 0, -v = 1, -vv = 2) and one ``progress`` on ``args``."""
    v = getattr(args, "verbose_top", 0) + getattr(args, "verbose_sub", 0)
    q = getattr(args, "quiet_top", 0) + getattr(args, "quiet_sub", 0)
    args.verbosity = -1 if q else v
    args.progress = getattr(args, "progress_sub", getattr(args, "progress_top", "auto"))


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is now (tests and wrappers replace it)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


class _Formatter(logging.Formatter):
    """INFO as the bare message (the command's own voice); warnings and errors prefixed."""

    def __init__(self, command: str | None, debug: bool) -> None:
        super().__init__()
        self.prefix = f"polarstar {command}" if command else "polarstar"
        self.debug = debug

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.exc_info and self.debug:
            msg += "\n" + self.formatException(record.exc_info)
        if record.levelno >= logging.WARNING:
            return f"{self.prefix}: {record.levelname.lower()}: {msg}"
        if record.levelno <= logging.DEBUG:
            return f"{self.prefix} [{record.name}] {msg}"
        return msg


_handler: logging.Handler | None = None


def configure_logging(verbosity: int, command: str | None = None) -> None:
    """stderr logging for a run: polarstar's packages at INFO (0), DEBUG (>= 1), WARNING (-1);
    other libraries at WARNING, DEBUG from ``-vv``. Calling it again replaces the previous setup."""
    global _handler
    root = logging.getLogger()
    if _handler is not None:
        root.removeHandler(_handler)
    _handler = _StderrHandler()
    _handler.setFormatter(_Formatter(command, debug=verbosity >= 1))
    root.addHandler(_handler)
    root.setLevel(logging.DEBUG if verbosity >= 2 else logging.WARNING)
    ours = logging.WARNING if verbosity < 0 else (logging.DEBUG if verbosity >= 1 else logging.INFO)
    for name in PACKAGES:
        logging.getLogger(name).setLevel(ours)


def _exit_collects_young_objects_only() -> None:
    """From now on, the interpreter's exit leaves out of its last garbage collections every object
    alive when the exit handlers run (``gc.freeze`` from an exit handler, registered once per
    process): those collections would walk them all, 0.1 s for the objects a compiled run holds
    (numba's among them). Every exit handler still runs, and what reference counting frees is
    freed as before; only unreachable cycles left at exit stay uncollected (CPython does not
    promise to finalize objects that are alive at exit)."""
    if not getattr(_exit_collects_young_objects_only, "registered", False):
        atexit.register(gc.freeze)
        _exit_collects_young_objects_only.registered = True  # type: ignore[attr-defined]


def main(argv: list[str] | None = None) -> int:
    _exit_collects_young_objects_only()
    try:
        parser = build_parser()
    except KeyboardInterrupt:
        print("polarstar: interrupted", file=sys.stderr)
        return 130
    args, extras = parser.parse_known_args(argv)
    if extras:  # the sub-command's usage, not the top level's, and the option meant
        sub = _subparsers(parser).get(getattr(args, "command", None) or "", parser)
        sub.error(_unrecognised(sub, extras))
    _settle_globals(args)
    configure_logging(args.verbosity, getattr(args, "command", None))
    if not getattr(args, "command", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        with _terminate_is_interrupt():
            return int(args._run(args) or 0)
    except UsageError as exc:
        print(f"polarstar {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # a command that stopped early says what it kept
        print(f"polarstar {args.command}: interrupted" + (f"; {exc}" if str(exc) else ""), file=sys.stderr)
        return 130


@contextlib.contextmanager
def _terminate_is_interrupt():
    """SIGTERM raises KeyboardInterrupt, as Ctrl-C does: every command flushes and summarises the
    same way on either (a live run's own SIGTERM handler, app/run.py, takes over while it runs).
    Only the main thread may handle signals: elsewhere, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(_signum, _frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old if old is not None else signal.SIG_DFL)


if __name__ == "__main__":
    from app.cli import main as _main  # the module's own identity, not __main__'s

    sys.exit(_main())
