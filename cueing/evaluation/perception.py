"""What the pilot perceives: vestibular models of the semicircular canals and the otoliths.

Continuous models (Telban & Cardullo 2005 form), per head axis:

- semicircular canals, input angular velocity (rad/s), output perceived angular velocity (rad/s)::

      H_scc(s) = tauL taua s^2 / ((tauL s + 1)(tauS s + 1)(taua s + 1))

  with ``tauL`` = 6.1 s (roll), 5.3 s (pitch), 10.2 s (yaw), ``tauS`` = 0.1 s, ``taua`` = 30 s
  (adaptation). Zero DC gain (a steady turn stops being felt), a plateau of about 1 between
  ``1/tauL`` and ``1/tauS`` and a first-order roll-off above ``1/tauS``.

- otoliths, input specific force (m/s^2), output perceived specific force (m/s^2)::

      H_oto(s) = K (taua s + 1) / ((tauL s + 1)(tauS s + 1))

  with K = 0.4, taua = 13.2 s, tauL = 5.33 s, tauS = 0.66 s. DC gain K, a mid-band plateau of
  ``K taua / tauL`` (about 1) between ``1/tauL`` and ``1/tauS``, first-order roll-off above.

Design is kept apart from running (house style): :func:`design_filter` turns a continuous
``(num, den)`` into discrete :class:`FilterCoeffs` once (Tustin / bilinear, with scipy.signal);
:func:`step` advances one sample on plain floats with explicit state (direct form II transposed,
the same arithmetic as ``scipy.signal.lfilter``); :func:`filter_batch` is the vectorised form.
:func:`design_vestibular`, :func:`vestibular_initial_state` and :func:`vestibular_step` bundle the
six channels (otolith x, y, z; canal roll, pitch, yaw) for the 10 ms loop; :func:`perceive` does the
same on whole records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from kinematics import G_MPS2

#: canal long time constant per axis (s)
CANAL_TAU_L_S = {"roll": 6.1, "pitch": 5.3, "yaw": 10.2}
#: canal short time constant (s)
CANAL_TAU_S_S = 0.1
#: canal adaptation time constant (s)
CANAL_TAU_A_S = 30.0

OTOLITH_GAIN = 0.4
OTOLITH_TAU_A_S = 13.2
OTOLITH_TAU_L_S = 5.33
OTOLITH_TAU_S_S = 0.66

#: body rate index -> canal axis: p is roll, q is pitch, r is yaw
CANAL_AXES = ("roll", "pitch", "yaw")

DEFAULT_DT_S = 0.01


def canal_tf(axis: str) -> tuple[np.ndarray, np.ndarray]:
    """Semicircular-canal transfer function of ``axis`` ("roll", "pitch", "yaw").

    Returns ``(num, den)``: polynomial coefficients in s, highest power first.
    """
    try:
        tau_l = CANAL_TAU_L_S[axis]
    except KeyError:
        raise ValueError(f"axis must be one of {sorted(CANAL_TAU_L_S)}, got {axis!r}") from None
    tau_s, tau_a = CANAL_TAU_S_S, CANAL_TAU_A_S
    num = np.array([tau_l * tau_a, 0.0, 0.0])
    den = np.polymul(np.polymul([tau_l, 1.0], [tau_s, 1.0]), [tau_a, 1.0])
    return num, np.asarray(den, dtype=float)


def otolith_tf() -> tuple[np.ndarray, np.ndarray]:
    """Otolith transfer function (specific force in, perceived specific force out).

    Returns ``(num, den)``: polynomial coefficients in s, highest power first.
    """
    num = OTOLITH_GAIN * np.array([OTOLITH_TAU_A_S, 1.0])
    den = np.polymul([OTOLITH_TAU_L_S, 1.0], [OTOLITH_TAU_S_S, 1.0])
    return num, np.asarray(den, dtype=float)


@dataclass(frozen=True, slots=True)
class FilterCoeffs:
    """A discrete IIR filter ``b(z)/a(z)``, normalised so ``a[0] == 1``, for a sample period ``dt_s``.

    ``b`` and ``a`` have the same length ``order + 1`` (zero-padded), as direct form II transposed needs.
    """

    b: tuple[float, ...]
    a: tuple[float, ...]
    dt_s: float

    def __post_init__(self) -> None:
        b = tuple(float(v) for v in self.b)
        a = tuple(float(v) for v in self.a)
        if len(a) < 1 or len(b) != len(a):
            raise ValueError(f"b and a must have the same non-zero length, got {len(b)} and {len(a)}")
        if a[0] != 1.0:
            raise ValueError(f"a[0] must be 1 (normalised), got {a[0]!r}")
        if not all(math.isfinite(v) for v in b + a):
            raise ValueError("filter coefficients must be finite")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ValueError(f"dt_s must be a positive finite number, got {self.dt_s!r}")
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "a", a)

    @property
    def order(self) -> int:
        return len(self.a) - 1


def design_filter(num, den, dt_s: float = DEFAULT_DT_S) -> FilterCoeffs:
    """Discretise a continuous ``num(s)/den(s)`` for sample period ``dt_s`` (Tustin / bilinear)."""
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be a positive finite number, got {dt_s!r}")
    bd, ad = signal.bilinear(np.asarray(num, float), np.asarray(den, float), fs=1.0 / dt_s)
    bd = np.atleast_1d(bd) / ad[0]
    ad = np.atleast_1d(ad) / ad[0]
    n = max(bd.size, ad.size)
    bd = np.concatenate([np.zeros(n - bd.size), bd]) if bd.size < n else bd
    ad = np.concatenate([ad, np.zeros(n - ad.size)]) if ad.size < n else ad
    return FilterCoeffs(b=tuple(bd), a=tuple(ad), dt_s=dt_s)


def zero_state(coeffs: FilterCoeffs) -> tuple[float, ...]:
    """Filter state of a filter that has only ever seen zeros."""
    return (0.0,) * coeffs.order


def steady_state(coeffs: FilterCoeffs, x0: float) -> tuple[float, ...]:
    """Filter state of a filter that has seen the constant input ``x0`` forever."""
    if coeffs.order == 0:
        return ()
    zi = signal.lfilter_zi(coeffs.b, coeffs.a) * float(x0)
    return tuple(float(v) for v in zi)


def step(coeffs: FilterCoeffs, state: tuple[float, ...], x: float) -> tuple[tuple[float, ...], float]:
    """Advance one sample: ``(state, x) -> (state, y)``, plain floats, direct form II transposed.

    The arithmetic is the same, operation for operation, as ``scipy.signal.lfilter``.
    """
    b, a = coeffs.b, coeffs.a
    n = len(a) - 1
    if n == 0:
        return state, b[0] * x
    z = state
    y = z[0] + b[0] * x
    new = [0.0] * n
    for i in range(n - 1):
        new[i] = z[i + 1] + b[i + 1] * x - a[i + 1] * y
    new[n - 1] = b[n] * x - a[n] * y
    return tuple(new), y


def filter_batch(
    coeffs: FilterCoeffs, x, state: tuple[float, ...] | None = None
) -> tuple[np.ndarray, tuple[float, ...]]:
    """Filter a whole 1-D record: ``(x, state) -> (y, state)``; ``state=None`` starts from zeros.

    Filtering in chunks, passing the returned state on, gives the same result as one call.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"x must be 1-D, got shape {x.shape}")
    if coeffs.order == 0:
        return coeffs.b[0] * x, ()
    zi = np.asarray(zero_state(coeffs) if state is None else state, dtype=float)
    if zi.shape != (coeffs.order,):
        raise ValueError(f"state must have {coeffs.order} entries, got {zi.shape}")
    if x.size == 0:
        return x.copy(), tuple(float(v) for v in zi)
    y, zf = signal.lfilter(coeffs.b, coeffs.a, x, zi=zi)
    return y, tuple(float(v) for v in zf)


# --- the six vestibular channels, for the 10 ms loop and for whole records ----------------------


@dataclass(frozen=True, slots=True)
class VestibularCoeffs:
    """Discrete vestibular models for one sample period: otolith (x, y, z) and canals (roll, pitch, yaw)."""

    otolith: FilterCoeffs
    canal: tuple[FilterCoeffs, FilterCoeffs, FilterCoeffs]
    dt_s: float


@dataclass(frozen=True, slots=True)
class VestibularState:
    """Filter states: ``otolith[i]`` for specific force axis x, y, z; ``canal[i]`` for p, q, r."""

    otolith: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]
    canal: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]


def design_vestibular(dt_s: float = DEFAULT_DT_S) -> VestibularCoeffs:
    """Design the discrete vestibular models once for sample period ``dt_s``."""
    oto = design_filter(*otolith_tf(), dt_s)
    canal = tuple(design_filter(*canal_tf(axis), dt_s) for axis in CANAL_AXES)
    return VestibularCoeffs(otolith=oto, canal=canal, dt_s=dt_s)


def vestibular_initial_state(
    coeffs: VestibularCoeffs,
    specific_force_mps2=(0.0, 0.0, -G_MPS2),
    omega_radps=(0.0, 0.0, 0.0),
) -> VestibularState:
    """State of a pilot who has felt ``specific_force_mps2`` and ``omega_radps`` (FRD) forever.

    The default is sitting still and level: at rest the otoliths feel gravity, the canals nothing.
    """
    f = tuple(float(v) for v in specific_force_mps2)
    w = tuple(float(v) for v in omega_radps)
    return VestibularState(
        otolith=tuple(steady_state(coeffs.otolith, v) for v in f),
        canal=tuple(steady_state(c, v) for c, v in zip(coeffs.canal, w)),
    )


def vestibular_step(
    coeffs: VestibularCoeffs, state: VestibularState, specific_force_mps2, omega_radps
) -> tuple[VestibularState, tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """One tick: ``(state, f, omega) -> (state, (perceived f, perceived omega))``, body FRD, SI."""
    oto_states, f_out = [], []
    for z, x in zip(state.otolith, specific_force_mps2):
        z, y = step(coeffs.otolith, z, float(x))
        oto_states.append(z)
        f_out.append(y)
    canal_states, w_out = [], []
    for c, z, x in zip(coeffs.canal, state.canal, omega_radps):
        z, y = step(c, z, float(x))
        canal_states.append(z)
        w_out.append(y)
    new = VestibularState(otolith=tuple(oto_states), canal=tuple(canal_states))
    return new, (tuple(f_out), tuple(w_out))


def perceive(specific_force_mps2, omega_radps, dt_s: float = DEFAULT_DT_S, *, initial: str = "steady"):
    """Perceived specific force and angular velocity for whole records (arrays of shape (n, 3)).

    ``initial="steady"``: each channel starts as if its first value had been felt forever (no
    start-up transient from gravity); ``initial="zero"``: filters start from rest at zero input.
    Returns ``(f_perceived (n, 3), omega_perceived (n, 3))``.
    """
    f = np.asarray(specific_force_mps2, dtype=float)
    w = np.asarray(omega_radps, dtype=float)
    if f.ndim != 2 or f.shape[1] != 3 or w.shape != f.shape:
        raise ValueError(f"need two (n, 3) arrays of equal shape, got {f.shape} and {w.shape}")
    if initial not in ("steady", "zero"):
        raise ValueError(f"initial must be 'steady' or 'zero', got {initial!r}")
    coeffs = design_vestibular(dt_s)
    f_out = np.empty_like(f)
    w_out = np.empty_like(w)
    for i in range(3):
        if f.shape[0] == 0:
            break
        zi = steady_state(coeffs.otolith, f[0, i]) if initial == "steady" else None
        f_out[:, i], _ = filter_batch(coeffs.otolith, f[:, i], zi)
        zi = steady_state(coeffs.canal[i], w[0, i]) if initial == "steady" else None
        w_out[:, i], _ = filter_batch(coeffs.canal[i], w[:, i], zi)
    return f_out, w_out
