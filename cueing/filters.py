"""Washout filter design (once per parameter change) and stepping (per tick).

Design is kept apart from running: :func:`design_highpass2` etc. turn cut-offs into discrete
coefficients with the bilinear transform (pre-warped at the cut-off; :func:`bilinear`, the
algorithm of ``scipy.signal.bilinear``, in numpy alone: the chain needs no scipy at run time, and
``tests/test_cueing_core.py`` holds the two equal); :func:`biquad_step` is the
10 ms path, a transposed direct form II on floats with explicit state ``(z1, z2)``, in the
``zi -> zf`` style of ``scipy.signal.lfilter`` (and tested against it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# scipy.signal is imported only by biquad_filter (the batch form): it costs 1-2 s and ~40 MB, which
# a run of the chain need not pay.


@dataclass(frozen=True, slots=True)
class Biquad:
    """Normalised discrete coefficients ``b0 b1 b2 / 1 a1 a2`` (first order: b2 = a2 = 0)."""

    b0: float
    b1: float
    b2: float
    a1: float
    a2: float

    @property
    def ba(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([self.b0, self.b1, self.b2]), np.array([1.0, self.a1, self.a2])


def bilinear(num, den, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """The bilinear transform of the analogue ``num(s) / den(s)`` (highest power first) at sample
    rate ``fs``: the discrete ``(b, a)`` normalised to ``a[0] = 1``, as ``scipy.signal.bilinear``
    (the same operations: ``s = 2 fs (z - 1) / (z + 1)`` with the factor ``2 fs`` split between
    ``(z + 1)`` and ``(z - 1)``, numpy's polynomials, then ``scipy.signal.normalize``)."""
    b, a = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f"), np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    fac = np.sqrt(float(fs) * 2)
    zp1 = np.polynomial.Polynomial((+1, 1)) / fac
    zm1 = np.polynomial.Polynomial((-1, 1)) * fac
    n = max(len(a), len(b)) - 1
    numerator = sum(b_ * zp1 ** (n - q) * zm1 ** q for q, b_ in enumerate(b[::-1]))
    denominator = sum(a_ * zp1 ** (n - p) * zm1 ** p for p, a_ in enumerate(a[::-1]))
    bz, az = numerator.coef[::-1].copy(), np.trim_zeros(denominator.coef[::-1].copy(), "f")
    bz, az = bz / az[0], az / az[0]
    lead = 0  # scipy.signal.normalize trims the numerator's leading (near-)zeros, keeping one
    while lead < bz.size - 1 and abs(bz[lead]) <= 1e-14:
        lead += 1
    return bz[lead:], az


def _from_analog(num, den, dt_s: float, warp_radps: float) -> Biquad:
    fs = 1.0 / dt_s
    b, a = bilinear(num, den, fs) if warp_radps <= 0 else _bilinear_warped(num, den, fs, warp_radps)
    b = np.atleast_1d(np.asarray(b, dtype=float))
    a = np.atleast_1d(np.asarray(a, dtype=float))
    b = np.concatenate([b, np.zeros(3 - b.size)]) / a[0]
    a = np.concatenate([a, np.zeros(3 - a.size)]) / a[0]
    return Biquad(float(b[0]), float(b[1]), float(b[2]), float(a[1]), float(a[2]))


def _bilinear_warped(num, den, fs: float, warp_radps: float):
    # Pre-warp so the discrete response matches the analogue one exactly at warp_radps.
    nyq_radps = np.pi * fs
    w = min(warp_radps, 0.9 * nyq_radps)
    fs_w = w / (2.0 * np.tan(w / (2.0 * fs)))
    return bilinear(num, den, fs_w)


def design_highpass2(omega_radps: float, damping: float, dt_s: float) -> Biquad:
    """``s^2 / (s^2 + 2 zeta w s + w^2)``."""
    w, z = omega_radps, damping
    return _from_analog([1.0, 0.0, 0.0], [1.0, 2.0 * z * w, w * w], dt_s, w)


def design_lowpass2(omega_radps: float, damping: float, dt_s: float) -> Biquad:
    """``w^2 / (s^2 + 2 zeta w s + w^2)``."""
    w, z = omega_radps, damping
    return _from_analog([w * w], [1.0, 2.0 * z * w, w * w], dt_s, w)


def design_highpass1(omega_radps: float, dt_s: float) -> Biquad:
    """``s / (s + w)``."""
    return _from_analog([1.0, 0.0], [1.0, omega_radps], dt_s, omega_radps)


def biquad_step(c: Biquad, z: tuple[float, float], x: float) -> tuple[float, tuple[float, float]]:
    """One sample: ``(y, (z1, z2))``."""
    y = c.b0 * x + z[0]
    return y, (c.b1 * x - c.a1 * y + z[1], c.b2 * x - c.a2 * y)


def biquad_steady_state(c: Biquad, x: float) -> tuple[float, float]:
    """The state in which a constant input ``x`` has been applied forever (no transient)."""
    dc = (c.b0 + c.b1 + c.b2) / (1.0 + c.a1 + c.a2)
    y = dc * x
    z2 = c.b2 * x - c.a2 * y
    z1 = y - c.b0 * x
    return (z1, z2)


def biquad_filter(c: Biquad, x: np.ndarray, z: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, tuple[float, float]]:
    """Batch form (scipy.signal.lfilter with zi); equals repeated :func:`biquad_step`."""
    from scipy import signal

    b, a = c.ba
    y, zf = signal.lfilter(b, a, np.asarray(x, dtype=float), zi=np.asarray(z, dtype=float))
    return y, (float(zf[0]), float(zf[1]))
