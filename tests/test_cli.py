"""The command line as a new user meets it: --version, -v/-q anywhere, diagnostics on stderr, the
product on stdout, progress bars, ``python -m app`` the same as ``polarstar``, MAVLink strings."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import build_parser, main, version
from mavlink_peers import AutopilotPeer, free_port

ROOT = Path(__file__).resolve().parents[1]


def _cue_input(tmp_path: Path, seconds: float = 30.0) -> Path:
    p = tmp_path / "in.csv"
    rows = ["t,p,q,r,fx,fy,fz"] + [f"{k / 50:.2f},0,0.05,0,{1.0 if k > 50 else 0.0},0,-9.80665" for k in range(int(seconds * 50) + 1)]
    p.write_text("\n".join(rows) + "\n")
    return p


def _python_m_app(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app", *argv], capture_output=True, text=True, cwd=ROOT, timeout=timeout)


# ------------------------------------------------------------------------------ --version
def test_version_prints_the_version_on_stdout_and_exits_0(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("polarstar ") and version() in out


def test_the_version_comes_from_the_installed_metadata(monkeypatch):
    import importlib.metadata as md

    monkeypatch.setattr(md, "version", lambda name: "9.8.7" if name == "polarstar" else "0")
    assert version() == "9.8.7"


def test_a_checkout_that_is_not_installed_says_so_and_reads_pyproject(monkeypatch):
    import importlib.metadata as md
    import tomllib

    def not_installed(name):
        raise md.PackageNotFoundError(name)

    monkeypatch.setattr(md, "version", not_installed)
    import app.cli

    monkeypatch.setattr(app.cli, "__file__", str(ROOT / "app" / "cli.py"))  # as if run from the checkout
    want = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert version() == f"{want} (source checkout {ROOT}, not installed)"


def test_python_m_app_is_the_same_command_with_the_same_exit_statuses():
    v = _python_m_app("--version")
    assert v.returncode == 0 and v.stdout.strip() == f"polarstar {version()}"
    h = _python_m_app("--help")
    assert h.returncode == 0 and h.stdout == build_parser().format_help()  # the same parser
    bad = _python_m_app("no-such-command")
    assert bad.returncode == 2 and "invalid choice" in bad.stderr and "Traceback" not in bad.stderr
    none = _python_m_app()
    assert none.returncode == 2 and "COMMAND" in none.stderr and none.stdout == ""


# ------------------------------------------------------------------------------ -v / -q, stdout / stderr
@pytest.mark.parametrize("argv", [["-q", "cue", "IN", "-o", "OUT"], ["cue", "IN", "-o", "OUT", "-q"], ["cue", "-q", "IN", "-o", "OUT"]])
def test_quiet_before_or_after_the_sub_command_silences_the_summary(tmp_path, capsys, argv):
    src, out = _cue_input(tmp_path, 2.0), tmp_path / "out.csv"
    argv = [str(src) if a == "IN" else str(out) if a == "OUT" else a for a in argv]
    assert main(argv) == 0
    got = capsys.readouterr()
    assert got.out == "" and got.err == ""
    assert out.stat().st_size > 0


def test_by_default_the_summary_goes_to_stderr_and_stdout_stays_empty(tmp_path, capsys):
    src, out = _cue_input(tmp_path, 2.0), tmp_path / "out.csv"
    assert main(["cue", str(src), "-o", str(out)]) == 0
    got = capsys.readouterr()
    assert got.out == ""
    assert "ticks" in got.err and "x real time" in got.err and "peak |yaw|" in got.err


@pytest.mark.parametrize("argv, level", [(["-v", "fly", "--list"], logging.DEBUG), (["fly", "--list", "-v"], logging.DEBUG), (["fly", "--list"], logging.INFO), (["fly", "--list", "-q"], logging.WARNING)])
def test_verbosity_sets_polarstars_log_level_wherever_it_is_given(capsys, argv, level):
    assert main(argv) == 0
    assert all(logging.getLogger(name).level == level for name in ("app", "aircraft", "cueing"))
    assert "steady-turn" in capsys.readouterr().out  # the listing is the product: stdout, even with -q


def test_two_v_let_the_libraries_debug_through_and_one_does_not(capsys):
    main(["fly", "--list", "-v"])
    assert logging.getLogger().level == logging.WARNING
    main(["-vv", "fly", "--list"])
    assert logging.getLogger().level == logging.DEBUG
    main(["fly", "--list"])  # the next run starts afresh


def test_warnings_and_errors_are_prefixed_with_the_command(capsys):
    main(["fly", "--list"])
    logging.getLogger("app.commands.fly").warning("something odd")
    logging.getLogger("app.commands.fly").info("plain")
    err = capsys.readouterr().err
    assert "polarstar fly: warning: something odd\n" in err and "\nplain\n" in err


# ------------------------------------------------------------------------------ progress
def test_a_forced_progress_bar_shows_the_run_and_an_eta_on_stderr(tmp_path, capsys):
    src, out = _cue_input(tmp_path, 30.0), tmp_path / "out.csv"
    assert main(["cue", str(src), "-o", str(out), "--progress", "always"]) == 0
    got = capsys.readouterr()
    assert got.out == ""
    assert "cue:" in got.err and "%|" in got.err and "s sim [" in got.err and "<" in got.err  # elapsed<remaining


@pytest.mark.parametrize("extra", [[], ["-q", "--progress", "auto"], ["--progress", "never"]])
def test_no_progress_bar_when_stderr_is_not_a_terminal_or_when_asked_not_to(tmp_path, capsys, extra):
    src, out = _cue_input(tmp_path, 30.0), tmp_path / "out.csv"
    assert main(["cue", str(src), "-o", str(out), *extra]) == 0
    assert "%|" not in capsys.readouterr().err


def test_progress_auto_shows_the_bar_on_a_terminal(tmp_path):
    """``auto`` on a real terminal (a pseudo-terminal as stderr)."""
    src, out = _cue_input(tmp_path, 30.0), tmp_path / "out.csv"
    import fcntl
    import struct
    import termios

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a 100-column terminal
    try:
        p = subprocess.Popen([sys.executable, "-m", "app", "cue", str(src), "-o", str(out)], cwd=ROOT, stderr=slave, stdout=subprocess.DEVNULL)
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed its end
                break
            if not data:
                break
            chunks.append(data)
        assert p.wait(120) == 0
    finally:
        os.close(master)
    text = b"".join(chunks).decode(errors="replace")
    assert "cue:" in text and "%|" in text


def test_the_headless_replay_and_fly_show_a_bar_too(tmp_path, capsys):
    src, out = _cue_input(tmp_path, 30.0), tmp_path / "out.csv"
    assert main(["replay", str(src), "--no-view", "-o", str(out), "--progress", "always"]) == 0
    assert "replay:" in capsys.readouterr().err


@pytest.mark.jsbsim
def test_a_long_headless_flight_shows_a_bar_and_a_short_one_does_not(tmp_path, capsys):
    assert main(["fly", "steady-turn", "--no-view", "--duration", "20", "--progress", "always"]) == 0
    assert "fly:" in capsys.readouterr().err
    assert main(["fly", "steady-turn", "--no-view", "--duration", "2", "--progress", "always"]) == 0
    assert "fly:" not in capsys.readouterr().err


def test_compare_shows_its_steps_and_keeps_its_table_on_stdout(tmp_path, capsys):
    src = _cue_input(tmp_path, 10.0)
    rc = main(["compare", str(src), "-o", str(tmp_path / "cmp"), "--algorithms", "roma,classical", "--progress", "always"])
    assert rc == 0
    got = capsys.readouterr()
    assert "| roma" in got.out and "| classical" in got.out and "%|" not in got.out
    assert "compare:" in got.err and "%|" in got.err


# ------------------------------------------------------------------------------ connect
@pytest.mark.parametrize(
    "link, words",
    [
        ("bogus:1.2.3.4:5", "unknown scheme 'bogus'"),
        ("serial:/dev/ttyNOSUCH0", "no such serial device"),
        ("/usr/bin/../../tmp/x/script.sh", "under /dev"),
        ("udp:127.0.0.1:14550", "udpin:127.0.0.1:14550 (listen) or udpout"),
    ],
)
def test_connect_with_a_link_polarstar_does_not_open_is_one_line_and_status_2(capsys, link, words):
    assert main(["connect", link, "--no-view", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err and err.startswith("polarstar connect: ")


def test_connect_baud_is_for_serial_only(capsys):
    assert main(["connect", "udpin:127.0.0.1:0", "--baud", "57600", "--no-view", "--duration", "1"]) == 2
    assert "--baud applies to a serial device only" in capsys.readouterr().err


def test_connect_exits_2_with_one_line_when_no_autopilot_was_heard(capsys):
    assert main(["connect", "udpin:127.0.0.1:0", "--no-view", "--duration", "0.5"]) == 2  # an unreachable source
    got = capsys.readouterr()
    assert got.out == ""
    errors = [line for line in got.err.splitlines() if ": error: " in line]
    assert len(errors) == 1
    assert errors[0].startswith("polarstar connect: error: no autopilot HEARTBEAT on udpin:127.0.0.1:0 in ")
    seconds = float(errors[0].split(" in ")[1].split(" s")[0])
    assert 0.4 <= seconds < 30


def test_connect_over_udpout_to_a_listening_autopilot_hears_it_and_exits_0(capsys):
    port = free_port()
    with AutopilotPeer(port, kind="px4", transport="udpin") as peer:
        rc = main(["connect", f"udpout:127.0.0.1:{port}", "--no-view", "--duration", "1.5"])
    assert rc == 0, capsys.readouterr().err
    assert peer.heartbeats_from_gcs >= 1
    err = capsys.readouterr().err
    assert "HEARTBEAT from px4" in err


def test_connect_to_a_tcp_port_nobody_listens_on_is_one_line_and_status_2(capsys):
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # bound then closed: nobody listens there
    assert main(["connect", f"tcp:127.0.0.1:{port}", "--no-view", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"cannot open MAVLink tcp:127.0.0.1:{port}: Connection refused" in err


def test_connect_to_a_serial_autopilot_with_a_baud_rate_hears_it(capsys):
    peer = AutopilotPeer(0, kind="ardupilot", transport="pty", honour_requests=True)
    try:
        rc = main(["connect", peer.device, "--baud", "57600", "--no-view", "--duration", "1.5"])
    finally:
        peer.close()
    err = capsys.readouterr().err
    assert rc == 0, err
    assert f"serial:{peer.device}:57600" in err and "HEARTBEAT from ardupilot" in err


# ------------------------------------------------------------------------------ fast starts, typos
HEAVY = ("numpy", "scipy", "jsbsim", "viser", "numba", "matplotlib", "pymavlink")


def _modules_after(code: str) -> set[str]:
    r = subprocess.run([sys.executable, "-c", code + "\nimport sys; print(' '.join(sorted(sys.modules)))"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    return set(r.stdout.split())


def test_building_the_parser_loads_no_numeric_or_simulator_library():
    loaded = _modules_after("from app.cli import build_parser; build_parser()")
    assert not {m.split(".")[0] for m in loaded} & set(HEAVY)


@pytest.mark.parametrize("argv", [["cue", "missing.csv", "-o", "out.csv"], ["replay", "missing.tlog", "--no-view"], ["compare", "missing.csv"]])
def test_a_missing_input_fails_with_status_2_before_any_numeric_library_loads(argv, tmp_path):
    code = f"import os; os.chdir({str(tmp_path)!r}); from app.cli import main; rc = main({argv!r}); assert rc == 2, rc"
    loaded = _modules_after(code)
    assert loaded and not {m.split(".")[0] for m in loaded} & set(HEAVY)


def test_the_exit_handlers_registered_before_main_run_after_what_is_alive_is_frozen():
    """main() has the interpreter's exit freeze what is alive then (its last collections skip it),
    and every exit handler still runs, those registered before main() too."""
    code = ("import atexit, gc\n"
            "atexit.register(lambda: print('handler ran; frozen:', gc.get_freeze_count() > 0))\n"
            "from app.cli import main\n"
            "main(['--version'])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[-1] == "handler ran; frozen: True"


def test_a_mistyped_option_gets_the_sub_commands_usage_and_the_option_meant(capsys):
    with pytest.raises(SystemExit) as info:
        main(["fly", "--duraton", "5"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: polarstar fly ") and "did you mean --duration?" in err


@pytest.mark.parametrize("argv, meant", [(["fyl"], "'fly'"), (["cue", "x.csv", "-o", "y.csv", "--algorithm", "mcp"], "'mpc'")])
def test_a_mistyped_choice_gets_the_closest_one(argv, meant, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2 and f"did you mean {meant}?" in capsys.readouterr().err


def test_a_tune_parser_spells_the_optimisers_and_tolerance_of_the_tuning_core():
    from app.commands import tune
    from cueing.evaluation import tuning

    assert tune.OPTIMISER_NAMES == tuning.OPTIMISERS and tune.DEFAULT_AXIS_TOLERANCE == tuning.AXIS_TOLERANCE


def test_an_interrupted_headless_run_exits_130(tmp_path):
    import signal
    import time

    src = _cue_input(tmp_path, 600.0)
    # SIGINT not ignored in the child, whatever the test runner was started with (a shell starts a
    # background job with SIGINT ignored, and a Python child then keeps ignoring it)
    proc = subprocess.Popen([sys.executable, "-m", "app", "cue", str(src), "-o", str(tmp_path / "o.csv")], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "o.csv.partial").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)  # a real process: wait for it to start writing
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    # 130, or death by SIGINT itself (-2 here), which a shell reports as the same 130: CPython exits
    # that way when the interrupt landed in code run through PyRun_* (an import under way), even
    # though polarstar caught it and said so
    assert proc.returncode in (130, -signal.SIGINT), err
    assert "interrupted" in err
