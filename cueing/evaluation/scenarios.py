"""Built-in flights for comparisons, tuning and benchmarks, as lists of :class:`MotionSample`.

Synthetic but physically shaped (FRD, specific force at the pilot; level flight reads
``(0, 0, -g)``): onsets are smooth (raised-cosine edges of ``edge_s``), so the high-passed
content is what a pilot's inputs make, not a numerical step.
"""

from __future__ import annotations

import math

import numpy as np

from kinematics import G_MPS2

from ..types import MotionSample


def _edge(t: np.ndarray, t0: float, t1: float, edge_s: float) -> np.ndarray:
    """1 between t0 and t1 with raised-cosine edges of ``edge_s``, 0 outside."""
    up = np.clip((t - t0) / edge_s, 0.0, 1.0)
    down = np.clip((t1 - t) / edge_s, 0.0, 1.0)
    return 0.25 * (1 - np.cos(np.pi * up)) * (1 - np.cos(np.pi * down))


def _samples(t, fx, fy, fz, p, q, r) -> list[MotionSample]:
    return [MotionSample(float(t[k]), (float(fx[k]), float(fy[k]), float(fz[k])), (float(p[k]), float(q[k]), float(r[k]))) for k in range(t.size)]


def aerobatic(rate_hz: float = 30.0, seed: int = 10) -> list[MotionSample]:
    """A 120 s flight in the spirit of the paper's Fig. 10: a take-off run, a pull-up, throttle
    pulses, rolls into and out of turns, a sustained turn, sway gusts, an aileron roll and light
    turbulence, so that longitudinal, lateral and yaw cues all occur, onset and sustained."""
    t = np.arange(0.0, 120.0, 1.0 / rate_hz)
    fx = np.zeros_like(t)
    fy = np.zeros_like(t)
    fz = np.full_like(t, -G_MPS2)
    p = np.zeros_like(t)
    q = np.zeros_like(t)
    r = np.zeros_like(t)
    # take-off run and climb out
    fx += 3.0 * _edge(t, 2.0, 14.0, 0.6)
    q += 0.12 * _edge(t, 12.0, 14.0, 0.4)
    fz -= 4.0 * _edge(t, 12.0, 14.0, 0.4)
    # throttle pulses (surge onsets both ways)
    for t0, a in ((20.0, 2.0), (26.0, -2.5), (32.0, 1.5)):
        fx += a * _edge(t, t0, t0 + 2.0, 0.3)
    # roll into a right turn, hold, roll out; then a left turn
    for t0, sgn in ((40.0, 1.0), (60.0, -1.0)):
        p += sgn * 0.5 * (_edge(t, t0, t0 + 1.0, 0.25) - _edge(t, t0 + 10.0, t0 + 11.0, 0.25))
        turn = _edge(t, t0 + 1.0, t0 + 10.0, 0.5)
        r += sgn * 0.18 * turn
        q += 0.05 * turn
        fz -= (G_MPS2 / math.cos(math.radians(30)) - G_MPS2) * turn
    # sideslip / sway gusts
    for t0, a in ((76.0, 1.5), (79.0, -1.8), (82.0, 1.0)):
        fy += a * _edge(t, t0, t0 + 0.8, 0.2)
    # aileron roll: 360 deg at ~1.5 rad/s
    p += 1.5 * _edge(t, 90.0, 94.2, 0.3)
    # yaw doublet (rudder)
    r += 0.3 * (_edge(t, 100.0, 101.5, 0.3) - _edge(t, 101.5, 103.0, 0.3))
    fy += 0.8 * (_edge(t, 100.0, 101.5, 0.3) - _edge(t, 101.5, 103.0, 0.3))
    # light turbulence throughout (noise smoothed over half a second)
    rng = np.random.default_rng(seed)
    k = int(rate_hz / 2)
    for arr, amp in ((fx, 0.1), (fy, 0.1), (fz, 0.2), (p, 0.005), (q, 0.005), (r, 0.002)):
        arr += amp * np.convolve(rng.normal(size=t.size), np.ones(k) / math.sqrt(k), "same")
    return _samples(t, fx, fy, fz, p, q, r)


def onset_suite(rate_hz: float = 30.0) -> dict[str, list[MotionSample]]:
    """Short onset-rich signals (8 s each) for tuning: surge and sway steps and pulses, and a
    band-limited random surge/sway."""
    t = np.arange(0.0, 8.0, 1.0 / rate_hz)
    z = np.zeros_like(t)
    g = np.full_like(t, -G_MPS2)
    rng = np.random.default_rng(5)
    noise_x = np.convolve(rng.normal(size=t.size), np.ones(8) / 8, "same") * 3
    noise_y = np.convolve(rng.normal(size=t.size), np.ones(8) / 8, "same") * 2
    step = 2.0 * _edge(t, 1.0, 99.0, 0.1)
    pulse = 3.0 * _edge(t, 1.0, 1.3, 0.05)
    long_pulse = 2.0 * _edge(t, 1.0, 2.0, 0.1)
    return {
        "surge-step": _samples(t, step, z, g, z, z, z),
        "surge-pulse-0.3s": _samples(t, pulse, z, g, z, z, z),
        "surge-pulse-1s": _samples(t, long_pulse, z, g, z, z, z),
        "brake-step": _samples(t, -step, z, g, z, z, z),
        "sway-step": _samples(t, z, 0.75 * step, g, z, z, z),
        "sway-pulse-0.3s": _samples(t, z, -pulse, g, z, z, z),
        "random-surge-sway": _samples(t, noise_x, noise_y, g, z, z, z),
    }


def onset_family(
    rate_hz: float = 30.0,
    amplitude_mps2: float = 2.0,
    edge_s: float = 0.1,
    onset_s: float = 1.0,
    duration_s: float = 8.0,
) -> dict[str, list[MotionSample]]:
    """Flights a causal controller cannot tell apart at their onset: from level trim at rest, a
    surge step and surge pulses of 0.3 s and 1 s, all of ``amplitude_mps2`` with raised-cosine
    edges of ``edge_s`` starting at ``onset_s``, and the same three for sway (``duration_s`` long,
    at ``rate_hz``). The three of an axis are equal until each pulse starts to end (``onset_s +
    pulse - edge_s``), surge and sway until the onset: the family of
    :func:`cueing.evaluation.optimum.joint_causal_bound`."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    z = np.zeros_like(t)
    g = np.full_like(t, -G_MPS2)
    shapes = {
        "step": amplitude_mps2 * _edge(t, onset_s, duration_s + 1e3, edge_s),
        "pulse-0.3s": amplitude_mps2 * _edge(t, onset_s, onset_s + 0.3, edge_s),
        "pulse-1s": amplitude_mps2 * _edge(t, onset_s, onset_s + 1.0, edge_s),
    }
    out = {f"surge-{name}": _samples(t, f, z, g, z, z, z) for name, f in shapes.items()}
    out.update({f"sway-{name}": _samples(t, z, f, g, z, z, z) for name, f in shapes.items()})
    return out


BUILTIN = {"aerobatic": aerobatic}
