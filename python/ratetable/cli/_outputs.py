"""Output checks shared by the commands, run before any computation starts.

A command names every file (or folder) it will write and checks it first:
the folder exists and can be written, the file is not a folder, it is not
one of the command's inputs (never, even with ``--force``), and it does not
exist yet unless ``--force`` is given.  Files a command has written are
recorded with :func:`wrote`, so that an interrupted command can say which
ones it kept.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from ratetable.errors import ConfigError

__all__ = ["check_file", "check_dir", "check_seed", "wrote", "written", "forget_written", "same_file"]

_WRITTEN: list[Path] = []


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether two paths name the same file (after resolving links; existing or not)."""
    pa, pb = Path(a), Path(b)
    try:
        if pa.exists() and pb.exists():
            return os.path.samefile(pa, pb)
    except OSError:
        pass
    return pa.resolve() == pb.resolve()


def _probe_dir(folder: Path, option: str, target: Path) -> None:
    """Raise unless a file can be created in ``folder`` (a real probe: root ignores permission bits)."""
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".ratetable-probe-"):
            pass
    except OSError as exc:
        raise ConfigError(f"{option} {target}: cannot write in {folder} ({exc.strerror or exc})") from None


def check_file(path: str | os.PathLike, *, force: bool = False, inputs: Iterable = (),
               option: str = "--out") -> Path:
    """Check an output file before computing; return it as a Path.

    Raises
    ------
    ConfigError
        ``path`` is a folder, one of ``inputs``, exists (without ``force``),
        or its folder is missing or not writable.
    """
    p = Path(path)
    for i in inputs:
        if i is not None and same_file(p, i):
            raise ConfigError(f"{option} {p}: is an input of this command ({i}); refusing to write over it")
    if p.is_dir():
        raise ConfigError(f"{option} {p}: is a folder, expected a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"{option} {p}: folder {parent} does not exist")
    if p.exists() or p.is_symlink():
        if not force:
            raise ConfigError(f"{option} {p}: file exists; use --force to overwrite it")
        if not os.access(p, os.W_OK):
            raise ConfigError(f"{option} {p}: file exists and is not writable")
    _probe_dir(parent, option, p)
    return p


def check_dir(path: str | os.PathLike, names: Iterable[str], *, force: bool = False, inputs: Iterable = (),
              option: str = "--out", create: bool = True) -> Path:
    """Check (and create) an output folder that will receive the files ``names``.

    A folder that already holds any of ``names`` (from an earlier run, maybe
    of another dataset) is refused unless ``force``; an input among them is
    refused always.  A missing folder is created (with its parents), or with
    ``create=False`` only checked to be creatable (the command creates it once
    its input has been read, so bad input leaves no empty folder behind).
    """
    d = Path(path)
    names = list(names)
    if d.exists() and not d.is_dir():
        raise ConfigError(f"{option} {d}: is a file, expected a folder")
    for i in inputs:
        for n in names:
            if i is not None and same_file(d / n, i):
                raise ConfigError(f"{option} {d}: would write {n} over the input {i}; choose another folder")
    if d.is_dir():
        old = [n for n in names if (d / n).exists()]
        if old and not force:
            raise ConfigError(f"{option} {d}: already holds {', '.join(old)} (an earlier run?); "
                              f"use --force to replace them, or choose another folder")
    elif not create:
        base = d.absolute()
        while not base.exists():
            base = base.parent
        if not base.is_dir():
            raise ConfigError(f"{option} {d}: cannot create the folder ({base} is a file)")
        _probe_dir(base, option, d)
        return d
    else:
        try:
            d.mkdir(parents=True)
        except OSError as exc:
            raise ConfigError(f"{option} {d}: cannot create the folder ({exc.strerror or exc})") from None
    _probe_dir(d, option, d)
    return d


def check_seed(seed: int, option: str = "--seed") -> int:
    """A random seed must be a non-negative integer (numpy's rule)."""
    if seed < 0:
        raise ConfigError(f"{option} must be >= 0, got {seed}")
    return seed


def wrote(path: str | os.PathLike) -> Path:
    """Record that a command wrote ``path`` (for the interrupt message); return it."""
    p = Path(path)
    _WRITTEN.append(p)
    return p


def written() -> list[Path]:
    """Files recorded by :func:`wrote` since the last :func:`forget_written`."""
    return list(_WRITTEN)


def forget_written() -> None:
    """Start a new command: forget the recorded files."""
    _WRITTEN.clear()
