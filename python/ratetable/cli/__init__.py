"""Command-line entry point ``ratetable``.

Each sub-command lives in its own module under :mod:`ratetable.cli` and
exposes ``register(subparsers)``, which adds its parser and sets
``func`` to a callable taking the parsed arguments and returning an exit code.
Modules are found by name (every non-underscore module of this package);
an optional module constant ``ORDER`` (int, default 100) sorts ``--help``.
To add a command, add a module: nothing here changes.
"""

from __future__ import annotations

import argparse
import importlib
import io
import os
import pkgutil
import signal
import sys
import threading

from ratetable.errors import RateTableError

__all__ = ["main"]


def command_modules() -> list:
    """The sub-command modules, in ``--help`` order."""
    mods = [importlib.import_module(f"{__name__}.{m.name}")
            for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")]
    return sorted(mods, key=lambda m: (getattr(m, "ORDER", 100), m.__name__))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ratetable",
        description="Precision rate tables: simulation, sensor fusion, profiles, control.",
    )
    from ratetable import __version__

    parser.add_argument("--version", action="version", version=f"ratetable {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in command_modules():
        mod.register(sub)
    return parser


class _PipeSafe:
    """``sys.stdout`` that survives a reader which stops reading (``ratetable design ... | head -3``).

    On the first ``BrokenPipeError`` the rest of the output goes to the null
    device and the command carries on, so the files it writes are complete.
    """

    def __init__(self, stream) -> None:
        self._stream = stream
        self.broken = False

    def _drop(self) -> None:
        self.broken = True
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, io.UnsupportedOperation):
            pass

    def write(self, text: str) -> int:
        if self.broken:
            return len(text)
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._drop()
            return len(text)

    def flush(self) -> None:
        if self.broken:
            return
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._drop()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _interrupted(command: str) -> int:
    from ratetable.cli._outputs import written

    kept = [str(p) for p in written() if p.exists()]
    what = f"kept what was written: {', '.join(kept)}" if kept else "files already written are kept"
    print(f"\nratetable {command}: interrupted; {what}", file=sys.stderr)
    return 130


def main(argv: list[str] | None = None) -> int:
    """Run one command: exit code 0, 2 on bad input (a clear message, no traceback), 130 on Ctrl-C."""
    from ratetable.cli._outputs import forget_written

    parser = build_parser()
    args = parser.parse_args(argv)
    forget_written()
    # A Ctrl-C that a solver catches (IPOPT reports it as NonIpopt_Exception_Thrown) must still read as
    # an interrupt: the handler records it before raising KeyboardInterrupt as Python's default does.
    interrupted = []

    def on_sigint(signum, frame):
        interrupted.append(signum)
        signal.default_int_handler(signum, frame)

    old_handler = None
    if threading.current_thread() is threading.main_thread():
        old_handler = signal.signal(signal.SIGINT, on_sigint)
    out = sys.stdout
    sys.stdout = guard = _PipeSafe(out)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return _interrupted(args.command)
    except BrokenPipeError:  # a pipe other than stdout
        return 0
    except RateTableError as exc:
        if interrupted:
            return _interrupted(args.command)
        print(f"ratetable {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the file system refused (disk full, permissions): not a bug to trace
        if interrupted:
            return _interrupted(args.command)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ratetable {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    finally:
        guard.flush()
        sys.stdout = out
        if old_handler is not None:
            signal.signal(signal.SIGINT, old_handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
