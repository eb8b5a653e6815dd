"""A short preview is used well: handed more of the future, the MPC is no worse (the latency
budget's preview, docs/mpc.md). Ticks handed less than ``cueing.mpc.PREVIEW_FULL_S`` of the future
are partly causal (the rate weight between the causal and the preview one, the guard loosened in
proportion), so a few ticks of preview no longer switch the MPC onto its full-preview tuning."""

import math

import pytest

from cueing import mpc
from cueing.evaluation.latency import budget_frames, undelayed_errors
from cueing.evaluation.scenarios import onset_suite
from cueing.mpc_design import preview_rate_weight
from cueing.params import DEFAULT_PARAMS

MPC = DEFAULT_PARAMS.replace(algorithm="mpc")
SUITE = onset_suite()


#: the previews checked, 0 to 1 s (the latency budgets and the scripted flights' default)
PREVIEWS_S = (0.0, 0.025, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0)


def pair_error(e: dict, axes) -> float:
    """A case's error: the root sum of squares of its two axes' threshold RMS, the whole cue of the
    pair (what the MPC minimises; the geometric mean of the two has no floor: a cab that gives up
    one cue of the pair scores near 0 on it)."""
    return math.sqrt(sum(e[a] ** 2 for a in axes))


@pytest.mark.parametrize("name, axes", [("surge-pulse-0.3s", ("fx", "q")), ("surge-pulse-1s", ("fx", "q")), ("surge-step", ("fx", "q")),
                                        ("sway-step", ("fy", "p")), ("sway-pulse-0.3s", ("fy", "p"))])
def test_more_preview_is_never_worse_on_generated_onsets(name, axes):
    # scored undelayed: what the preview alone is worth (with 50 ms the 0.3 s pulse was once 1.84x
    # the causal run's error); 0.5 % for the 0.3 s sway pulse, whose error stays within 0.3 % of the
    # causal run's up to 200 ms of preview
    scores = [pair_error(undelayed_errors(MPC, budget_frames(MPC, SUITE[name], s), s), axes) for s in PREVIEWS_S]
    for i in range(1, len(scores)):
        assert scores[i] <= min(scores[:i]) * 1.005, (name, PREVIEWS_S[i], scores)


def test_the_preview_fraction_grows_with_the_ticks_known_and_is_whole_at_the_full_length():
    fr = [mpc.preview_fraction(MPC, k) for k in range(0, 80)]
    assert mpc.preview_fraction(MPC, None) == 0.0 and fr[0] == 0.0
    assert all(a <= b for a, b in zip(fr, fr[1:]))
    assert fr[int(round(mpc.PREVIEW_FULL_S / MPC.dt_s))] == 1.0 and fr[-1] == 1.0


def test_the_rate_weight_runs_from_the_causal_one_to_the_preview_one():
    w = [preview_rate_weight(MPC, f) for f in (0.0, 0.25, 0.5, 1.0)]
    assert w[0] == MPC.mpc_weight_rate and w[-1] == MPC.mpc_preview_weight_rate
    assert w[0] > w[1] > w[2] > w[3]
