"""The ``polarstar`` command: one sub-command per module, each with ``add_arguments`` and ``run``.

A sub-command module exposes ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int`` (the exit status). Errors a user can fix (a missing file, a bad value) are
raised as :class:`UsageError` and printed as one line with exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: sub-command name -> module implementing it
COMMANDS: dict[str, str] = {
    "cue": "app.commands.cue",
    "compare": "app.commands.compare",
    "fly": "app.commands.fly",
    "connect": "app.commands.connect",
    "replay": "app.commands.replay",
}


from app.errors import UsageError  # noqa: E402  (re-exported: ``from app.cli import UsageError``)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="polarstar", description="Motion cueing for 3-DOF rotational motion simulators.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except UsageError as exc:
        print(f"polarstar {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"polarstar {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    from app.cli import main as _main  # the module's own identity, not __main__'s

    sys.exit(_main())
