"""Every golden run (tests/golden/regenerate.py) repeated through the command line writes what it
wrote when the goldens were taken: its header, row count and flag columns exactly, and every
number within 1e-9 (relative and absolute), which holds on any machine (tests/golden/digest.py
says why). ``--golden-strict`` asks for the same bytes instead: for a refactor on one machine."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import sys
from pathlib import Path

import pytest

GOLDEN = Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(GOLDEN))
import digest  # noqa: E402
import regenerate as golden  # noqa: E402

sys.path.remove(str(GOLDEN))

MANIFEST = json.loads(golden.MANIFEST.read_text(encoding="utf-8"))


def _param(run: golden.Run):
    marks = [pytest.mark.jsbsim] if run.command == "fly" else []
    return pytest.param(run, id=run.name, marks=marks)


def _by_name(name: str) -> golden.Run:
    return next(r for r in golden.RUNS if r.name == name)


def test_every_run_has_a_golden_and_every_golden_a_run():
    assert sorted(MANIFEST) == sorted(r.name for r in golden.RUNS)
    assert sorted(p.name for p in golden.DIGESTS.glob("*.json.gz")) == sorted(f"{r.name}.json.gz" for r in golden.RUNS)


@pytest.mark.parametrize("run", [_param(r) for r in golden.RUNS])
def test_the_run_writes_the_golden_output(run, tmp_path_factory, request):
    work = tmp_path_factory.getbasetemp() / "golden-runs"  # input CSVs shared between runs
    data = golden.execute(run, work).read_bytes()
    if request.config.getoption("--golden-strict"):
        expected = MANIFEST[run.name]
        if hashlib.sha256(data).hexdigest() != expected["sha256"]:
            found = digest.differences(digest.read(golden.digest_path(run.name)), data.decode()) or ["numbers within 1e-9, but not the same bytes"]
            rows = data.count(b"\n") - 1
            pytest.fail(f"{run.name}: not the golden bytes ({rows} rows, golden {expected['rows']}): " + "; ".join(found))
        return
    found = digest.differences(digest.read(golden.digest_path(run.name)), data.decode())
    assert not found, f"{run.name} departs from its golden:\n" + "\n".join(found)


# -- the comparison itself: it lets a CPU's last bits through and stops a real change ---------------


def _golden_text(name: str, tmp_path: Path) -> str:
    return golden.execute(_by_name(name), tmp_path).read_text()


def _with_cell(text: str, row: int, column: str, change) -> str:
    lines = text.splitlines()
    header = lines[0].split(",")
    cells = lines[row].split(",")
    k = header.index(column)
    cells[k] = change(cells[k])
    lines[row] = ",".join(cells)
    return "\n".join(lines) + "\n"


def test_a_value_moved_by_a_few_ulps_is_the_same_output(tmp_path):
    text = _golden_text("sway-step.classical", tmp_path)
    want = digest.read(golden.digest_path("sway-step.classical"))
    moved = _with_cell(text, 250, "m3", lambda c: repr(math.nextafter(math.nextafter(float(c), math.inf), math.inf)))
    assert moved != text
    assert digest.differences(want, moved) == []


def test_one_value_moved_by_1e_6_of_itself_is_caught_with_its_column_and_time(tmp_path):
    # one cell alone must outweigh its block's summed tolerance (100 values): about 1e-7
    text = _golden_text("sway-step.classical", tmp_path)
    want = digest.read(golden.digest_path("sway-step.classical"))
    moved = _with_cell(text, 250, "cab_fy", lambda c: repr(float(c) * (1 + 1e-6) + 1e-6))
    found = digest.differences(want, moved)
    assert len(found) == 1 and found[0].startswith("column cab_fy, rows 201-300")


def test_a_flag_a_row_or_a_column_more_or_less_is_caught(tmp_path):
    text = _golden_text("sway-step.classical", tmp_path)
    want = digest.read(golden.digest_path("sway-step.classical"))
    assert digest.differences(want, _with_cell(text, 10, "stale", lambda c: "1" if c == "0" else "0"))[0].startswith("column stale, row 10")
    assert digest.differences(want, _with_cell(text, 10, "limit_roll", lambda c: c + "x"))[0].startswith("column limit_roll, row 10")
    assert "rows against the golden" in digest.differences(want, text.rsplit("\n", 2)[0] + "\n")[0]
    renamed = text.replace("cab_fy", "cab_fy_mps2", 1)
    assert "header differs" in digest.differences(want, renamed)[0]


@pytest.mark.parametrize("change", ["tilt_scale = 0.8000001", "head_offset_m = 0.5500001"])
def test_a_parameter_changed_in_its_seventh_digit_is_caught(change, tmp_path):
    # the defaults are 0.8 and 0.55: one unit in the seventh significant digit is a change of about
    # 1e-7 of the parameter, two orders above the tolerance and as small as a TOML file can say it
    # short of a float's own last digits
    base = _by_name("sway-step.classical")
    config = tmp_path / "changed.toml"
    config.write_text(change + "\n", encoding="utf-8")
    run = golden.Run("sway-step.classical.changed", "cue", (*base.args, "--config", str(config)), base.flight)
    text = golden.execute(run, tmp_path).read_text()
    assert digest.differences(digest.read(golden.digest_path(base.name)), text), f"{change}: not caught"


@pytest.mark.parametrize("name", ["aerobatic-gaps.roma.tight-bounds", "aerobatic-gaps.mpc.tight-bounds"])
def test_an_input_moved_by_one_ulp_everywhere_gives_the_same_output(name, tmp_path):
    # what another CPU does to the chain: the last bit of a value, carried on through the filters,
    # the integrators, the limiter and the MPC's solves; here every input value of a flight that
    # saturates the limiter (the aerobatic flight with tight bounds) moves by one ulp
    base = _by_name(name)
    golden.execute(base, tmp_path)  # writes the shared input CSV
    original = tmp_path / f"{base.flight}.in.csv"
    lines = original.read_text().splitlines()
    moved = [lines[0]] + [",".join([row.split(",")[0]] + [repr(math.nextafter(float(v), math.inf)) for v in row.split(",")[1:]]) for row in lines[1:]]
    shifted = tmp_path / "shifted"
    shifted.mkdir()
    (shifted / original.name).write_text("\n".join(moved) + "\n", encoding="utf-8")
    text = golden.execute(base, shifted).read_text()
    assert text != (tmp_path / f"{base.name}.csv").read_text(), "one ulp changed nothing: the test shows nothing"
    assert digest.differences(digest.read(golden.digest_path(base.name)), text) == []
    shutil.rmtree(shifted)
