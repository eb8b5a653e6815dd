"""Offline runs may hand the MPC the real future of its reference (``mpc_preview_s``): how much of
the distance to the physical limit is causality. Live runs never have it (the default is 0)."""

import numpy as np

from bounds import assert_within_bounds
from cueing.evaluation.metrics import geometric_mean, normalised_rms_error
from cueing.evaluation.optimum import manoeuvre_suite
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import simulate

CLASSICAL = DEFAULT_PARAMS.replace(algorithm="classical")
MPC = DEFAULT_PARAMS.replace(algorithm="mpc")
PREVIEW = MPC.replace(mpc_preview_s=0.5)


def score(params, samples):
    _, frames = simulate(params, samples)
    e = normalised_rms_error(
        np.array([f.ref_specific_force_mps2 for f in frames]),
        np.array([f.ref_omega_radps for f in frames]),
        np.array([f.cab_specific_force_mps2 for f in frames]),
        np.array([f.cab_omega_radps for f in frames]),
    )
    return frames, [e[k] for k in ("fx", "fy", "p", "q")]


def test_half_a_second_of_preview_brings_the_mpc_under_two_thirds_of_the_classical_error():
    suite = manoeuvre_suite(duration_scale=0.5)
    ratios = []
    for samples in (suite["steps"], suite["turns"]):
        _, c = score(CLASSICAL, samples)
        frames, m = score(PREVIEW, samples)
        assert_within_bounds(PREVIEW, frames)
        ratios.append(geometric_mean(m) / geometric_mean(c))
    assert max(ratios) < 0.67


def test_the_default_mpc_is_causal_and_ignores_what_it_could_see():
    samples = manoeuvre_suite(duration_scale=0.25)["pulses"]
    _, frames = simulate(MPC, samples)
    _, again = simulate(MPC.replace(mpc_preview_s=0.0), samples)
    assert frames == again
    # preview changes the mpc's answer, and only the mpc's
    _, seen = simulate(PREVIEW, samples)
    assert seen != frames
    _, cl = simulate(CLASSICAL, samples)
    _, cl2 = simulate(CLASSICAL.replace(mpc_preview_s=0.5), samples)
    assert cl == cl2
