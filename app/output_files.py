"""Outputs that never destroy inputs: every file a command writes goes through :class:`AtomicOutput`.

- ``-o OUT`` naming a file that exists is refused unless ``--force``; the command's own input is
  refused even with ``--force`` (resolved paths and ``os.path.samefile`` are compared, also against
  the ``OUT.partial`` file the run writes to).
- The run writes ``OUT.partial`` beside ``OUT`` and renames it into place (``os.replace``) only when
  it ends well: a run that fails, is interrupted or is killed leaves no half-written ``OUT``; the
  partial file stays, named as such, and the command's one line says so.
- An existing ``OUT`` that is not a regular file (``/dev/null``, ``/dev/full``, a FIFO) is written
  straight to: there is nothing to destroy and nothing to rename.
- A write that fails (disk full: ENOSPC) stops the run with one line (:class:`~app.errors.UsageError`).

A folder of outputs (``compare -o DIR``) is :class:`AtomicFolder`: written as ``DIR.partial`` and
its files moved into ``DIR`` at the end.
"""

from __future__ import annotations

import os
import shutil
import stat
from pathlib import Path
from typing import Iterable

from app.errors import UsageError

PARTIAL_SUFFIX = ".partial"


def _same(a: Path, b: Path) -> bool:
    """``a`` and ``b`` name the same file (by resolved path, or by inode when both exist)."""
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_not_input(path: Path, inputs: Iterable[str | Path | None]) -> None:
    """Raise :class:`UsageError` when ``path`` is one of ``inputs`` (``--force`` or not)."""
    for inp in inputs:
        if inp is not None and _same(path, Path(inp)):
            raise UsageError(f"{path}: is the input {inp}; refusing to overwrite it (even with --force)")


def _cannot_write(path: Path, exc: BaseException) -> str:
    why = getattr(exc, "strerror", None) or str(exc)
    return f"{path}: cannot write ({why})"


def _raise_as_one_line(exc_type, exc, final: Path, kept: str) -> None:
    """A failed run's exception as the one line the user sees, naming what was kept: Ctrl-C with
    nothing to say gets the partial output's name, a usage error and a write error (OSError) become
    one UsageError. Anything else is left to propagate (the caller returns False)."""
    if issubclass(exc_type, KeyboardInterrupt) and not str(exc):
        raise KeyboardInterrupt(kept.lstrip("; ")) from None
    if issubclass(exc_type, UsageError):
        raise UsageError(f"{exc}{kept}") from None
    if issubclass(exc_type, OSError):
        raise UsageError(_cannot_write(final, exc) + kept) from None


class AtomicOutput:
    """One output file of a run. ``with AtomicOutput(out, force=..., inputs=[in]) as o:`` write to
    ``o.path``; on a clean exit it is renamed to ``out``. :meth:`abandon` (an interrupted run) keeps
    it as ``out.partial`` instead. An ``OSError`` (or a ``ValueError`` of a writer) leaving the
    block becomes one :class:`UsageError` line that names the partial file.

    The checks (exists, input, folder) run in the constructor, before any work starts."""

    def __init__(self, path: str | Path, *, force: bool = False, inputs: Iterable[str | Path | None] = ()) -> None:
        self.final = Path(path)
        self.partial = self.final.with_name(self.final.name + PARTIAL_SUFFIX)
        inputs = list(inputs)
        check_not_input(self.final, inputs)
        check_not_input(self.partial, inputs)
        if self.final.is_dir():
            raise UsageError(f"{self.final}: is a directory, not a file")
        parent = self.final.parent
        if not parent.is_dir():
            raise UsageError(f"{self.final}: cannot write (no such folder {parent})")
        self.direct = False  # written in place: an existing device or FIFO
        if os.path.lexists(self.final):
            try:
                mode = os.stat(self.final).st_mode
            except OSError:
                mode = stat.S_IFREG  # a dangling link: treat as a file
            if not stat.S_ISREG(mode):
                self.direct = True
            elif not force:
                raise UsageError(f"{self.final}: exists; refusing to overwrite it (--force to replace it)")
        self.path = self.final if self.direct else self.partial
        self._abandoned = False
        self.committed = False

    def abandon(self) -> None:
        """Do not rename into place: the run was interrupted; the partial file is kept."""
        self._abandoned = True

    def kept(self) -> str:
        """``"; partial output kept in OUT.partial"`` when that file exists, else ``""``."""
        if not self.direct and self.partial.exists():
            return f"; partial output kept in {self.partial}"
        return ""

    def commit(self) -> None:
        if self.direct or self.committed:
            self.committed = True
            return
        try:
            os.replace(self.partial, self.final)
        except OSError as exc:
            raise UsageError(_cannot_write(self.final, exc) + self.kept()) from None
        self.committed = True

    def __enter__(self) -> "AtomicOutput":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            if not self._abandoned:
                self.commit()
            return False
        _raise_as_one_line(exc_type, exc, self.final, self.kept())
        if issubclass(exc_type, ValueError) and "cannot write" in str(exc):  # a writer's CueCsvError
            raise UsageError(f"{exc}{self.kept()}") from None
        return False


class AtomicFolder:
    """A folder of outputs (``compare -o DIR``): the files are written into ``DIR.partial`` (made
    fresh) and moved into ``DIR`` one by one (``os.replace``) when the run ends well.

    ``DIR`` that exists and holds anything is refused unless ``--force``; with ``--force`` the
    files of this run replace their namesakes and every other file in ``DIR`` is left alone."""

    def __init__(self, path: str | Path, *, force: bool = False, inputs: Iterable[str | Path | None] = ()) -> None:
        self.final = Path(path)
        self.partial = self.final.with_name(self.final.name + PARTIAL_SUFFIX)
        inputs = [Path(i) for i in inputs if i is not None]
        for inp in inputs:
            for d in (self.final, self.partial):
                if _same(d, inp) or d.resolve() in inp.resolve().parents:
                    raise UsageError(f"{d}: holds the input {inp}; choose another output folder")
        if self.final.exists() and not self.final.is_dir():
            raise UsageError(f"{self.final}: exists and is not a folder")
        if self.final.is_dir() and any(self.final.iterdir()) and not force:
            raise UsageError(f"{self.final}: folder exists and is not empty; refusing to overwrite it (--force to replace the files this run writes)")
        if not self.final.parent.is_dir():
            raise UsageError(f"{self.final}: cannot write (no such folder {self.final.parent})")
        self.path = self.partial

    def kept(self) -> str:
        return f"; partial output kept in {self.partial}" if self.partial.exists() else ""

    def __enter__(self) -> "AtomicFolder":
        try:
            if self.partial.is_dir():
                shutil.rmtree(self.partial)
            self.partial.mkdir()
        except OSError as exc:
            raise UsageError(_cannot_write(self.partial, exc)) from None
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            try:
                self.final.mkdir(exist_ok=True)
                for f in sorted(self.partial.iterdir()):
                    os.replace(f, self.final / f.name)
                self.partial.rmdir()
            except OSError as exc2:
                raise UsageError(_cannot_write(self.final, exc2) + self.kept()) from None
            return False
        _raise_as_one_line(exc_type, exc, self.final, self.kept())
        return False
