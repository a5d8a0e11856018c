"""The ``hopper`` command line's one error path (every subcommand goes through :func:`run_command`).

    hopper <cmd>: <what> (<how to fix>)          one line on stderr, exit 2

for every mistake of the user (bad value, unknown name, missing or existing
path, impossible duration, ...), found *before* any long work starts.  A
subcommand raises :class:`UsageError` (or one of the core's own user-error
types: ScenarioError, ParameterError, BagError), and the checks here
(:func:`duration`, :func:`new_path`, :func:`existing_path`, :func:`output_file`)
say it in the same words everywhere.

Exit codes (README "When something goes wrong"):

    0    done                              2    usage error: nothing was done
    1    done, and the result says no      3    internal error (a bug): traceback logged
         (an unstable gait, a node that    130  interrupted (Ctrl-C); a bag being written
         failed in hopper launch)               is closed readable first

A new subcommand gets all of this by registering with ``hopper_sim.app.cli``'s
subparsers (``cli.main`` runs every command through :func:`run_command`, and
adds ``--debug``): it raises :class:`UsageError` for what the user got wrong,
calls the checks below before its long work, and wraps that work in
:func:`deferred_interrupt` if an interruption must leave a file whole.

An internal failure prints one line with the path of a log file holding the
traceback (``$HOPPER_LOG_DIR``, else ``$XDG_STATE_HOME/hopper/logs``, else
``~/.local/state/hopper/logs``); ``--debug`` (or ``HOPPER_DEBUG=1``) lets the
traceback through instead.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NoReturn

from hopper_sim.model.params import ParameterError, closest

EXIT_OK, EXIT_NO, EXIT_USAGE, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

__all__ = ["EXIT_INTERNAL", "EXIT_INTERRUPTED", "EXIT_NO", "EXIT_OK", "EXIT_USAGE", "Parser",
           "UsageError", "deferred_interrupt", "did_you_mean", "duration", "existing_path",
           "log_dir", "new_path", "output_dir", "output_file", "run_command", "unknown_options"]


class UsageError(Exception):
    """A mistake of the user: ``what`` went wrong, ``fix`` says what to do instead."""

    def __init__(self, what: str, fix: str = "") -> None:
        self.what, self.fix = what, fix
        super().__init__(what + (f" ({fix})" if fix else ""))


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``did you mean a, b?`` (closest first), or the known names when none is close."""
    known = list(known)
    near = closest(name, known)
    return f"did you mean {', '.join(near)}?" if near else f"choose from {', '.join(known)}"


# ------------------------------------------------------------------ argparse
class Parser(argparse.ArgumentParser):
    """argparse with the one-line errors of hopper_sim.app.errors: ``hopper run: argument
    --duration: invalid float value: 'x' (see hopper run --help)``, exit 2; an unknown
    subcommand gets the closest names."""

    def error(self, message: str) -> NoReturn:
        m = re.match(r"argument (\S+): invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if m:
            known = re.findall(r"'([^']*)'", m.group(3))
            what = "command" if m.group(1) in ("command", "{" + ",".join(known) + "}") \
                else m.group(1)
            line = f"unknown {what} {m.group(2)} ({did_you_mean(m.group(2), known)})"
        else:
            line = f"{message} (see {self.prog} --help)"
        print(f"{self.prog}: {line}", file=sys.stderr, flush=True)
        sys.exit(EXIT_USAGE)


def unknown_options(parser: argparse.ArgumentParser, extras: list[str]) -> UsageError:
    """The error for arguments no option takes, with the closest options of ``parser``."""
    opts = [o for a in parser._actions for o in a.option_strings if o.startswith("--")]
    first = next((e for e in extras if e.startswith("-")), extras[0])
    name = first.split("=", 1)[0]
    if name.startswith("-"):
        return UsageError(f"unknown option {name}", did_you_mean(name, opts))
    return UsageError(f"unexpected argument {first!r}", f"see {parser.prog} --help")


# ------------------------------------------------------------------ checks
def duration(value: float | None, option: str = "--duration") -> float | None:
    """A run length in (0, MAX_DURATION] s (None passes: the scenario's own)."""
    from hopper_sim.run.scenario import MAX_DURATION
    if value is None:
        return None
    if not math.isfinite(value) or value <= 0:
        raise UsageError(f"{option} {value:g}: a duration must be a positive number of "
                         "seconds", f"e.g. {option} 20")
    if value > MAX_DURATION:
        raise UsageError(f"{option} {value:g}: longer than the {MAX_DURATION:g} s a run may "
                         "last", f"use at most {option} {MAX_DURATION:g}")
    return value


def existing_path(path: str | Path, what: str) -> Path:
    """A path that must exist (a bag to read, a file to load)."""
    p = Path(path)
    if not p.exists():
        near = closest(p.name, [c.name for c in _siblings(p)])
        raise UsageError(f"no such {what}: {path}",
                         f"did you mean {', '.join(str(p.parent / n) for n in near)}?" if near
                         else "check the path")
    return p


def new_path(path: str | Path, what: str) -> Path:
    """A path to be created (a bag directory): it must not exist, its parent must be writable."""
    p = Path(path)
    if p.exists() or p.is_symlink():
        raise UsageError(f"{what} {path} already exists",
                         "choose a new name, or remove the old one first")
    _writable_parent(p, what)
    return p


def output_file(path: str | Path, what: str) -> Path:
    """A file to be written or overwritten (``--json``, ``--plot``): not a directory, in a
    writable directory."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{what} {path} is a directory", "give a file name")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{what} {path} is not writable", "choose another file")
    _writable_parent(p, what)
    return p


def output_dir(path: str | Path, what: str) -> Path:
    """A directory to write into (created if missing): not a file, writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{what} {path} is a file, not a directory", "give a directory")
    if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
        raise UsageError(f"{what} {path} is not writable", "choose another directory")
    if not p.exists():
        _writable_parent(p, what)
    return p


def _writable_parent(p: Path, what: str) -> None:
    # the nearest existing ancestor must let us create the missing levels
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{what} {p}: {parent} is a file, not a directory",
                         "choose another location")
    # try it: os.access says yes to root, and knows nothing of read-only mounts
    probe = parent / f".hopper-write-test-{os.getpid()}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as exc:
        raise UsageError(f"{what} {p}: cannot write in {parent} ({exc.strerror})",
                         "choose a writable location") from None


def _siblings(p: Path) -> list[Path]:
    try:
        return list(p.parent.iterdir()) if p.parent.is_dir() else []
    except OSError:
        return []


# ----------------------------------------------------------- interruption
class _Interrupt:
    requested = False


@contextmanager
def deferred_interrupt() -> Iterator[Callable[[], None]]:
    """Within the block, a first Ctrl-C (SIGINT) only sets a flag; the yielded
    ``check()`` raises KeyboardInterrupt at a point the caller chose (between two
    chunks of a bag, so the bag can be closed whole).  A second Ctrl-C interrupts at once."""
    state = _Interrupt()

    def handler(signum: int, frame: object) -> None:
        if state.requested:
            raise KeyboardInterrupt
        state.requested = True

    def check() -> None:
        if state.requested:
            raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGINT, handler)
    except ValueError:            # not the main thread: no handler, Ctrl-C as usual
        yield check
        return
    try:
        yield check
    finally:
        signal.signal(signal.SIGINT, old)


# ------------------------------------------------------------ the wrapper
def log_dir() -> Path:
    """Where the tracebacks of internal errors go (see the module doc)."""
    if os.environ.get("HOPPER_LOG_DIR"):
        return Path(os.environ["HOPPER_LOG_DIR"])
    state = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(state) / "hopper" / "logs"


def _write_log(command: str, exc: BaseException) -> Path | None:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    text = (f"hopper {command}: internal error at {time.strftime('%Y-%m-%d %H:%M:%S %z')}\n"
            f"argv: {sys.argv!r}\npython: {sys.version.split()[0]}\n\n"
            + "".join(traceback.format_exception(exc)))
    for base in (log_dir(), Path(tempfile.gettempdir()) / "hopper-logs"):
        try:
            base.mkdir(parents=True, exist_ok=True)
            path = base / f"hopper-{command}-{stamp}-{os.getpid()}.log"
            path.write_text(text)
            return path
        except OSError:
            continue
    return None


def user_error_types() -> tuple[type[BaseException], ...]:
    """The core's exceptions that report a mistake of the user (exit 2), not a bug."""
    from hopper_sim.model.yamlio import YAMLSyntaxError
    from hopper_sim.run.errors import BagError
    from hopper_sim.run.scenario import ScenarioError
    return (UsageError, ScenarioError, ParameterError, BagError, YAMLSyntaxError)


def message(exc: BaseException) -> str:
    """The one line of a user error, without the ``hopper <cmd>:`` prefix."""
    from hopper_sim.run.scenario import OverrideError
    if isinstance(exc, OverrideError):
        fix = "numbers are decimal, e.g. 0.25 or 1e-3" if "expected a number" in exc.reason \
            else ""
        return f"--set: {exc.reason}" + (f" ({fix})" if fix else "")
    return str(exc)


def run_command(command: str, func: Callable[[], int | None], debug: bool = False) -> int:
    """Run one subcommand: its user errors as one line and exit 2, Ctrl-C as exit 130,
    anything else as an internal error (exit 3, traceback in a log file unless ``debug``)."""
    debug = debug or os.environ.get("HOPPER_DEBUG", "") not in ("", "0")
    prefix = f"hopper {command}:"
    try:
        return int(func() or 0)
    except KeyboardInterrupt:
        print(("\n" if sys.stderr.isatty() else "") + f"{prefix} interrupted", file=sys.stderr,
              flush=True)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # `hopper run ... | head`: the reader left; say nothing more to it
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except OSError:
            pass
        return EXIT_OK
    except user_error_types() as exc:
        if debug:
            raise
        print(f"{prefix} {message(exc)}", file=sys.stderr, flush=True)
        return EXIT_USAGE
    except Exception as exc:
        if debug:
            raise
        log = _write_log(command, exc)
        where = f"traceback in {log}" if log else "no log could be written"
        print(f"{prefix} internal error: {type(exc).__name__}: {_first_line(exc)} "
              f"({where}; rerun with --debug to see it here)", file=sys.stderr, flush=True)
        return EXIT_INTERNAL


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else "(no message)"
