"""Parameters (validation, TOML) and the cue CSV / ``polarstar cue`` command, bad input included."""

import contextlib
import math
import subprocess
import sys

import pytest

from app.cli import main
from aircraft.cue_csv import read_cue_csv
from app.cuecsv import read_output_csv
from cueing.columns import OUTPUT_COLUMNS
from cueing.params import DEFAULT_PARAMS, CueingParams, ParamsError, load_params


def test_defaults_are_the_design_defaults():
    p = DEFAULT_PARAMS
    assert p.dt_s == 0.01 and p.head_offset_m == 0.55
    assert p.pitch_bound_rad == pytest.approx(math.radians(30)) and p.yaw_bound_rad == pytest.approx(math.radians(120))
    assert p.tilt_rate_limit_radps == pytest.approx(math.radians(3))
    assert p.yaw_indifference_radps == pytest.approx(math.radians(2.6))


def test_out_of_range_values_name_the_field():
    with pytest.raises(ParamsError, match="pitch_bound_rad"):
        CueingParams(pitch_bound_rad=3.0)
    with pytest.raises(ParamsError, match="algorithm"):
        CueingParams(algorithm="magic")
    with pytest.raises(ParamsError, match="head_offset_m"):
        DEFAULT_PARAMS.replace(head_offset_m=float("nan"))
    with pytest.raises(ParamsError, match="bogus"):
        DEFAULT_PARAMS.replace(bogus=1)


def test_toml_accepts_si_names_and_degree_aliases(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('algorithm = "classical"\npitch_bound_deg = 20\nhead_offset_m = 0.6\n')
    p = load_params(f)
    assert p.algorithm == "classical" and p.pitch_bound_rad == pytest.approx(math.radians(20)) and p.head_offset_m == 0.6


@pytest.mark.parametrize(
    "text, key",
    [("nonsense_key = 1\n", "nonsense_key"), ("roll_bound_deg = 90\n", "roll_bound_rad"), ("tilt_scale = 'x'\n", "tilt_scale"), ("[x]\na=1\n", "x")],
)
def test_toml_rejects_unknown_keys_and_bad_values_naming_the_key(tmp_path, text, key):
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(ParamsError, match=key):
        load_params(f)


def write(path, text):
    path.write_text(text)
    return path


def test_cue_command_writes_the_design_columns_on_the_10ms_grid(tmp_path):
    rows = ["t,p,q,r,fx,fy,fz"] + [f"{k / 30},0,0,0,{2.0 if k > 30 else 0.0},0,-9.80665" for k in range(300)]
    src = write(tmp_path / "in.csv", "\n".join(rows) + "\n")
    out = tmp_path / "out.csv"
    assert main(["cue", str(src), "-o", str(out), "--algorithm", "classical"]) == 0
    cols = read_output_csv(out)
    assert tuple(cols)[: len(OUTPUT_COLUMNS)] == OUTPUT_COLUMNS
    t = cols["t"]
    assert t[1] - t[0] == pytest.approx(0.01)
    assert cols["pitch"][-1] > 0  # sustained surge tilts nose up


def test_cue_output_floats_read_back_exactly(tmp_path):
    rows = ["t,p,q,r,fx,fy,fz"] + [f"{k / 30},{0.1 * math.sin(k / 9)},0,0,{math.sin(k / 7)},0,-9.80665" for k in range(90)]
    src = write(tmp_path / "in.csv", "\n".join(rows) + "\n")
    out = tmp_path / "out.csv"
    assert main(["cue", str(src), "-o", str(out), "--algorithm", "roma"]) == 0  # the parameters simulate() runs
    from cueing.pipeline import simulate

    _, frames = simulate(DEFAULT_PARAMS, read_cue_csv(src).samples)
    cols = read_output_csv(out)
    assert list(cols["roll"]) == [f.cab_rad[2] for f in frames]
    assert list(cols["cab_fx"]) == [f.cab_specific_force_mps2[0] for f in frames]


def test_every_output_column_reads_back_exactly_in_parallel_and_in_process_writers(tmp_path):
    from app.cuecsv import FrameCsvWriter, ParallelFrameCsvWriter, row_values
    from cueing.pipeline import simulate
    from cueing.types import MotionSample

    samples = [MotionSample(k / 30, (math.sin(k / 7), 0.3, -9.8), (0.1 * math.sin(k / 9), 0.02, 0.3 * (k > 40))) for k in range(5000)]
    _, frames = simulate(DEFAULT_PARAMS, samples)
    with FrameCsvWriter(tmp_path / "a.csv") as w:
        w.write_many(frames)
    with ParallelFrameCsvWriter(tmp_path / "b.csv") as w:
        for f in frames:
            w.write(f)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    cols = read_output_csv(tmp_path / "b.csv")
    assert list(cols) == list(OUTPUT_COLUMNS)
    for k in (0, 1234, len(frames) - 1):
        want = row_values(frames[k])
        got = tuple(cols[c][k] for c in OUTPUT_COLUMNS)
        for c, a, b in zip(OUTPUT_COLUMNS, want, got):
            assert (a == b) if isinstance(a, str) else (float(a) == float(b)), c


def test_each_output_column_holds_the_frame_field_the_column_table_names():
    from cueing.columns import FRAME_FIELDS, TEXT_COLUMNS, columns_from_frames, frame_values
    from cueing.types import CueFrame

    def vec(k):  # a different number in every slot: a swapped column cannot pass
        return (10.0 * k + 1, 10.0 * k + 2, 10.0 * k + 3)

    frames = [
        CueFrame(0.01 * n, vec(1), vec(2), vec(3 + n), vec(4), vec(5), vec(6), vec(7), vec(8), vec(9), (1, 2, 3), ("angle", "", "rate"), bool(n), 7 + n, 0.25 * n)
        for n in range(2)
    ]
    names = [c for _, cols in FRAME_FIELDS for c in cols]
    cols = columns_from_frames(frames, names)
    for n, f in enumerate(frames):
        values = dict(zip(OUTPUT_COLUMNS, frame_values(f)))
        for field, columns in FRAME_FIELDS:
            want = getattr(f, field)
            want = (int(want) if field == "stale" else want,) if len(columns) == 1 else want
            for c, w in zip(columns, want):
                assert values[c] == w, c
                assert (cols[c][n] == w) if c in TEXT_COLUMNS else (float(cols[c][n]) == float(w)), c


def test_a_bad_output_path_is_one_line(tmp_path):
    src = write(tmp_path / "in.csv", "t,p,q,r,fx,fy,fz\n0,0,0,0,0,0,-9.8\n1,0,0,0,0,0,-9.8\n")
    r = subprocess.run([sys.executable, "-m", "app", "cue", str(src), "-o", str(tmp_path / "no" / "such" / "dir.csv")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "cannot write" in r.stderr and "Traceback" not in r.stderr


def test_bad_rows_are_rejected_counted_and_the_run_goes_on(tmp_path):
    rows = ["t,p,q,r,fx,fy,fz", "0,0,0,0,0,0,-9.8", "0.1,nan,0,0,0,0,-9.8", "0.2,0,0,0,1e9,0,-9.8", "0.25,0,0,0,0,0,-9.8", "0.15,0,0,0,0,0,-9.8", "0.3,0,0,0,x,0,-9.8", "0.4,0,0,0,inf,0,-9.8", "0.5,0,0,0,0,0,-9.8"]
    src = write(tmp_path / "in.csv", "\n".join(rows) + "\n")
    data = read_cue_csv(src)
    assert len(data.samples) == 3 and data.rejected == 5
    assert data.reasons == {"NaN/Inf": 2, "absurd magnitude": 1, "time not advancing": 1, "not numbers": 1}


@pytest.mark.parametrize(
    "content, needle",
    [(None, "no such file"), ("", "empty"), ("t,p,q\n1,2,3\n", "missing column"), (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "not a CSV")],
)
def test_bad_files_exit_2_with_one_line_and_no_traceback(tmp_path, content, needle):
    src = tmp_path / "in.csv"
    if isinstance(content, bytes):
        src.write_bytes(content)
    elif content is not None:
        src.write_text(content)
    r = subprocess.run([sys.executable, "-m", "app", "cue", str(src), "-o", str(tmp_path / "o.csv")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert needle in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_bad_config_file_exits_2_naming_the_key(tmp_path):
    src = write(tmp_path / "in.csv", "t,p,q,r,fx,fy,fz\n0,0,0,0,0,0,-9.8\n1,0,0,0,0,0,-9.8\n")
    cfg = write(tmp_path / "c.toml", "pitch_bound_deg = 500\n")
    r = subprocess.run([sys.executable, "-m", "app", "cue", str(src), "-o", str(tmp_path / "o.csv"), "--config", str(cfg)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "pitch_bound_rad" in r.stderr and "Traceback" not in r.stderr


def test_importing_the_core_loads_no_io_framework():
    # numpy/scipy bring their own imports (scipy pulls in socket); ours must add none of these
    code = (
        "import sys, numpy, scipy.signal; pre = set(sys.modules); "
        "import cueing, cueing.pipeline, cueing.roma, cueing.params, kinematics; "
        "print([m for m in ('jsbsim', 'pymavlink', 'viser', 'socket', 'threading', 'asyncio') if m in sys.modules and m not in pre])"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_the_core_sources_never_read_a_clock():
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for pkg in ("cueing", "kinematics"):
        for f in (root / pkg).glob("*.py"):
            tree = ast.parse(f.read_text())
            for node in ast.walk(tree):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else ([node.module] if isinstance(node, ast.ImportFrom) else [])
                for n in names:
                    assert (n or "").split(".")[0] not in {"time", "datetime", "socket", "threading", "jsbsim", "pymavlink", "viser"}, f"{f.name} imports {n}"


@contextlib.contextmanager
def _ctrl_c_raises_with_another_thread_running():
    """SIGINT raises KeyboardInterrupt (Python's own handler) while a second thread runs (the
    signal may go to it); both put back after."""
    import signal
    import threading

    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        stop.set()
        other.join()


def test_a_ctrl_c_during_the_writers_fork_interrupts_after_it_instead_of_being_lost(tmp_path, monkeypatch):
    # a SIGINT that lands in the fork runs its handler in an at-fork handler (logging's), where
    # Python only prints the KeyboardInterrupt and goes on: the run would then never stop. The
    # writer starts with the handlers noting the signal, so the interrupt comes after the start,
    # in the caller's code; another thread running meanwhile (the signal may go to it) changes
    # nothing
    import multiprocessing.process
    import os
    import signal

    from app.cuecsv import ParallelFrameCsvWriter

    start = multiprocessing.process.BaseProcess.start
    calls = []

    def start_with_a_ctrl_c(self):
        os.kill(os.getpid(), signal.SIGINT)
        calls.append("signalled")
        start(self)
        calls.append("started")

    killed = []
    kill = multiprocessing.process.BaseProcess.kill
    monkeypatch.setattr(multiprocessing.process.BaseProcess, "start", start_with_a_ctrl_c)
    monkeypatch.setattr(multiprocessing.process.BaseProcess, "kill", lambda self: (killed.append(self), kill(self)))
    with _ctrl_c_raises_with_another_thread_running():
        with pytest.raises(KeyboardInterrupt):
            ParallelFrameCsvWriter(tmp_path / "o.csv")
        assert calls == ["signalled", "started"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    # the writer it had started is not left behind
    assert len(killed) == 1 and not killed[0].is_alive()


def test_a_ctrl_c_while_a_block_goes_to_the_writer_waits_until_the_whole_block_is_sent(tmp_path, monkeypatch):
    # a message cut in half would garble the writer's pipe: the interrupt comes after the send,
    # whole, even with another thread running (the signal may go to it)
    import os
    import signal

    from app.cuecsv import ParallelFrameCsvWriter, row_values
    from cueing.pipeline import simulate
    from cueing.types import MotionSample

    _, frames = simulate(DEFAULT_PARAMS, [MotionSample(k / 30, (0.1, 0.0, -9.8), (0.0, 0.0, 0.0)) for k in range(300)])
    w = ParallelFrameCsvWriter(tmp_path / "o.csv")
    send = w._conn.send
    sent = []

    def send_with_a_ctrl_c(obj):
        os.kill(os.getpid(), signal.SIGINT)
        send(obj)
        sent.append(obj)

    monkeypatch.setattr(w._conn, "send", send_with_a_ctrl_c)
    with _ctrl_c_raises_with_another_thread_running():
        with pytest.raises(KeyboardInterrupt):
            w._send([row_values(f) for f in frames])
        assert len(sent) == 1
    monkeypatch.undo()
    w.close()
    assert len(read_output_csv(tmp_path / "o.csv")["t"]) == len(frames)
