"""Offline runs may hand the MPC the real future of its reference (``mpc_preview_s``): how much of
the distance to the physical limit is causality. Live runs never have it (the default is 0)."""

import numpy as np
import pytest

from bounds import assert_within_bounds
from cueing.evaluation.metrics import geometric_mean, normalised_rms_error
from cueing.evaluation.optimum import manoeuvre_suite
from cueing.evaluation.scenarios import onset_suite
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
    # the cueing's own figure: the drive limits off (exact inverse). With them on (the default),
    # the azimuth gate holds both algorithms level while the azimuth swings from level, which helps
    # the classical washout on turns and costs the previewing MPC: measured 0.67 / 0.69 (steps / turns)
    suite = manoeuvre_suite(duration_scale=0.5)
    ratios = []
    for samples in (suite["steps"], suite["turns"]):
        exact = dict(motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0)
        _, c = score(CLASSICAL.replace(**exact), samples)
        frames, m = score(PREVIEW.replace(**exact), samples)
        assert_within_bounds(PREVIEW.replace(**exact), frames)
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


# --- the known future in the commands and the live loop (--preview) ---------------------------


def _jsbsim_available() -> bool:
    try:
        import jsbsim  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.jsbsim
@pytest.mark.skipif(not _jsbsim_available(), reason="needs jsbsim")
def test_a_scripted_flight_live_on_a_fake_clock_flies_ahead_and_matches_its_offline_run_frame_for_frame():
    from aircraft.manoeuvres import make_manoeuvre_source
    from app.commands.fly import fly_headless
    from app.loop import FakeClock
    from app.run import RunConfig, run_live

    params = MPC.replace(mpc_preview_s=1.0)
    factory = lambda: make_manoeuvre_source("pull-up", duration_s=3.0)  # noqa: E731
    offline, causal = [], []
    with factory() as src:
        fly_headless(src, params, on_frame=offline.append)
    with factory() as src:
        fly_headless(src, params.replace(mpc_preview_s=0.0), on_frame=causal.append)
    live = []
    # on the plain-Python chain, so the frames compare bit for bit (the compiled tick is held to
    # it within 1e-9 in test_live_compiled.py): what is tested is what the loop knew ahead
    config = RunConfig(view=False, duration_s=len(offline) * params.dt_s - 0.005, compiled_chain=False)
    run_live(factory, params, config, clock=FakeClock(), on_frame=live.append)
    assert len(live) == len(offline)
    assert live == offline  # bit for bit: the loop flew JSBSim a second ahead and knew what offline knew
    assert max(abs(a.cab_rad[1] - b.cab_rad[1]) for a, b in zip(offline, causal)) > 1e-5  # and the preview was used


def test_a_log_replayed_in_real_time_hands_the_mpc_the_same_future_as_the_offline_run():
    from app.loop import FakeClock
    from app.run import RunConfig, run_live
    from app.sources import IteratorSource

    samples = onset_suite()["surge-pulse-0.3s"]
    _, expected = simulate(PREVIEW, samples)
    live = []
    config = RunConfig(view=False, duration_s=len(expected) * PREVIEW.dt_s - 0.005, compiled_chain=False)  # bit for bit, as above
    run_live(lambda: IteratorSource(samples), PREVIEW, config, clock=FakeClock(), on_frame=live.append)
    assert live == expected


def test_a_live_link_source_gets_no_preview_and_the_loop_stays_causal():
    from app.runtime import LiveRuntime
    from app.sources import IteratorSource

    samples = onset_suite()["surge-pulse-0.3s"]

    class Causal:  # what a MAVLink source looks like to the loop: poll, status, close, no ahead()
        def __init__(self):
            self._it = IteratorSource(samples)
            self.poll, self.status, self.close = self._it.poll, self._it.status, self._it.close

    rt = LiveRuntime(Causal, PREVIEW)
    frames = [rt.step(k) for k in range(300)]
    rt.close()
    _, causal = simulate(PREVIEW.replace(mpc_preview_s=0.0), samples, t_end_s=samples[0].t_s + 2.99)
    assert frames == causal


def test_cue_defaults_to_a_second_of_preview_says_so_beside_the_csv_and_zero_is_the_causal_run(tmp_path):
    import json

    from app.cli import main

    samples = onset_suite()["surge-pulse-0.3s"]
    src = tmp_path / "in.csv"
    src.write_text("t,p,q,r,fx,fy,fz\n" + "".join(
        ",".join(repr(v) for v in (s.t_s, *s.omega_body_radps, *s.specific_force_body_mps2)) + "\n" for s in samples))
    assert main(["cue", str(src), "-o", str(tmp_path / "a.csv"), "--algorithm", "mpc", "-q"]) == 0
    assert main(["cue", str(src), "-o", str(tmp_path / "b.csv"), "--algorithm", "mpc", "--preview", "0", "-q"]) == 0
    a = json.loads((tmp_path / "a.csv.run.json").read_text())
    b = json.loads((tmp_path / "b.csv.run.json").read_text())
    assert (a["preview_s"], a["causal"], b["preview_s"], b["causal"]) == (1.0, False, 0.0, True)
    assert (tmp_path / "a.csv").read_text() != (tmp_path / "b.csv").read_text()
    assert (tmp_path / "a.csv").read_text().splitlines()[0] == (tmp_path / "b.csv").read_text().splitlines()[0]  # the CSV stays plain


def test_a_config_sets_the_preview_unless_the_flag_does(tmp_path):
    import argparse

    from app.commands.common import add_cueing_arguments, params_from_args

    cfg = tmp_path / "p.toml"
    cfg.write_text('algorithm = "mpc"\nmpc_preview_s = 0.5\n')
    parser = argparse.ArgumentParser()
    add_cueing_arguments(parser)
    assert params_from_args(parser.parse_args([])).mpc_preview_s == 1.0
    assert params_from_args(parser.parse_args(["--config", str(cfg)])).mpc_preview_s == 0.5
    assert params_from_args(parser.parse_args(["--config", str(cfg), "--preview", "0"])).mpc_preview_s == 0.0


def test_preview_on_a_live_link_is_refused_with_one_line(capsys):
    from app.cli import main

    assert main(["connect", "--preview", "1", "--no-view"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "knows no future" in err


def test_the_preview_the_mpc_is_handed_is_the_reference_the_chain_then_presents(monkeypatch):
    # a preview mapped on the wrong clock (source time against loop time) hands the MPC a step
    # a period early or late: on a surge step that is an error of a whole m/s^2 at the edge
    from cueing import mpc

    samples = onset_suite()["surge-step"]
    handed = []
    real = mpc.mpc_step

    def spy(*a, **kw):
        handed.append(kw.get("preview"))
        return real(*a, **kw)

    monkeypatch.setattr(mpc, "mpc_step", spy)
    _, frames = simulate(MPC.replace(mpc_preview_s=1.0), samples)
    fx = np.array([f.ref_specific_force_mps2[0] for f in frames])
    q = np.array([f.ref_omega_radps[1] for f in frames])
    worst, lengths = 0.0, []
    for k, pv in enumerate(handed):
        if pv is None:
            continue
        n = min(len(pv[0]), len(fx) - k)
        lengths.append(len(pv[0]))
        worst = max(worst, float(np.max(np.abs(pv[0][:n] - fx[k : k + n]))), 0.17 * float(np.max(np.abs(pv[3][:n] - q[k : k + n]))))
    assert worst < 0.05  # m/s^2 (the resampler's clock-drift allowance, not a period's shift)
    assert max(lengths) == 101  # this tick and the next second


def test_with_the_default_preview_the_mpc_scores_near_half_the_classical_error_on_the_onset_suite():
    # the geometric mean over the scored axes and manoeuvres (docs/mpc.md: 0.47x on the 11-manoeuvre
    # suite, 0.53x on these 7 onsets alone); equal force and rate weights on the preview ticks score worse
    from cueing.evaluation.optimum import SCORED_AXES, _errors_of_frames, _pair_excited

    # the cueing's own figure, the drive limits off (exact inverse), as in the test above: with them
    # on, the azimuth gate holds the cab level while the azimuth swings from level, which costs the
    # previewing MPC its anticipation on these onsets from level (measured 0.66x classical)
    exact = dict(motor_speed_limit_radps=0.0, motor_accel_limit_radps2=0.0)
    seen = DEFAULT_PARAMS.replace(algorithm="mpc", mpc_preview_s=1.0, **exact)
    equal = seen.replace(mpc_preview_weight_rate=1.0)
    cl, pv, eq = [], [], []
    for samples in onset_suite().values():
        frames_cl = simulate(CLASSICAL.replace(**exact), samples)[1]
        ref_f = np.array([f.ref_specific_force_mps2 for f in frames_cl])
        ref_w = np.array([f.ref_omega_radps for f in frames_cl])
        axes = [a for a in SCORED_AXES if _pair_excited(a, ref_f, ref_w)]
        for vals, p in ((cl, None), (pv, seen), (eq, equal)):
            frames = frames_cl if p is None else simulate(p, samples)[1]
            if p is not None:
                assert_within_bounds(p, frames)
            e = _errors_of_frames(frames)
            vals += [e[a] for a in axes]
    assert geometric_mean(pv) <= 0.55 * geometric_mean(cl)
    assert geometric_mean(pv) <= 0.85 * geometric_mean(eq)
