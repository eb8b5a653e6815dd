"""One cue CSV story: ``cue``, ``compare`` and ``replay`` read the input format (``t p q r fx fy
fz``) and what ``fly -o`` / ``replay -o`` / ``cue -o`` write (its ``t`` and ``ref_*``), and the
sample flight shipped with the package cues in one command."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aircraft.cue_csv import OUTPUT_AS_INPUT, CueCsvError, CueCsvStream, input_columns
from aircraft.samples import SAMPLES, resolve, sample_path
from app.cli import main
from app.cuecsv import read_output_csv
from cueing.columns import OUTPUT_COLUMNS

REF = ("ref_p", "ref_q", "ref_r", "ref_fx", "ref_fy", "ref_fz")


def test_an_output_csv_is_read_from_its_time_and_reference_columns():
    assert input_columns(list(OUTPUT_COLUMNS)) == (OUTPUT_AS_INPUT, ())
    assert set(OUTPUT_AS_INPUT) <= set(OUTPUT_COLUMNS)
    both = ["t", "p", "q", "r", "fx", "fy", "fz", *REF]
    assert input_columns(both)[0] == ("t", "p", "q", "r", "fx", "fy", "fz")  # an input's own columns win


def test_a_csv_with_neither_set_of_columns_names_both(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("t,a,b\n0,1,2\n")
    with pytest.raises(CueCsvError, match="missing column.*ref_p"):
        CueCsvStream(p)


def test_cue_accepts_what_fly_wrote_and_presents_its_reference_one_tick_later(tmp_path, capsys):
    """The round trip: fly headless, cue its output. The cue's reference is the flight's, read by
    the linear resampler one source period (here one 10 ms tick) late, to 1e-12."""
    flown, cued = tmp_path / "fly.csv", tmp_path / "cue.csv"
    assert main(["fly", "steady-turn", "--no-view", "--duration", "2", "-o", str(flown), "-q"]) == 0
    assert main(["cue", str(flown), "-o", str(cued), "--algorithm", "classical", "-q"]) == 0
    a, b = read_output_csv(flown), read_output_csv(cued)
    assert len(b["t"]) == len(a["t"])
    assert np.array_equal(np.asarray(b["t"]), np.asarray(a["t"]))
    for c in REF:
        x, y = np.asarray(a[c]), np.asarray(b[c])
        assert np.max(np.abs(y[1:] - x[:-1])) <= 1e-12, c
        assert abs(y[0] - x[0]) <= 1e-12, c


def test_the_sample_flight_ships_beside_its_module_and_cues_in_one_command(tmp_path):
    """From an installed-like copy: the package folder alone, elsewhere on disk, as a wheel lays it out."""
    assert "steady-turn" in SAMPLES and sample_path("steady-turn").is_file()
    root = Path(__file__).resolve().parents[1]
    site = tmp_path / "site"
    for pkg in ("app", "aircraft", "cueing", "kinematics"):
        shutil.copytree(root / pkg, site / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path / "out.csv"
    r = subprocess.run([sys.executable, "-I", "-c", "import sys; sys.path.insert(0, sys.argv[1]); from app.cli import main; sys.exit(main(sys.argv[2:]))",
                        str(site), "cue", "sample:steady-turn", "-o", str(out)], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert str(site / "aircraft" / "samples" / "steady-turn.csv") in r.stderr
    cols = read_output_csv(out)
    assert len(cols["t"]) == 3001 and max(np.abs(cols["roll"])) > 0.03  # 30 s of a banked turn (the MPC: 2.5 deg)


def test_an_unknown_sample_is_a_usage_error_naming_the_known_ones(tmp_path, capsys):
    assert main(["cue", "sample:nope", "-o", str(tmp_path / "o.csv")]) == 2
    assert "known: steady-turn" in capsys.readouterr().err
    assert resolve("flight.csv") == "flight.csv"


def test_the_sample_is_a_plain_input_csv():
    header = sample_path("steady-turn").read_text().splitlines()[0].split(",")
    assert header == ["t", "p", "q", "r", "fx", "fy", "fz", "phi", "theta", "psi"]


@pytest.mark.parametrize("enabled", [True, False])
def test_a_cue_run_leaves_the_garbage_collector_as_it_found_it(tmp_path, enabled):
    """cue holds the collector off while it starts; it collects again afterwards (unless it was
    off before), whether the run ended or failed."""
    import gc

    was = gc.isenabled()
    try:
        (gc.enable if enabled else gc.disable)()
        assert main(["cue", "sample:steady-turn", "-o", str(tmp_path / "out.csv"), "--algorithm", "classical", "-q"]) == 0
        assert gc.isenabled() is enabled
        assert main(["cue", str(tmp_path / "missing.csv"), "-o", str(tmp_path / "b.csv"), "-q"]) == 2
        assert gc.isenabled() is enabled
    finally:
        (gc.enable if was else gc.disable)()
