"""The latency budget's trade, scored honestly: what a live link that holds the cab ``S`` seconds
late, and hands the MPC those ``S`` seconds as preview, gives the pilot.

A live chain with a budget ``S`` runs the cueing on the reference of ``S`` seconds ago, knowing
the samples that arrived since (its preview); the cab then presents at ``t`` what the aircraft did
at ``t - S``. Offline that is the pipeline handed, at each tick, exactly the samples whose source
time is at most ``S`` past it (:func:`budget_frames`), with its cues then delayed by ``S`` and
scored against the undelayed reference at the head (:func:`delayed_errors`): the error in
perception-threshold RMS units (0.17 m/s^2, 3 deg/s) the pilot feels, delay included.

:func:`delayed_optimum_errors` is the full-preview optimum (:mod:`cueing.evaluation.optimum`)
delayed the same way: the room a budget of ``S`` opens for any algorithm.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from . import metrics
from ..params import CueingParams
from ..pipeline import design, initial_state, step
from ..types import MotionSample


def budget_ticks(params: CueingParams, budget_s: float) -> int:
    """The budget as a whole number of ticks (the cab is this many ticks late)."""
    return int(round(max(0.0, budget_s) / params.dt_s))


def budget_frames(params: CueingParams, samples: Sequence[MotionSample], budget_s: float) -> list:
    """The pipeline's frames when each tick is handed, as its preview, the samples whose source
    time lies at most ``budget_s`` past the tick (what a live link with that budget holds; none at
    0, the causal run). ``params.mpc_preview_s`` is set to the budget; ticks run every ``dt_s``
    from the first sample's time to the last's, each sample delivered at the first tick at or
    after its time (as :func:`cueing.pipeline.iter_ticks`)."""
    p = params.replace(mpc_preview_s=max(0.0, float(budget_s)))
    samples = list(samples)
    if not samples:
        return []
    coeffs = design(p)
    st = initial_state(p)
    dt = p.dt_s
    t0 = samples[0].t_s
    n = int(np.floor((samples[-1].t_s - t0) / dt + 1e-9)) + 1
    t0_ns, dt_ns = round(t0 * 1e9), round(dt * 1e9)
    frames = []
    i = j_end = 0
    look = p.mpc_preview_s
    for k in range(n):
        t = (t0_ns + k * dt_ns) / 1e9
        j = i
        while j < len(samples) and samples[j].t_s <= t + 1e-9:
            j += 1
        preview: Sequence[MotionSample] = ()
        if look > 0.0:
            j_end = max(j_end, j)
            while j_end < len(samples) and samples[j_end].t_s <= t + look + 1e-9:
                j_end += 1
            preview = samples[j:j_end]
        st, frame = step(p, st, t, samples[i:j], coeffs, preview)
        i = j
        frames.append(frame)
    return frames


def _delayed(x: np.ndarray, d: int) -> np.ndarray:
    """``x`` (n, 3) ``d`` rows late, the cab at rest (zero cues on the scored axes) before."""
    if d <= 0:
        return x
    out = np.zeros_like(x)
    out[d:] = x[: x.shape[0] - d]
    return out


def delayed_cue_errors(ref_f_mps2, ref_omega_radps, cab_f_mps2, cab_omega_radps, delay_ticks: int) -> dict[str, float]:
    """Threshold-normalised RMS errors per cue axis of a cab ``delay_ticks`` late against the
    undelayed reference (all arrays (n, 3), one row per tick)."""
    return metrics.normalised_rms_error(ref_f_mps2, ref_omega_radps, _delayed(np.asarray(cab_f_mps2), delay_ticks), _delayed(np.asarray(cab_omega_radps), delay_ticks))


def delayed_errors(params: CueingParams, frames, budget_s: float) -> dict[str, float]:
    """:func:`delayed_cue_errors` of a run's frames, the cab late by the budget."""
    cols = metrics.columns_from_frames(frames)
    st = lambda names: np.column_stack([cols[c] for c in names])  # noqa: E731
    return delayed_cue_errors(st(metrics.REF_F_COLUMNS), st(metrics.REF_OMEGA_COLUMNS), st(metrics.CAB_F_COLUMNS), st(metrics.CAB_OMEGA_COLUMNS), budget_ticks(params, budget_s))


def budget_errors(params: CueingParams, samples: Sequence[MotionSample], budget_s: float) -> dict[str, float]:
    """The honest score of ``params`` with a latency budget: :func:`budget_frames` delayed by the
    budget, against the undelayed reference."""
    return delayed_errors(params, budget_frames(params, samples, budget_s), budget_s)


def delayed_optimum_errors(params: CueingParams, solution, budget_s: float) -> dict[str, float]:
    """The full-preview optimum (an :class:`~cueing.evaluation.optimum.OptimumSolution`) delayed
    by the budget, against the undelayed reference."""
    s = solution
    return delayed_cue_errors(s.ref_f_mps2, s.ref_omega_radps, s.cab_f_mps2, s.cab_omega_radps, budget_ticks(params, budget_s))
