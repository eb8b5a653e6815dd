"""The latency budget (cueing/latency.py): a live link's samples held S before the chain takes
them, the held ones its preview; offline (cueing/evaluation/latency.py) the same stage, so the
cab is exactly S late."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cueing import latency
from cueing.evaluation.latency import budget_frames, budget_ticks, delayed_cue_errors, delayed_errors, undelayed_errors
from cueing.evaluation.scenarios import onset_suite
from cueing.params import DEFAULT_PARAMS
from cueing.types import MotionSample

G = (0.0, 0.0, -9.80665)
W = (0.0, 0.0, 0.0)


def sample(t):
    return MotionSample(t, G, W)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(0, 3), min_size=1, max_size=60), st.sampled_from([0.0, 0.025, 0.05, 0.1]))
def test_each_sample_is_released_once_in_order_a_budget_after_its_arrival(per_tick, budget_s):
    state, t_next = latency.HoldState(), 0.0
    released, arrival = [], {}
    for k, n in enumerate(per_tick + [0] * 20):
        t = k * 0.01
        arrived = [sample(t_next + i * 1e-3) for i in range(n)]
        t_next += n * 1e-3
        for s in arrived:
            arrival[s.t_s] = t
        state, (out, preview) = latency.step(budget_s, state, t, arrived)
        for s in out:
            assert t - arrival[s.t_s] >= budget_s - 1e-9 and t - arrival[s.t_s] < budget_s + 0.01 - 1e-9
        assert all(t - arrival[s.t_s] < budget_s - 1e-9 for s in preview)
        released += out
    assert [s.t_s for s in released] == sorted(arrival)


def test_a_zero_budget_releases_every_sample_on_arrival():
    state, (out, preview) = latency.step(0.0, latency.HoldState(), 1.0, [sample(0.99), sample(1.0)])
    assert len(out) == 2 and preview == () and state == latency.HoldState()


def test_the_offline_budget_run_is_the_causal_run_exactly_the_budget_late():
    p = DEFAULT_PARAMS.replace(algorithm="classical")
    s = onset_suite()["surge-pulse-0.3s"]
    a, b = budget_frames(p, s, 0.0), budget_frames(p, s, 0.05)
    d = budget_ticks(p, 0.05)
    assert d == 5 and len(b) == len(a) + d
    ref = lambda fr: np.array([f.ref_specific_force_mps2 for f in fr])  # noqa: E731
    cab = lambda fr: np.array([f.cab_specific_force_mps2 for f in fr])  # noqa: E731
    assert np.allclose(ref(b)[d:], ref(a), atol=1e-12) and np.allclose(cab(b)[d:], cab(a), atol=1e-12)  # classical ignores the preview
    assert abs(undelayed_errors(p, b, 0.05)["fx"] - undelayed_errors(p, a, 0.0)["fx"]) < 1e-9
    # scored late: the causal run's cab shifted by the budget against its own reference
    w = lambda fr, attr: np.array([getattr(f, attr) for f in fr])  # noqa: E731
    shifted = delayed_cue_errors(ref(a), w(a, "ref_omega_radps"), cab(a), w(a, "cab_omega_radps"), d)
    late = delayed_errors(p, b, 0.05)
    assert all(abs(late[k] - shifted[k]) < 1e-9 for k in ("fx", "fy", "p", "q")) and late["fx"] != undelayed_errors(p, b, 0.05)["fx"]


class _Link:
    """A receiver (the MAVLink source's face): the k-th drain hands the samples of tick k."""

    def __init__(self, samples, dt_s):
        self.samples, self.dt_s, self.k, self.i = samples, dt_s, 0, 0

    def drain(self):
        t = self.k * self.dt_s
        self.k += 1
        j = self.i
        while j < len(self.samples) and self.samples[j].t_s <= t + 1e-9:
            j += 1
        out, self.i = self.samples[self.i:j], j
        return out

    def close(self):
        pass


def test_a_live_link_with_a_budget_cues_as_the_offline_budget_run_and_says_the_cab_is_that_late():
    from app.runtime import LiveRuntime
    from app.sources import DrainedSource

    p = DEFAULT_PARAMS.replace(algorithm="mpc", mpc_preview_s=0.05)
    s = onset_suite()["surge-pulse-0.3s"][:90]
    offline = budget_frames(p, s, 0.05)
    rt = LiveRuntime(lambda: DrainedSource(_Link(s, p.dt_s)), p, latency_budget_s=0.05)
    try:
        live = [rt.step(n) for n in range(len(offline))]
        assert rt.status().latency_s == 0.05
    finally:
        rt.close()
    assert all(f.playout_delay_s == 0.05 for f in live)
    assert [f.cab_rad for f in live] == [f.cab_rad for f in offline]
    assert [f.ref_specific_force_mps2 for f in live] == [f.ref_specific_force_mps2 for f in offline]


def test_a_source_that_knows_its_future_is_never_held():
    from app.runtime import LiveRuntime

    p = DEFAULT_PARAMS.replace(algorithm="mpc", mpc_preview_s=0.5)
    s = onset_suite()["surge-pulse-0.3s"][:30]
    rt = LiveRuntime(lambda: iter(s), p, latency_budget_s=0.05)  # a replay: IteratorSource.ahead
    try:
        frames = [rt.step(n) for n in range(40)]
        assert rt.latency_s == 0.0
    finally:
        rt.close()
    assert all(f.playout_delay_s == 0.0 for f in frames) and not frames[0].stale


def test_a_budget_outside_its_range_is_refused():
    from app.live_options import latency_budget

    assert latency_budget(None, None) >= 0.0 and latency_budget(None, 0.05) == 0.05 and latency_budget(0.02, 0.05) == 0.02
    for bad in (-0.01, 1.5, float("nan"), "0.1", True):
        with pytest.raises(ValueError, match="latency"):
            latency_budget(bad, None)


def test_connect_refuses_a_budget_out_of_range_with_one_line_before_listening(capsys):
    from app.cli import main

    assert main(["connect", "udpin:127.0.0.1:0", "--latency-budget", "2", "--no-view", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--latency-budget must be" in err


def test_connect_with_the_configs_budget_records_the_cab_that_late(tmp_path, capsys):
    import csv

    from app.cli import main
    from mavlink_peers import AutopilotPeer, free_port

    cfg = tmp_path / "live.toml"
    cfg.write_text('algorithm = "mpc"\nlatency_budget_s = 0.05\n')
    out = tmp_path / "cues.csv"
    port = free_port()
    with AutopilotPeer(port, kind="px4", transport="udpin"):
        rc = main(["connect", f"udpout:127.0.0.1:{port}", "--config", str(cfg), "--no-view", "--duration", "1.5", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "latency budget 50 ms" in err
    with out.open() as fh:
        delays = {float(r["playout_delay"]) for r in csv.DictReader(fh)}
    assert min(delays) >= 0.05 - 1e-9


def test_the_tune_scores_a_budget_as_the_benchmark_does_and_its_toml_carries_the_budget(tmp_path):
    from app.commands.common import config_latency_budget, load_config
    from app.commands.tune_run import params_toml
    from cueing.evaluation import tuning
    from cueing.evaluation.latency import budget_errors

    p = DEFAULT_PARAMS.replace(algorithm="mpc")
    s = onset_suite()["surge-pulse-0.3s"]
    e, held = tuning.flight_errors(p, s, 0.05)
    assert held and list(e) == [budget_errors(p, s, 0.05)[a] for a in tuning.AXES]
    batch = tuning.evaluate_flights([p], [tuning.Flight("pulse", "onset", tuple(s))], 0.05)
    assert batch.shape == (1, 1, 5) and list(batch[0, 0]) == list(e)
    assert tuning.flight_limit(p, s, 0.05).errors[0] > tuning.flight_limit(p, s).errors[0]  # the optimum, late, is worse
    path = tmp_path / "tuned.toml"
    path.write_text(params_toml(p.replace(mpc_weight_angle=0.5), ["mpc_weight_angle"], ["a comment"], 0.05))
    assert config_latency_budget(path) == 0.05 and load_config(path, DEFAULT_PARAMS).mpc_weight_angle == 0.5


def test_a_tune_for_a_budget_does_not_resume_from_the_points_of_one_without(tmp_path):
    from app.commands.tune_run import EvalsFile
    from app.errors import UsageError

    path = tmp_path / "t.toml.evals.jsonl"
    EvalsFile(path, {"algorithm": "mpc"}, restart=False)
    EvalsFile(path, {"algorithm": "mpc"}, restart=False)  # the same tune resumes
    with pytest.raises(UsageError, match="latency_budget_s differs"):
        EvalsFile(path, {"algorithm": "mpc", "latency_budget_s": 0.05}, restart=False)
    EvalsFile(path, {"algorithm": "mpc", "latency_budget_s": 0.05}, restart=True)
    with pytest.raises(UsageError, match="latency_budget_s differs"):
        EvalsFile(path, {"algorithm": "mpc"}, restart=False)
