"""The loop's real-time priority: asked for by default on the real clock, never needed, never fatal.

The request itself (``os.sched_setscheduler``) is replaced by a recorder or a refusal in most of
these tests, so they need no privilege; the last one looks at the real threads and is skipped where
the OS refuses SCHED_FIFO.
"""

from __future__ import annotations

import argparse
import io
import logging
import math
import os
import sys
import threading

import pytest

from app.loop import FakeClock, MonotonicClock
from app.bus import StartRecording
from app.cuecsv import read_output_csv
from app.priority import HELPER_RT_PRIORITY
from app.run import AUTO_RT_PRIORITY, RunConfig, add_live_arguments, live_config, loop_rt_priority, run_live
from app.runtime import LiveRuntime
from app.sources import IteratorSource
from cueing.params import DEFAULT_PARAMS
from cueing.types import MotionSample

RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0)


def _feed(n: int = 300):
    return [MotionSample(k / 30, (1.0, 0.5 * math.sin(k / 10), -9.80665), (0.1, 0.0, 0.05)) for k in range(n)]


def _run(**kw):
    """A 50 ms run on the real clock, no dashboard, no output."""
    return run_live(lambda: IteratorSource(_feed(), name="synthetic"), DEFAULT_PARAMS, RunConfig(view=False, duration_s=0.05, **kw), out=io.StringIO())


@pytest.fixture
def requests(monkeypatch):
    """Every ``sched_setscheduler`` call (thread, policy, priority), none of them applied."""
    seen: list[tuple[int, int, int]] = []

    def record(pid, policy, param):
        seen.append((threading.get_ident(), policy, param.sched_priority))

    monkeypatch.setattr(os, "sched_setscheduler", record)
    return seen


def test_the_loop_thread_asks_for_sched_fifo_by_default_on_the_real_clock(requests):
    stats = _run()
    assert stats.frames > 0 and stats.rt_priority == AUTO_RT_PRIORITY
    first = requests[0]
    # the calling thread is the loop's; the threads and processes it starts do not inherit it
    assert first == (threading.get_ident(), os.SCHED_FIFO | RESET_ON_FORK, AUTO_RT_PRIORITY)
    assert len(requests) == 2 and requests[1][1] & ~RESET_ON_FORK != os.SCHED_FIFO  # put back at the end


def test_a_refused_priority_is_one_log_line_and_the_run_goes_on_at_normal_priority(monkeypatch, caplog):
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with caplog.at_level(logging.INFO, logger="app"):
        stats = _run()
    assert stats.frames >= 4 and stats.rt_priority is None  # 50 ms of 10 ms ticks, all run
    said = [r for r in caplog.records if "priority" in r.getMessage()]
    assert len(said) == 1 and said[0].levelno == logging.WARNING
    assert "refused" in said[0].getMessage() and "normal priority" in said[0].getMessage() and "--rt-priority 0" in said[0].getMessage()


def test_rt_priority_0_asks_for_nothing_and_n_asks_for_n(requests):
    stats = _run(rt_priority=0)
    assert requests == [] and stats.rt_priority is None
    stats = _run(rt_priority=20)
    assert requests[0][1:] == (os.SCHED_FIFO | RESET_ON_FORK, 20) and stats.rt_priority == 20


def _writer_requests(requests, main_ident: int) -> list[tuple[int, int]]:
    """The (policy, priority) asked for by threads other than ``main_ident``'s (the CSV writer's)."""
    return [(policy, prio) for ident, policy, prio in requests if ident != main_ident]


def test_a_recording_of_a_real_time_run_writes_from_a_sched_fifo_thread_below_the_loop(requests, tmp_path):
    # a normal-priority thread holding the GIL, preempted by another program, holds up the loop
    stats = _run(record_csv=tmp_path / "rec.csv")
    assert stats.csv_rows == stats.frames > 0 and stats.rt_priority == AUTO_RT_PRIORITY
    assert _writer_requests(requests, threading.get_ident()) == [(os.SCHED_FIFO | RESET_ON_FORK, HELPER_RT_PRIORITY)]
    assert 0 < HELPER_RT_PRIORITY < AUTO_RT_PRIORITY - 1  # below the loop and the bridge


def test_a_recording_of_a_normal_priority_run_asks_for_nothing(requests, tmp_path):
    stats = _run(record_csv=tmp_path / "rec.csv", rt_priority=0)
    assert stats.csv_rows == stats.frames > 0 and requests == []


def test_a_recording_started_from_the_dashboard_asks_for_the_helper_priority_too(requests, tmp_path):
    rt = LiveRuntime(lambda: IteratorSource(_feed()), DEFAULT_PARAMS, record_dir=tmp_path, helper_rt_priority=HELPER_RT_PRIORITY)
    rt.step(0)
    rt.post(StartRecording("part.csv"))
    for n in range(1, 5):
        rt.step(n)
    rt.close()
    assert rt.status().csv_rows == 4
    assert _writer_requests(requests, threading.get_ident()) == [(os.SCHED_FIFO | RESET_ON_FORK, HELPER_RT_PRIORITY)]


def test_a_refused_helper_priority_leaves_the_recording_whole(monkeypatch, tmp_path):
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    rt = LiveRuntime(lambda: IteratorSource(_feed()), DEFAULT_PARAMS, record_csv=tmp_path / "rec.csv", helper_rt_priority=HELPER_RT_PRIORITY)
    for n in range(20):
        rt.step(n)
    rt.close()
    status = rt.status()
    assert status.csv_rows == 20 and len(read_output_csv(tmp_path / "rec.csv")["t"]) == 20


def test_a_live_run_lets_the_loop_wait_at_most_a_tenth_of_a_millisecond_for_the_gil():
    # a thread holding the GIL when the loop wakes is told to let it go after the switch interval
    before = sys.getswitchinterval()
    during: list[float] = []
    run_live(lambda: IteratorSource(_feed(), name="synthetic"), DEFAULT_PARAMS, RunConfig(view=False, duration_s=0.05, rt_priority=0),
             on_frame=lambda _f: during.append(sys.getswitchinterval()), out=io.StringIO())
    assert during and during == pytest.approx([1e-4] * len(during)) and before > 1e-4
    assert sys.getswitchinterval() == before  # put back when the run ends
    during.clear()
    run_live(lambda: IteratorSource(_feed(), name="synthetic"), DEFAULT_PARAMS, RunConfig(view=False, duration_s=0.05, rt_priority=0, switch_interval_s=None),
             on_frame=lambda _f: during.append(sys.getswitchinterval()), out=io.StringIO())
    assert set(during) == {before}  # None: left as it is


def test_a_fake_clock_run_asks_for_nothing(requests):
    stats = run_live(lambda: IteratorSource(_feed(), name="synthetic"), DEFAULT_PARAMS, RunConfig(view=False, duration_s=1.0), clock=FakeClock())
    assert stats.frames == 100 and requests == [] and stats.rt_priority is None
    assert loop_rt_priority("auto", FakeClock()) is None and loop_rt_priority("auto", MonotonicClock()) == AUTO_RT_PRIORITY


def test_the_command_line_defaults_to_auto_and_takes_0_to_99_only(capsys):
    p = argparse.ArgumentParser()
    add_live_arguments(p)
    assert live_config(p.parse_args([])).rt_priority == "auto"
    assert live_config(p.parse_args(["--rt-priority", "0"])).rt_priority == 0
    assert live_config(p.parse_args(["--rt-priority", "70"])).rt_priority == 70
    for bad in ("100", "-1", "fast", "5.5"):
        with pytest.raises(SystemExit) as ended:  # refused by the parser, whatever the mode: exit 2
            p.parse_args(["--rt-priority", bad])
        assert ended.value.code == 2 and "--rt-priority must be auto, 0 (normal priority) or 1..99" in capsys.readouterr().err
        with pytest.raises(ValueError, match="--rt-priority must be auto, 0"):
            live_config(argparse.Namespace(**{**vars(p.parse_args([])), "rt_priority": bad}))
    with pytest.raises(ValueError, match="rt_priority"):
        loop_rt_priority(150)


def _fifo_allowed() -> bool:
    ok = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            ok.append(True)
        except OSError:
            pass

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return bool(ok)


def _policies(pid: int) -> dict[int, tuple[int, int]]:
    """Thread id -> (scheduling policy, real-time priority) of every thread of a process (/proc)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue  # ended meanwhile
        out[int(tid)] = (int(fields[38]), int(fields[37]))
    return out


def _dashboard_pids() -> list[int]:
    me, found = os.getpid(), []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    cmd = f.read()
            except (OSError, ValueError):
                continue
            if ppid == me and b"\x00-m\x00app.dashboard\x00" in cmd:
                found.append(int(entry))
    return found


@pytest.mark.skipif(not _fifo_allowed(), reason="the OS refuses SCHED_FIFO here (no root, CAP_SYS_NICE or RLIMIT_RTPRIO)")
def test_only_the_loop_thread_the_dashboard_bridge_and_the_csv_writer_run_sched_fifo(tmp_path):
    stop, running = threading.Event(), threading.Event()
    result: dict = {}
    frames = [0]

    def on_frame(_frame) -> None:
        frames[0] += 1
        if frames[0] == 30:
            running.set()

    def run() -> None:
        result["loop_tid"] = threading.get_native_id()
        try:
            result["stats"] = run_live(lambda: IteratorSource(_feed(100_000), name="synthetic"), DEFAULT_PARAMS, RunConfig(view=True, port=0, duration_s=120.0, record_csv=tmp_path / "rec.csv"), stop_event=stop, on_frame=on_frame, out=io.StringIO())
        except BaseException as exc:  # reported below
            result["error"] = exc
            running.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        assert running.wait(60), "the run did not start"
        assert "error" not in result, result.get("error")
        mine = _policies(os.getpid())
        dashboards = _dashboard_pids()
        theirs = {pid: _policies(pid) for pid in dashboards}
    finally:
        stop.set()
        thread.join(timeout=60)
    assert "error" not in result, result.get("error")
    assert result["stats"].rt_priority == AUTO_RT_PRIORITY
    fifo = {tid: prio for tid, (policy, prio) in mine.items() if policy == os.SCHED_FIFO}
    loop = result["loop_tid"]
    assert fifo.pop(loop) == AUTO_RT_PRIORITY
    assert sorted(fifo.values()) == [HELPER_RT_PRIORITY, AUTO_RT_PRIORITY - 1], mine  # the writer, the bridge; nothing else
    assert len(dashboards) == 1 and len(theirs[dashboards[0]]) > 1  # viser's threads, the refresh...
    assert all(policy == os.SCHED_OTHER for policy, _ in theirs[dashboards[0]].values()), theirs
