"""Loop overruns (a loaded CPU, simulated on a fake clock) never break a bound; the AWF holds
the software bound; the loop keeps its grid and counts what it skipped."""

import math
import random

import numpy as np

from app.loop import FakeClock, run_loop
from bounds import assert_motors_within_limits
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import Pipeline
from cueing.types import MotionSample
from kinematics import G_MPS2

PERIOD_NS = 10_000_000


def aggressive(t):
    """Specific force and rates that drive the cab into its bounds (a sustained push and rolls)."""
    return MotionSample(t, (6.0 * math.sin(0.3 * t), 5.0 * (1 if math.sin(0.2 * t) > 0 else -1), -G_MPS2), (1.5 * math.sin(0.9 * t), 0.8 * math.sin(0.7 * t), 0.6))


def run_with_load(params, seconds, seed):
    clock = FakeClock()
    rnd = random.Random(seed)
    pipe = Pipeline(params)
    frames, deadlines = [], []
    src_dt = 1 / 30
    next_src = [0.0]

    def tick(k, deadline_ns):
        t = deadline_ns / 1e9
        batch = []
        while next_src[0] <= t:
            batch.append(aggressive(next_src[0]))
            next_src[0] += src_dt
        frames.append(pipe.step(t, batch))
        deadlines.append(deadline_ns)
        # the CPU is loaded: most ticks are quick, some take 1-4 periods
        clock.advance_ns(rnd.choice([200_000] * 8 + [15_000_000, 27_000_000, 41_000_000]))

    stats = run_loop(clock, PERIOD_NS, tick, should_stop=lambda k: clock.now_ns() >= seconds * 1_000_000_000)
    return stats, frames, np.array(deadlines)


def test_overruns_skip_periods_on_the_grid_and_never_break_a_bound():
    params = DEFAULT_PARAMS
    stats, frames, deadlines = run_with_load(params, 60, seed=1)
    assert stats.missed_ticks > 100 and stats.overruns > 50
    assert np.all(deadlines % PERIOD_NS == 0)  # still on the grid
    # every period up to the last deadline was either run or counted as missed (the last tick's
    # own overrun may count up to 4 more, after it)
    slots = deadlines[-1] // PERIOD_NS + 1
    assert slots <= stats.ticks + stats.missed_ticks <= slots + 4
    B = np.array(params.angle_bounds_rad)
    V = np.array(params.rate_bounds_radps)
    A = np.array(params.accel_bounds_radps2)
    ang = np.array([f.cab_cmd_rad for f in frames])  # the commanded pose: the limiter's promise
    t = deadlines / 1e9
    assert np.all(np.abs(ang) <= B + 1e-12)
    # what the drive sees: the command changes once per executed tick, so over the real time
    # between two commands the rate is at most the bound (it only gets slower when ticks are missed)
    real_rate = np.abs(np.diff(ang, axis=0)) / np.diff(t)[:, None]
    assert np.all(real_rate <= V + 1e-9)
    assert np.all(np.abs(np.array([f.cab_cmd_accel_radps2 for f in frames])) <= A * (1 + 1e-9))
    assert_motors_within_limits(params, frames)  # and the motors within theirs
    assert max(np.max(np.abs(ang[:, 1])) / B[1], np.max(np.abs(ang[:, 2])) / B[2]) > 0.9  # the bounds were reached


def test_beyond_the_software_bound_the_awf_allows_no_further_outward_motion():
    params = DEFAULT_PARAMS
    _, frames, _ = run_with_load(params, 60, seed=2)
    soft = params.software_bound_fraction * np.array(params.angle_bounds_rad)
    ang = np.array([f.cab_cmd_rad for f in frames])  # the commanded pose (the AWF acts on it)
    rates = np.array([f.cab_cmd_rate_radps for f in frames])
    outward_beyond = 0
    for k in range(1, len(frames)):
        for ax in (1, 2):
            prev = ang[k - 1, ax]
            if abs(prev) > soft[ax]:
                moving_out = np.sign(ang[k, ax] - prev) == np.sign(prev) and abs(ang[k, ax]) > abs(prev) + 1e-12
                if moving_out:
                    # only allowed while braking a motion that was already outward (acceleration-limited)
                    assert abs(rates[k, ax]) < abs(rates[k - 1, ax]) + 1e-12
                    outward_beyond += 1
    assert np.all(np.abs(ang) <= np.array(params.angle_bounds_rad) + 1e-12)
