"""``polarstar replay``: errors, outputs, and --speed pacing that changes nothing but the pace."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from test_replay_logs import ULOG, write_dataflash_bin


def test_a_missing_empty_or_unknown_log_is_a_one_line_error_with_status_2(tmp_path, capsys):
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.xyz"
    junk.write_bytes(b"\x00\x01\x02 not a log")
    for path, why in ((tmp_path / "missing.tlog", "no such file"), (empty, "empty file"), (junk, "unknown log format")):
        assert main(["replay", str(path), "--no-view"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and why in err and "Traceback" not in err


def test_a_negative_speed_is_a_usage_error(tmp_path, capsys):
    p = tmp_path / "f.bin"
    write_dataflash_bin(p, old_format=False, n=10)
    assert main(["replay", str(p), "--no-view", "--speed", "-1"]) == 2
    assert "--speed" in capsys.readouterr().err


def test_replaying_a_log_headless_writes_one_row_per_tick_and_reports_the_logged_rates(tmp_path, capsys):
    from app.cuecsv import read_output_csv

    p, out = tmp_path / "f.bin", tmp_path / "out.csv"
    write_dataflash_bin(p, old_format=False, n=101, dt_s=0.02, fx=2.0)  # 2 s at 50 Hz, sustained surge
    assert main(["replay", str(p), "--no-view", "-o", str(out)]) == 0
    printed = capsys.readouterr().err  # diagnostics, on stderr
    assert "dataflash-bin, 101 samples" in printed and "IMU" in printed and "50.0 Hz" in printed
    c = read_output_csv(out)
    assert len(c["t"]) == 201  # 2.00 s of 10 ms ticks, both ends included
    assert c["pitch"][-1] > 0  # a sustained forward push tilts the cab nose-up
    assert not c["stale"][5:].any()


def test_the_px4_ulog_replays_headless_from_the_cli(tmp_path, capsys):
    out = tmp_path / "ulog.csv"
    assert main(["replay", str(ULOG), "--no-view", "-o", str(out), "--algorithm", "classical"]) == 0
    printed = capsys.readouterr().err
    assert "vehicle_angular_velocity" in printed and "50.0 Hz" in printed
    assert out.stat().st_size > 100_000


def _args(log: Path, out: Path, speed: float) -> argparse.Namespace:
    return argparse.Namespace(
        log=str(log), output=str(out), speed=speed, no_view=True, ulog_imu="auto", algorithm=None, config=None,
        host="127.0.0.1", port=8080, motor_udp=None, rt_priority=None,
    )


@pytest.mark.parametrize("algorithm", ["roma", "classical", "mpc"])
def test_a_paced_replay_at_speed_1_gives_the_same_frames_as_as_fast_as_possible(tmp_path, capsys, algorithm):
    from app.commands import replay
    from app.cuecsv import read_output_csv
    from app.loop import FakeClock

    p = tmp_path / "f.bin"
    write_dataflash_bin(p, old_format=True, n=60, dt_s=0.033, fx=1.0)
    fast, paced = tmp_path / "fast.csv", tmp_path / "paced.csv"
    args_fast, args_paced = _args(p, fast, 0.0), _args(p, paced, 1.0)
    args_fast.algorithm = args_paced.algorithm = algorithm
    assert replay.run(args_fast) == 0
    clock = FakeClock()
    assert replay.run(args_paced, clock=clock) == 0
    assert clock.t_ns >= 1.9e9  # the fake clock was paced through the log's ~2 s
    if algorithm != "mpc":
        assert fast.read_text() == paced.read_text()  # bit for bit
        return
    # the MPC's live ticks sum in another order (cueing/mpc_arrays.py): the same within 1e-12
    a, b = read_output_csv(fast), read_output_csv(paced)
    assert list(a) == list(b) and len(a["t"]) == len(b["t"])
    for name in a:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        if x.dtype.kind == "f":
            assert np.max(np.abs(x - y)) <= 1e-12, name
        else:
            assert np.array_equal(x, y), name


def test_speed_2_plays_the_log_in_half_the_ticks(tmp_path):
    from app.commands import replay
    from app.cuecsv import read_output_csv
    from app.loop import FakeClock

    p = tmp_path / "f.bin"
    write_dataflash_bin(p, old_format=False, n=101, dt_s=0.02)
    one, two = tmp_path / "one.csv", tmp_path / "two.csv"
    replay.run(_args(p, one, 1.0), clock=FakeClock())
    replay.run(_args(p, two, 2.0), clock=FakeClock())
    n1, n2 = len(read_output_csv(one)["t"]), len(read_output_csv(two)["t"])
    assert n2 == pytest.approx(n1 / 2, abs=2)


def test_start_and_duration_play_only_that_part_of_the_log(tmp_path, capsys):
    from app.cuecsv import read_output_csv

    p, out = tmp_path / "ramp.csv", tmp_path / "out.csv"
    rows = ["t,p,q,r,fx,fy,fz"] + [f"{10 + k / 50:.2f},0,0,0,{k / 50:.2f},0,-9.80665" for k in range(201)]  # fx = seconds in, 4 s
    p.write_text("\n".join(rows) + "\n")
    assert main(["replay", str(p), "--no-view", "--start", "1", "--duration", "2", "-o", str(out), "-q"]) == 0
    c = read_output_csv(out)
    assert len(c["t"]) == 201  # 2.00 s of 10 ms ticks
    fx = c["ref_fx"]
    assert fx[0] == pytest.approx(1.0, abs=1e-9) and 2.95 <= max(fx) <= 3.0 + 1e-9  # seconds 1 to 3 of the log, nothing else


def test_a_window_outside_the_log_or_a_negative_one_is_a_usage_error(tmp_path, capsys):
    p = tmp_path / "f.bin"
    write_dataflash_bin(p, old_format=False, n=101, dt_s=0.02)  # 2 s
    for extra, words in ((["--start", "5"], "holds 0 sample"), (["--start", "-1"], "--start"), (["--duration", "0"], "--duration")):
        assert main(["replay", str(p), "--no-view", *extra]) == 2
        last = capsys.readouterr().err.splitlines()[-1]
        assert last.startswith("polarstar replay: ") and words in last, last


def test_replay_plays_the_shipped_sample_and_a_cue_output(tmp_path, capsys):
    out = tmp_path / "out.csv"
    assert main(["replay", "sample:steady-turn", "--no-view", "--duration", "3", "-o", str(out), "-q"]) == 0
    assert main(["replay", str(out), "--no-view", "-q"]) == 0  # what a replay wrote replays too
