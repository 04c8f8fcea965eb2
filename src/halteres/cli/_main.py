"""Running the command line: :func:`main` calls the typer 'app' and turns every failure into one
'error:' line (a usage error: exit code 2; a bug of ours: its traceback in a crash file, exit
code 1); :func:`run` is the console script's entry point."""

from __future__ import annotations

import datetime
import os
import sys
import tempfile
import traceback
from pathlib import Path

import typer

from ._app import app
from ._common import console, err_console, error

EXIT_BUG = 1  # an exception of ours that no handler expected (the crash file has the traceback)
EXIT_INTERRUPTED = 130  # Ctrl-C, as a shell reports SIGINT


def crash_dir() -> Path:
    """Where crash files go: '$HALTERES_CRASH_DIR', else '$XDG_CACHE_HOME/halteres' ('~/.cache/halteres'),
    else the temporary folder when the cache cannot be written."""
    given = os.environ.get("HALTERES_CRASH_DIR")
    if given:
        return Path(given)
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "halteres"


def write_crash(exc: BaseException, argv: list[str]) -> Path:
    """Write the traceback of 'exc' and the command line to a new crash file; returns its path."""
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    text = (
        f"halteres crashed at {stamp} (pid {os.getpid()}, python {sys.version.split()[0]})\n"
        f"command: halteres {' '.join(argv)}\n\n" + "".join(traceback.format_exception(exc))
    )
    for folder in (crash_dir(), Path(tempfile.gettempdir())):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f"crash-{stamp}-", suffix=".txt", dir=folder)
        except OSError:
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        return Path(name)
    raise OSError("no folder for the crash file could be written")  # pragma: no cover (the temp folder is)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    A usage error (unknown option, bad value) and bad input ('halteres.errors', 'OSError', both
    caught by each command's 'handled') are one 'error:' line and code 2. Anything else is a bug
    of ours: one 'error:' line naming the crash file that holds the traceback, and code 1.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        result = app(args=args, prog_name="halteres", standalone_mode=False)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    except KeyboardInterrupt:  # typer turns Ctrl-C inside a command into exit code 130 itself
        error("interrupted")
        return EXIT_INTERRUPTED
    except typer.Abort:  # end of input at a prompt
        error("aborted")
        return 1
    except MemoryError:
        error("out of memory: the input or the options ask for more than this machine has")
        return 2
    except Exception as exc:
        # The parser's errors (click's, or the copy vendored by recent typer) carry these two.
        message, code = getattr(exc, "format_message", None), getattr(exc, "exit_code", None)
        if not (callable(message) and isinstance(code, int)):
            return _crashed(exc, args)
        text = str(message())
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `halteres`: the help, not an error
            console.print(text, markup=False, highlight=False)
            return 0
        err_console.print(f"error: {' '.join(text.split())}", markup=False, highlight=False, soft_wrap=True)
        return code
    return result if isinstance(result, int) else 0


def _crashed(exc: Exception, args: list[str]) -> int:
    what = f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:300]
    try:
        where = f"the traceback is in {write_crash(exc, args)}"
    except OSError as why:
        where = f"no crash file could be written ({why})"
    error(f"halteres failed unexpectedly ({what}); this is a bug in halteres: {where}")
    return EXIT_BUG


def run(argv: list[str] | None = None) -> int:
    """Console-script entry point ('halteres = "halteres.cli:run"'): the exit code of :func:`main`."""
    return main(argv)
