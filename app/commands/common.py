"""Argument and parameter handling shared by the sub-commands."""

from __future__ import annotations

import argparse

from app.errors import UsageError
from cueing.params import ALGORITHMS, DEFAULT_PARAMS, CueingParams, ParamsError, load_params


def add_cueing_arguments(parser: argparse.ArgumentParser) -> None:
    """``--algorithm`` and ``--config``, the same in every command."""
    parser.add_argument("--algorithm", choices=ALGORITHMS, default=None, help="cueing algorithm (default: the config's, else roma)")
    parser.add_argument("--config", metavar="FILE", default=None, help="TOML file of cueing parameters (see docs/cueing.md)")


def params_from_args(args: argparse.Namespace) -> CueingParams:
    """The parameters a command runs with: defaults, then ``--config``, then ``--algorithm``."""
    try:
        params = load_params(args.config) if getattr(args, "config", None) else DEFAULT_PARAMS
        if getattr(args, "algorithm", None):
            params = params.replace(algorithm=args.algorithm)
    except ParamsError as exc:
        raise UsageError(str(exc)) from None
    return params


def live_options(args: argparse.Namespace) -> dict:
    """``run_live``'s keywords for ``--host``/``--port``/``--motor-udp``/``--rt-priority``, with bad
    values reported as one line (exit 2)."""
    from app.run import live_kwargs

    try:
        return live_kwargs(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
