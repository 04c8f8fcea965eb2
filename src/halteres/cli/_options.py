"""How the commands read their option values: the library's choice tuples as choices, and the
comma-separated number lists. A bad value is one ``error:`` line and exit code 2 (see ``cli.main``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import typer

from ..errors import NonFiniteError, ShapeError


def choice_option(values: tuple[str, ...], text: str) -> Any:
    """A typer option that takes one of the library's ``values`` (its own choice tuple), listed in the help."""
    return typer.Option(parser=choice(values), metavar="CHOICE", help=f"{text} One of: {', '.join(values)}.")


def choice(values: tuple[str, ...]) -> Callable[[str], str]:
    """A typer ``parser`` accepting exactly the library's ``values`` (its choice tuple)."""

    def parse(text: str) -> str:
        if text not in values:
            raise typer.BadParameter(f"must be one of {', '.join(map(repr, values))}; got {text!r}")
        return text

    return parse


def numbers(text: str, n: int, option: str, form: str) -> tuple[float, ...]:
    """``n`` comma-separated finite numbers given to ``option`` (``form`` names them, e.g. 'H,V').

    Parsed in the command (typer would read a tuple option as ``n`` separate words); a bad value
    raises :class:`ShapeError`, which the ``handled`` decorator turns into one ``error:`` line and exit code 2.
    """
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ShapeError(f"{option} must be {n} comma-separated numbers {form}; got {text!r}") from None
    if len(v) != n:
        raise ShapeError(f"{option} must be {n} comma-separated numbers {form}; got {len(v)} in {text!r}")
    if not all(math.isfinite(x) for x in v):
        raise NonFiniteError(f"{option} must be finite numbers {form}; got {text!r}")
    return v


def fov_pair(text: str | None, option: str = "--fov") -> tuple[float, float] | None:
    """``H,V`` in degrees, each in (0, 180); None stays None."""
    if text is None:
        return None
    h, v = numbers(text, 2, option, "H,V (degrees)")
    if not (0 < h < 180 and 0 < v < 180):
        raise ShapeError(f"{option} H,V must each lie in (0, 180) degrees; got {text!r}")
    return h, v


def bias_triple(text: str | None, option: str = "--gyro-bias") -> tuple[float, float, float] | None:
    """``WX,WY,WZ`` in rad/s; None stays None."""
    if text is None:
        return None
    x, y, z = numbers(text, 3, option, "WX,WY,WZ (rad/s)")
    return x, y, z


def finite_float(text: str) -> float:
    """A typer ``parser`` of one finite number."""
    try:
        v = float(text)
    except ValueError:
        raise typer.BadParameter(f"must be a number; got {text!r}") from None
    if not math.isfinite(v):
        raise typer.BadParameter(f"must be a finite number; got {text!r}")
    return v
