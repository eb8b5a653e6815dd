"""Outputs never destroy inputs, a failure is one line, an interrupted run keeps its partial file.

In-process runs (``main([...])``) for the refusals and the write failures; real processes
(``python -m app ...``) for Ctrl-C, SIGTERM and SIGKILL, with bounded waits.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.cli import main
from app.errors import UsageError
from app.output_files import AtomicOutput

ROOT = Path(__file__).resolve().parents[1]


def _cue_csv(path: Path, seconds: float, hz: float = 100.0) -> Path:
    with path.open("w") as fh:
        fh.write("t,p,q,r,fx,fy,fz\n")
        for k in range(int(seconds * hz)):
            t = k / hz
            fh.write(f"{t!r},{0.2 * math.sin(t)!r},0.0,{0.05 * math.cos(0.5 * t)!r},{2.0 * math.sin(0.7 * t)!r},0.0,-9.81\n")
    return path


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err
    return lines[-1]


# --------------------------------------------------------------------------------------------
# -o refuses what exists, never the input
# --------------------------------------------------------------------------------------------


def test_cue_refuses_an_existing_output_unless_forced(tmp_path, capsys):
    src = _cue_csv(tmp_path / "in.csv", 2.0)
    out = tmp_path / "out.csv"
    out.write_text("precious\n")
    assert main(["cue", str(src), "-o", str(out)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "exists" in line and "--force" in line
    assert out.read_text() == "precious\n"
    assert main(["cue", str(src), "-o", str(out), "--force"]) == 0
    assert out.read_text().startswith("t,yaw,")
    assert not (tmp_path / "out.csv.partial").exists()


@pytest.mark.parametrize("alias", ["same", "symlink", "hardlink", "dotted"])
def test_cue_never_overwrites_its_input_even_with_force(tmp_path, capsys, alias):
    src = _cue_csv(tmp_path / "copy.csv", 1.0)
    before = src.read_bytes()
    out = {"same": src, "dotted": tmp_path / "." / "copy.csv", "symlink": tmp_path / "link.csv", "hardlink": tmp_path / "hard.csv"}[alias]
    if alias == "symlink":
        out.symlink_to(src)
    if alias == "hardlink":
        os.link(src, out)
    assert main(["cue", str(src), "-o", str(out), "--force"]) == 2
    assert "is the input" in _one_line(capsys.readouterr().err)
    assert src.read_bytes() == before


def test_the_partial_file_beside_the_output_may_not_be_the_input_either(tmp_path, capsys):
    src = _cue_csv(tmp_path / "x.csv.partial", 1.0)
    before = src.read_bytes()
    assert main(["cue", str(src), "-o", str(tmp_path / "x.csv")]) == 2
    assert "is the input" in _one_line(capsys.readouterr().err)
    assert src.read_bytes() == before


def test_replay_never_overwrites_the_log_it_replays(tmp_path, capsys):
    log = _cue_csv(tmp_path / "copy.csv", 1.0)
    before = log.read_bytes()
    assert main(["replay", str(log), "--no-view", "-o", str(log), "--force"]) == 2
    assert "is the input" in _one_line(capsys.readouterr().err)
    assert log.read_bytes() == before


def test_replay_and_fly_refuse_an_existing_output_before_running(tmp_path, capsys):
    log = _cue_csv(tmp_path / "in.csv", 1.0)
    out = tmp_path / "out.csv"
    out.write_text("keep\n")
    assert main(["replay", str(log), "--no-view", "-o", str(out)]) == 2
    assert "exists" in _one_line(capsys.readouterr().err)
    assert main(["fly", "--no-view", "--duration", "1", "-o", str(out)]) == 2
    assert "exists" in _one_line(capsys.readouterr().err)
    assert out.read_text() == "keep\n"


def test_no_command_may_write_over_its_config_file(tmp_path, capsys):
    src = _cue_csv(tmp_path / "in.csv", 1.0)
    cfg = tmp_path / "p.toml"
    cfg.write_text('algorithm = "classical"\n')
    assert main(["cue", str(src), "-o", str(cfg), "--config", str(cfg), "--force"]) == 2
    assert "is the input" in _one_line(capsys.readouterr().err)
    assert cfg.read_text() == 'algorithm = "classical"\n'


def test_compare_refuses_a_folder_with_files_and_force_replaces_only_its_own(tmp_path, capsys):
    src = _cue_csv(tmp_path / "in.csv", 5.0)
    outdir = tmp_path / "cmp"
    outdir.mkdir()
    (outdir / "notes.txt").write_text("mine\n")
    argv = ["compare", str(src), "-o", str(outdir), "--algorithms", "classical", "--no-omct", "--no-limit"]
    assert main(argv) == 2
    assert "not empty" in _one_line(capsys.readouterr().err)
    assert sorted(p.name for p in outdir.iterdir()) == ["notes.txt"]
    assert main(argv + ["--force"]) == 0
    names = {p.name for p in outdir.iterdir()}
    assert {"notes.txt", "report.md", "metrics.json"} <= names
    assert (outdir / "notes.txt").read_text() == "mine\n"
    assert not (tmp_path / "cmp.partial").exists()


# --------------------------------------------------------------------------------------------
# A failed run leaves no half-written output under the final name
# --------------------------------------------------------------------------------------------


def test_a_run_that_fails_keeps_only_the_partial_file_and_says_so(tmp_path):
    out = tmp_path / "out.csv"
    with pytest.raises(UsageError, match=r"cannot write .*partial output kept in .*out\.csv\.partial"):
        with AtomicOutput(out) as o:
            o.path.write_text("half a ro")
            raise OSError(28, "No space left on device")
    assert not out.exists()
    assert (tmp_path / "out.csv.partial").read_text() == "half a ro"


def test_a_run_that_ends_well_replaces_the_output_in_one_rename(tmp_path):
    out = tmp_path / "out.csv"
    out.write_text("old\n")
    with AtomicOutput(out, force=True) as o:
        o.path.write_text("new\n")
        assert out.read_text() == "old\n"  # untouched until the end
    assert out.read_text() == "new\n"
    assert not o.partial.exists()


@pytest.mark.parametrize("command", ["cue", "replay", "fly"])
def test_a_full_disk_is_one_line_and_exit_2(tmp_path, capsys, command):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    src = _cue_csv(tmp_path / "in.csv", 30.0)
    argv = {
        "cue": ["cue", str(src), "-o", "/dev/full"],
        "replay": ["replay", str(src), "--no-view", "-o", "/dev/full"],
        "fly": ["fly", "--no-view", "--duration", "3", "-o", "/dev/full"],
    }[command]
    assert main(argv) == 2
    line = _one_line(capsys.readouterr().err)
    assert line == f"polarstar {command}: /dev/full: cannot write (No space left on device)"


@pytest.mark.parametrize("command", ["cue", "replay", "fly"])
def test_a_config_naming_a_folder_is_one_line_and_exit_2(tmp_path, capsys, command):
    src = _cue_csv(tmp_path / "in.csv", 1.0)
    argv = {
        "cue": ["cue", str(src), "-o", str(tmp_path / "o.csv")],
        "replay": ["replay", str(src), "--no-view"],
        "fly": ["fly", "--no-view", "--duration", "1"],
    }[command]
    assert main(argv + ["--config", str(tmp_path)]) == 2
    assert _one_line(capsys.readouterr().err) == f"polarstar {command}: --config {tmp_path}: cannot read (Is a directory)"


# --------------------------------------------------------------------------------------------
# Real processes: Ctrl-C, SIGTERM, SIGKILL
# --------------------------------------------------------------------------------------------


def _start(argv: list[str]) -> subprocess.Popen:
    """``python -m app ARGV`` in its own process group, SIGINT not ignored (a background shell
    job's children ignore it, which would hide Ctrl-C)."""
    return subprocess.Popen(
        [sys.executable, "-m", "app", *argv], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _wait_for_rows(path: Path, p: subprocess.Popen, min_bytes: int = 20_000, timeout_s: float = 120.0) -> None:
    """Until ``path`` holds some rows (the run is in its loop), at most ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size >= min_bytes:
            return
        if p.poll() is not None:
            pytest.fail(f"the run ended early: {p.stderr.read()}")
        time.sleep(0.05)
    p.kill()
    pytest.fail(f"{path} got no rows in {timeout_s} s")


def _children(pid: int) -> list[int]:
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += [int(k) for k in (task / "children").read_text().split()]
    return kids


def _gone(pid: int) -> bool:
    """No such process, or a zombie (dead, waiting for init to reap it)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (FileNotFoundError, ProcessLookupError):
        return True


def _assert_gone_soon(pid: int, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if _gone(pid):
            return
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    pytest.fail(f"process {pid} outlived its parent by more than {timeout_s} s")


def _finish(p: subprocess.Popen, timeout_s: float = 60.0) -> str:
    try:
        _, err = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail("the run did not stop after the signal")
    return err


def _assert_complete_lines(path: Path) -> None:
    text = path.read_text()
    assert text.startswith("t,yaw,") and text.endswith("\n")
    widths = {len(line.split(",")) for line in text.splitlines()}
    assert len(widths) == 1  # no row cut in half


@pytest.fixture(scope="module")
def long_input(tmp_path_factory) -> Path:
    """Ten minutes of samples: minutes of cueing on a loaded machine, stopped early by each test."""
    return _cue_csv(tmp_path_factory.mktemp("long") / "long.csv", 600.0)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stopped_cue_run_flushes_keeps_the_partial_file_and_summarises(tmp_path, long_input, sig):
    out = tmp_path / "out.csv"
    p = _start(["cue", str(long_input), "-o", str(out)])
    partial = tmp_path / "out.csv.partial"
    _wait_for_rows(partial, p)
    writer = _children(p.pid)
    if sig == signal.SIGINT:
        os.killpg(p.pid, sig)  # Ctrl-C reaches the whole process group, the writer too
    else:
        p.send_signal(sig)
    err = _finish(p)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    assert "ticks" in err  # the summary
    assert err.strip().splitlines()[-1] == f"polarstar cue: interrupted; partial output kept in {partial}"
    assert not out.exists()
    _assert_complete_lines(partial)
    for pid in writer:
        _assert_gone_soon(pid)


def test_the_cue_writer_dies_with_its_parent_killed_by_sigkill(tmp_path, long_input):
    p = _start(["cue", str(long_input), "-o", str(tmp_path / "out.csv")])
    _wait_for_rows(tmp_path / "out.csv.partial", p)
    writer = _children(p.pid)
    assert writer, "the forked writer should be running"
    p.send_signal(signal.SIGKILL)
    p.wait(30)
    p.stderr.close()
    for pid in writer:
        _assert_gone_soon(pid)
    assert not (tmp_path / "out.csv").exists()


@pytest.mark.parametrize("command", ["replay", "fly"])
def test_sigterm_ends_a_headless_replay_or_fly_with_its_rows_and_summary(tmp_path, long_input, command):
    out = tmp_path / "out.csv"
    argv = {"replay": ["replay", str(long_input), "--no-view"], "fly": ["fly", "--no-view", "--duration", "3000"]}[command]
    p = _start(argv + ["-o", str(out)])
    partial = tmp_path / "out.csv.partial"
    _wait_for_rows(partial, p)
    p.send_signal(signal.SIGTERM)
    err = _finish(p)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "ticks" in err
    assert err.strip().splitlines()[-1] == f"polarstar {command}: interrupted; partial output kept in {partial}"
    _assert_complete_lines(partial)
    assert not out.exists()
