"""Hypothesis strategies for input signals (steps, sines, noise) and their rendering, shared by
the property tests."""

import numpy as np
from hypothesis import strategies as st


def signal_strategy(step_amp: float = 80.0, step_t_max: float = 3.0, sine_amp: float = 50.0, noise_amp: float = 100.0):
    """``("step", a, t0)``, ``("sine", a, w)`` or ``("noise", a, seed)``."""
    return st.one_of(
        st.builds(lambda a, t0: ("step", a, t0), st.floats(-step_amp, step_amp), st.floats(0, step_t_max)),
        st.builds(lambda a, w: ("sine", a, w), st.floats(-sine_amp, sine_amp), st.floats(0.05, 40)),
        st.builds(lambda a, seed: ("noise", a, seed), st.floats(0, noise_amp), st.integers(0, 2**16)),
    )


def render(sig, n: int, hz: float) -> np.ndarray:
    """``n`` samples at ``hz`` of a signal drawn from :func:`signal_strategy`."""
    t = np.arange(n) / hz
    kind, a, x = sig
    if kind == "step":
        return np.where(t >= x, a, 0.0)
    if kind == "sine":
        return a * np.sin(x * t)
    return a * np.random.default_rng(x).normal(size=n)
