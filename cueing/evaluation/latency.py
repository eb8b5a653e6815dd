"""The latency budget's trade, scored honestly: what a live link that holds the cab ``S`` seconds
late, and hands the MPC those ``S`` seconds as preview, gives the pilot.

A live chain with a budget ``S`` runs the cueing on the reference of ``S`` seconds ago, knowing
the samples that arrived since (its preview); the cab then presents at ``t`` what the aircraft did
at ``t - S``. Offline that is the pipeline handed, at each tick, exactly the samples whose source
time is at most ``S`` past it (:func:`budget_frames`), with its cues then delayed by ``S`` and
scored against the undelayed reference at the head (:func:`delayed_errors`): the error in
perception-threshold RMS units (0.17 m/s^2, 3 deg/s) the pilot feels, delay included.

:func:`delayed_optimum_errors` is the full-preview optimum (:mod:`cueing.evaluation.optimum`)
delayed the same way. No controller with the budget can reach it: the cab shown at ``t`` was
computed from the samples up to ``t`` (the reference of ``t - S`` and the ``S`` of preview since),
so it is a non-anticipating function of the aircraft, as a causal controller's cab is, while the
delayed optimum knows the future beyond ``t``. The bound for every budget is the causal one,
:func:`cueing.evaluation.optimum.causal_bound`.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from . import metrics
from .. import latency
from ..params import CueingParams
from ..pipeline import design, initial_state, step
from ..types import MotionSample


def budget_ticks(params: CueingParams, budget_s: float) -> int:
    """The budget in ticks: a sample is released at the first tick at least ``budget_s`` after
    its arrival, so the cab is this many ticks late."""
    return max(0, math.ceil(max(0.0, budget_s) / params.dt_s - 1e-6))


def budget_frames(params: CueingParams, samples: Sequence[MotionSample], budget_s: float) -> list:
    """The pipeline's frames as a live link with a latency budget runs it: each sample arrives at
    the first tick at or after its time (as :func:`cueing.pipeline.iter_ticks` delivers it), is
    held ``budget_s`` (:mod:`cueing.latency`, the live runtime's own stage) and handed to the MPC
    as preview meanwhile; ``params.mpc_preview_s`` is set to the budget. Ticks run every ``dt_s``
    from the first sample's time to the last's plus the budget. The frames' reference is the
    delayed one the chain cued (:func:`delayed_errors` scores against the undelayed one)."""
    p = params.replace(mpc_preview_s=max(0.0, float(budget_s)))
    samples = list(samples)
    if not samples:
        return []
    coeffs = design(p)
    st = initial_state(p)
    hold = latency.HoldState()
    dt = p.dt_s
    t0 = samples[0].t_s
    n = int(math.floor((samples[-1].t_s - t0) / dt + 1e-9)) + 1 + budget_ticks(p, budget_s)
    t0_ns, dt_ns = round(t0 * 1e9), round(dt * 1e9)
    frames = []
    i = 0
    for k in range(n):
        t = (t0_ns + k * dt_ns) / 1e9
        j = i
        while j < len(samples) and samples[j].t_s <= t + 1e-9:
            j += 1
        hold, (released, preview) = latency.step(p.mpc_preview_s, hold, t, samples[i:j])
        st, frame = step(p, st, t, released, coeffs, preview)
        i = j
        frames.append(frame)
    return frames


def delayed_cue_errors(ref_f_mps2, ref_omega_radps, cab_f_mps2, cab_omega_radps, delay_ticks: int) -> dict[str, float]:
    """Threshold-normalised RMS errors per cue axis of a cab ``delay_ticks`` late against the
    undelayed reference (all arrays (n, 3), one row per tick of the reference; the cab at rest,
    zero cues on the scored axes, before its first row)."""
    d = max(0, int(delay_ticks))
    cab_f, cab_w = np.asarray(cab_f_mps2), np.asarray(cab_omega_radps)
    if d:
        pad = np.zeros((d, 3))
        cab_f, cab_w = np.vstack([pad, cab_f[: cab_f.shape[0] - d]]), np.vstack([pad, cab_w[: cab_w.shape[0] - d]])
    return metrics.normalised_rms_error(ref_f_mps2, ref_omega_radps, cab_f, cab_w)


def delayed_errors(params: CueingParams, frames, budget_s: float) -> dict[str, float]:
    """The honest errors of :func:`budget_frames`' frames: the cab at each tick against the
    reference the aircraft had then (the frames' reference is the cued, delayed one: the
    aircraft's at a tick is the frames' ``budget_s`` later in the record), over the record's
    ticks (the cab at home while the first samples are held)."""
    cols = metrics.columns_from_frames(frames)
    st = lambda names: np.column_stack([cols[c] for c in names])  # noqa: E731
    d = budget_ticks(params, budget_s)
    n = len(frames) - d
    ref_f, ref_w = st(metrics.REF_F_COLUMNS)[d:], st(metrics.REF_OMEGA_COLUMNS)[d:]
    cab_f, cab_w = st(metrics.CAB_F_COLUMNS)[:n], st(metrics.CAB_OMEGA_COLUMNS)[:n]
    return metrics.normalised_rms_error(ref_f, ref_w, cab_f, cab_w)


def undelayed_errors(params: CueingParams, frames, budget_s: float) -> dict[str, float]:
    """The errors of :func:`budget_frames`' frames against the reference they cued (the delay not
    counted: what the preview alone is worth), over the ticks after the first ``budget_s``."""
    cols = metrics.columns_from_frames(frames)
    d = budget_ticks(params, budget_s)
    st = lambda names: np.column_stack([cols[c] for c in names])[d:]  # noqa: E731
    return metrics.normalised_rms_error(st(metrics.REF_F_COLUMNS), st(metrics.REF_OMEGA_COLUMNS), st(metrics.CAB_F_COLUMNS), st(metrics.CAB_OMEGA_COLUMNS))


def budget_errors(params: CueingParams, samples: Sequence[MotionSample], budget_s: float) -> dict[str, float]:
    """The honest score of ``params`` with a latency budget: :func:`budget_frames` delayed by the
    budget, against the undelayed reference."""
    return delayed_errors(params, budget_frames(params, samples, budget_s), budget_s)


def delayed_optimum_errors(params: CueingParams, solution, budget_s: float) -> dict[str, float]:
    """The full-preview optimum (an :class:`~cueing.evaluation.optimum.OptimumSolution`) delayed
    by the budget, against the undelayed reference. It knows the future beyond the budget: no
    controller with the budget reaches it (the bound for one is
    :func:`cueing.evaluation.optimum.causal_bound`)."""
    s = solution
    return delayed_cue_errors(s.ref_f_mps2, s.ref_omega_radps, s.cab_f_mps2, s.cab_omega_radps, budget_ticks(params, budget_s))
