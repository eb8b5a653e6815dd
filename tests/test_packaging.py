"""What a user installs: the wheel holds every module and data file of the four packages, and the
test suite runs against the installed distribution, not the checkout.

The wheel is built with this interpreter (``pip wheel --no-deps --no-build-isolation``) from a
copy of the checkout's files, so neither a stale ``build/`` folder nor files ignored by git can
fill a gap left by the packaging configuration.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "aircraft", "cueing", "kinematics")
IN_CI = bool(os.environ.get("CI"))


def _skip_or_fail(reason: str) -> None:
    """Outside CI a developer's environment may lack what a check needs: skip, saying why. CI
    installs it (``.ci/run``), so there the same gap is a failure."""
    if IN_CI:
        pytest.fail(reason)
    pytest.skip(reason)


def _source_files() -> list[str]:
    """The checkout's files, as paths relative to it: what git tracks plus what it does not ignore
    (a module written but not yet added counts); without git, the tree minus caches."""
    try:
        out = subprocess.run(
            ["git", "-C", str(REPO), "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
            capture_output=True,
            check=True,
            timeout=60,
        ).stdout
        files = [f for f in out.decode().split("\0") if f]
    except (OSError, subprocess.CalledProcessError):
        files = [
            str(p.relative_to(REPO))
            for p in REPO.rglob("*")
            if p.is_file() and not ({"__pycache__", ".git", "build", "dist"} & set(p.relative_to(REPO).parts)) and ".egg-info" not in str(p)
        ]
    return sorted(f for f in files if (REPO / f).is_file() and not f.endswith((".pyc", ".pyo")))


def _package_files(files: list[str]) -> list[str]:
    return [f for f in files if f.split("/", 1)[0] in PACKAGES and "/" in f]


def _required_setuptools() -> tuple[int, ...]:
    requires = tomllib.loads((REPO / "pyproject.toml").read_text())["build-system"]["requires"]
    for req in requires:
        m = re.fullmatch(r"setuptools\s*>=\s*([0-9.]+)", req.strip())
        if m:
            return tuple(int(x) for x in m.group(1).split("."))
    return (0,)


def _version_tuple(v: str) -> tuple[int, ...]:
    return tuple(int(x) for x in re.findall(r"\d+", v)[:3])


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    need = _required_setuptools()
    try:
        have = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        have = "0"
    if _version_tuple(have) < need:
        _skip_or_fail(
            f"building the wheel needs setuptools>={'.'.join(map(str, need))} in this interpreter "
            f"({sys.executable} has {have}); pip install '.[test]' brings it"
        )
    src = tmp_path_factory.mktemp("src")
    for f in _source_files():
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, src / f)
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-cache-dir", "-q", "-w", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, f"pip wheel failed:\n{r.stdout}\n{r.stderr}"
    (whl,) = out.glob("polarstar-*.whl")
    with zipfile.ZipFile(whl) as zf:
        yield zf


def test_the_wheel_holds_every_module_and_data_file_of_the_four_packages(wheel):
    expected = _package_files(_source_files())
    assert {f.split("/", 1)[0] for f in expected} == set(PACKAGES)
    # the sub-packages that a fixed package list used to drop
    assert "app/commands/__init__.py" in expected
    for pkg in PACKAGES:
        assert f"{pkg}/py.typed" in expected, f"{pkg}/py.typed: the package does not say it is typed (PEP 561)"
    names = set(wheel.namelist())
    missing = [f for f in expected if f not in names]
    assert not missing, f"{len(missing)} file(s) of the packages are not in the wheel: {missing}"


def test_the_wheel_holds_nothing_but_the_four_packages_and_its_metadata(wheel):
    tops = {n.split("/", 1)[0] for n in wheel.namelist()}
    others = sorted(tops - set(PACKAGES))
    assert len(others) == 1 and re.fullmatch(r"polarstar-[^/]+\.dist-info", others[0]), f"unexpected top-level entries in the wheel: {others}"
    assert not [n for n in wheel.namelist() if "__pycache__" in n or n.endswith(".pyc")]


def test_the_wheel_metadata_names_the_licence_the_entry_point_and_the_dependencies(wheel):
    info = next(n.split("/", 1)[0] for n in wheel.namelist() if n.endswith(".dist-info/METADATA"))
    meta = wheel.read(f"{info}/METADATA").decode()
    assert re.search(r"^License-Expression: MIT$", meta, re.M)
    assert "MIT License" in wheel.read(f"{info}/licenses/LICENSE").decode()
    requires = {re.split(r"[ ;<>=!~\[]", line.split(": ", 1)[1], maxsplit=1)[0].lower() for line in meta.splitlines() if line.startswith("Requires-Dist: ")}
    assert {"jsbsim", "viser", "pymavlink", "tqdm", "pyserial"} <= requires
    entry_points = wheel.read(f"{info}/entry_points.txt").decode()
    assert re.search(r"^polarstar = app\.cli:main$", entry_points, re.M)


def test_the_four_packages_are_imported_from_the_installed_distribution_not_the_checkout():
    # an installed distribution, not the metadata a build leaves in the checkout (polarstar.egg-info)
    installed = [d for d in importlib.metadata.distributions(name="polarstar") if Path(d.locate_file("")).resolve() != REPO]
    site = Path(installed[0].locate_file("")).resolve() if installed else REPO
    if not installed:
        _skip_or_fail("polarstar is not installed: the tests are running on the checkout (README, Tests: pip install '.[test]')")
    on_path = [Path(p or os.getcwd()).resolve() for p in sys.path]
    assert REPO not in on_path, f"the checkout {REPO} is on sys.path: the tests would import it, not the installed package"
    for name in PACKAGES:
        origin = Path(importlib.import_module(name).__file__).resolve()
        assert not origin.is_relative_to(REPO), f"{name} was imported from the checkout ({origin})"
        assert origin.is_relative_to(site), f"{name} was imported from {origin}, not from the installed distribution in {site}"
    # a child process the tests start (python -c, python -m app) imports the installed copy too
    code = "import app, aircraft, cueing, kinematics; print('\\n'.join(m.__file__ for m in (app, aircraft, cueing, kinematics)))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for line in r.stdout.split():
        assert Path(line).resolve().is_relative_to(site), f"a child process imported {line}, not the installed distribution"
