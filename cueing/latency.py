"""The latency budget: a live link's samples held ``budget_s`` before the chain takes them, and
handed to the MPC meanwhile as its preview (docs/mpc.md, "The latency budget").

A live source knows no future; holding what arrives for ``S`` seconds makes the last ``S`` seconds
a known future for a chain that runs ``S`` behind. The cab is then ``S`` late; in exchange the MPC
sees ``S`` ahead of the reference it cues. ``step`` is the pure stage: per tick the samples that
arrived, out the samples released to the chain (those that arrived at least ``budget_s`` ago) and
the ones still held (the preview, in arrival order). A budget of 0 releases every sample on
arrival (causal).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

from .types import MotionSample

#: a sample is released at the first tick at least this close to its arrival plus the budget
_TOLERANCE_S = 1e-9


class HoldState(NamedTuple):
    """The held samples and their arrival ticks (loop time, s), oldest first."""

    held: tuple[MotionSample, ...] = ()
    arrivals_s: tuple[float, ...] = ()


def step(budget_s: float, state: HoldState, t_s: float, arrived: Sequence[MotionSample]) -> tuple[HoldState, tuple[tuple[MotionSample, ...], tuple[MotionSample, ...]]]:
    """One tick at loop time ``t_s``: ``arrived`` joins the held samples; those that arrived at
    least ``budget_s`` ago are released. Returns ``(state, (released, preview))``."""
    held = state.held + tuple(arrived)
    arrivals = state.arrivals_s + (t_s,) * len(arrived)
    n = 0
    while n < len(held) and arrivals[n] + budget_s <= t_s + _TOLERANCE_S:
        n += 1
    return HoldState(held[n:], arrivals[n:]), (held[:n], held[n:])


def release_all(state: HoldState) -> tuple[HoldState, tuple[MotionSample, ...]]:
    """Everything held, released at once (the budget dropped to 0, or the source changed)."""
    return HoldState(), state.held
