"""Every golden run (tests/golden/regenerate.py) repeated through the command line writes the same
bytes as when the goldens were taken: restructuring the cueing chain changes no output."""

from __future__ import annotations

import difflib
import gzip
import hashlib
import json
import sys
from pathlib import Path

import pytest

GOLDEN = Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(GOLDEN))
import regenerate as golden  # noqa: E402

sys.path.remove(str(GOLDEN))

MANIFEST = json.loads(golden.MANIFEST.read_text(encoding="utf-8"))


def _param(run: golden.Run):
    marks = [pytest.mark.jsbsim] if run.command == "fly" else []
    return pytest.param(run, id=run.name, marks=marks)


def test_every_run_has_a_golden_and_every_golden_a_run():
    assert sorted(MANIFEST) == sorted(r.name for r in golden.RUNS)


@pytest.mark.parametrize("run", [_param(r) for r in golden.RUNS])
def test_the_run_writes_the_golden_bytes(run, tmp_path_factory):
    work = tmp_path_factory.getbasetemp() / "golden-runs"  # input CSVs shared between runs
    out = golden.execute(run, work)
    data = out.read_bytes()
    expected = MANIFEST[run.name]
    if hashlib.sha256(data).hexdigest() == expected["sha256"]:
        return
    rows = data.count(b"\n") - 1
    detail = f"{rows} rows, golden {expected['rows']}"
    full = GOLDEN / f"{run.name}.csv.gz"
    if full.exists():
        want = gzip.decompress(full.read_bytes()).decode().splitlines()
        got = data.decode().splitlines()
        first = next((k for k, (a, b) in enumerate(zip(want, got)) if a != b), min(len(want), len(got)))
        diff = "\n".join(difflib.unified_diff(want[max(first - 1, 0) : first + 2], got[max(first - 1, 0) : first + 2], lineterm="", n=0))
        detail += f"; first difference at line {first + 1}:\n{diff}"
    pytest.fail(f"{run.name}: output differs from the golden ({detail})")
