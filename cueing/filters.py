"""Washout filter design (scipy.signal, once per parameter change) and stepping (per tick).

Design is kept apart from running: :func:`design_highpass2` etc. turn cut-offs into discrete
coefficients with the bilinear transform (pre-warped at the cut-off); :func:`biquad_step` is the
10 ms path, a transposed direct form II on floats with explicit state ``(z1, z2)``, in the
``zi -> zf`` style of ``scipy.signal.lfilter`` (and tested against it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# scipy.signal is imported where a filter is designed, not here: it costs ~0.5 s, and the command
# line's --help (and any import of the chain) should not pay it before a filter is needed.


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


def _from_analog(num, den, dt_s: float, warp_radps: float) -> Biquad:
    from scipy import signal

    fs = 1.0 / dt_s
    b, a = signal.bilinear(num, den, fs=fs) if warp_radps <= 0 else _bilinear_warped(num, den, fs, warp_radps)
    b = np.atleast_1d(np.asarray(b, dtype=float))
    a = np.atleast_1d(np.asarray(a, dtype=float))
    b = np.concatenate([b, np.zeros(3 - b.size)]) / a[0]
    a = np.concatenate([a, np.zeros(3 - a.size)]) / a[0]
    return Biquad(float(b[0]), float(b[1]), float(b[2]), float(a[1]), float(a[2]))


def _bilinear_warped(num, den, fs: float, warp_radps: float):
    from scipy import signal

    # Pre-warp so the discrete response matches the analogue one exactly at warp_radps.
    nyq_radps = np.pi * fs
    w = min(warp_radps, 0.9 * nyq_radps)
    fs_w = w / (2.0 * np.tan(w / (2.0 * fs)))
    return signal.bilinear(num, den, fs=fs_w)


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
