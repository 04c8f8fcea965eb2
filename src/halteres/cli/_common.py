"""What every command module shares for talking to the terminal: the consoles, the bad-input
handler, progress spinners and bars, one-line messages, and the library's warnings as lines."""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from ..errors import HalteresError

PIPE_WIDTH = 120  # columns when the output is a file or a pipe (no terminal to fit; COLUMNS wins)


def _console(*, stderr: bool = False) -> Console:
    c = Console(stderr=stderr)
    if not c.is_terminal and "COLUMNS" not in os.environ:
        c.width = PIPE_WIDTH
    return c


console = _console()
err_console = _console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])


def handled(fn: F) -> F:
    """Bad input: one clear line on stderr and exit code 2, no traceback."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except (HalteresError, OSError) as exc:
            err_console.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def progress(*, bar: bool = False) -> Progress:
    """A transient progress display on stderr (off when stderr is not a terminal)."""
    columns: list[Any] = [SpinnerColumn(), TextColumn("{task.description}")]
    if bar:
        columns += [BarColumn(), MofNCompleteColumn()]
    columns.append(TimeElapsedColumn())
    return Progress(*columns, console=err_console, transient=True, disable=not err_console.is_terminal)


def say(text: str) -> None:
    """One line on stdout, never wrapped, no markup."""
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def warn(text: str) -> None:
    """One 'warning:' line on stderr, never wrapped."""
    err_console.print(f"warning: {text}", markup=False, highlight=False, soft_wrap=True)


def error(text: str) -> None:
    """One 'error:' line on stderr, never wrapped."""
    err_console.print(f"error: {text}", markup=False, highlight=False, soft_wrap=True)


@contextlib.contextmanager
def warnings_as_lines(what: str) -> Iterator[None]:
    """The library's Python warnings inside the block become 'warning: what: ...' lines (each once)."""
    import warnings

    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield
    finally:
        for text in dict.fromkeys(str(w.message) for w in caught):
            warn(f"{what}: {text}")
