"""``polarstar tune --algorithm ALG -o TUNED.toml``: fit the algorithm's parameters to flights.

This module is the command's parser, light to import (``polarstar --help`` loads no numpy); the
run is app/commands/tune_run.py. The numeric core (parameter table, objective, split, optimisers)
is cueing/evaluation/tuning.py. The report goes to ``TUNED.toml.report.md``; the terminal gets
its summary. See docs/tune.md.
"""

from __future__ import annotations

import argparse
from typing import NamedTuple

from app.commands.common import add_preview_argument
from cueing.params import ALGORITHMS

HELP = "fit an algorithm's parameters to flights (held-out evaluation, resumable, local processes or a Dask cluster)"

#: ``cueing.evaluation.tuning.OPTIMISERS`` and ``AXIS_TOLERANCE``, spelt here so the parser needs no
#: numpy (tests/test_tune.py checks that they agree)
OPTIMISER_NAMES = ("cma", "tpe", "de", "random")
DEFAULT_AXIS_TOLERANCE = 0.2

class Quick(NamedTuple):
    """What ``--quick`` shrinks: the points it evaluates per algorithm (an MPC point costs about 8
    of the others) and the share of the built-in manoeuvres' length it flies (it leaves out the
    120 s aerobatic flight too)."""

    evaluations: dict[str, int]
    duration_scale: float


QUICK = Quick({"classical": 12, "roma": 12, "mpc": 3}, 0.25)
QUICK_EVALUATIONS, QUICK_DURATION_SCALE = QUICK


def add_cluster_arguments(parser: argparse.ArgumentParser) -> None:
    """``--workers N`` (local processes) and ``--scheduler ADDRESS`` (a Dask cluster)."""
    parser.add_argument("--workers", type=int, default=None, metavar="N", help="local worker processes (default: one per core; 1 = in this process)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run the evaluations on the Dask cluster at ADDRESS (e.g. tcp://127.0.0.1:8786) instead of local processes")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algorithm", choices=ALGORITHMS, required=True, help="the algorithm to tune")
    parser.add_argument(
        "--flights", nargs="+", default=None, metavar="DIR|FILE|NAME",
        help="flights to tune on: folders of logs / cue CSVs, single files, JSBSim manoeuvre names (default: the built-in suite)",
    )
    parser.add_argument("--config", metavar="RIG.toml", default=None, help="TOML file of cueing parameters to start from (the rig's bounds, ...)")
    add_preview_argument(parser)
    parser.add_argument("-o", "--output", metavar="TUNED.toml", required=True, help="the tuned parameters (TOML, for --config); the report goes beside it, TUNED.toml.report.md")
    parser.add_argument("--force", action="store_true", help="replace an existing TUNED.toml (and its report)")
    parser.add_argument("--optimiser", choices=OPTIMISER_NAMES, default="cma", help="optimiser (default cma: CMA-ES, chosen by measurement, docs/tune.md)")
    parser.add_argument("--evaluations", type=int, default=None, metavar="N", help="points to evaluate, the start included (default: 300 classical/roma, 60 mpc)")
    parser.add_argument(
        "--quick", action="store_true",
        help=f"a trial run in under a minute: {QUICK_EVALUATIONS['classical']} points ({QUICK_EVALUATIONS['mpc']} for mpc; unless --evaluations), "
             f"the built-in suite without its 120 s aerobatic flight and its manoeuvres flown at {QUICK_DURATION_SCALE:g} of their length "
             "(unless --flights), and no physical-limit stage",
    )
    parser.add_argument("--seed", type=int, default=0, help="the optimiser's seed (default 0): the same seed gives the same tune")
    parser.add_argument(
        "--axis-tolerance", type=float, default=DEFAULT_AXIS_TOLERANCE, metavar="F",
        help=f"how much worse than the start any scored axis of a fitting flight may get before a candidate is penalised "
             f"(default {DEFAULT_AXIS_TOLERANCE:g} = 20 %%; inf: no guard, the plain score; docs/tune.md)",
    )
    parser.add_argument(
        "--latency-budget", type=float, default=None, metavar="S",
        help="tune for a live link with this latency budget (connect --latency-budget S): every run holds its samples S seconds, "
             "gives them to the MPC as its preview and is scored with its cab S late against the undelayed aircraft; "
             "the TOML then carries latency_budget_s (default: none, the offline --preview)",
    )
    parser.add_argument("--restart", action="store_true", help="discard the evaluated points of an earlier tune (TUNED.toml.evals.jsonl) instead of replaying them")
    add_cluster_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from app.commands.tune_run import run as run_tune

    return run_tune(args, quick=QUICK if getattr(args, "quick", False) else None)


def __getattr__(name: str):
    """The run's names (``Evaluator``, ``load_flights``...) from here too, loaded when first asked."""
    if name.startswith("__"):
        raise AttributeError(name)
    from app.commands import tune_run

    return getattr(tune_run, name)
