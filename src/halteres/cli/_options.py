"""How every command reads and checks its option values, with one set of rules: the library's
choice tuples as choices, lists of numbers as one comma-separated word ('--fov H,V'), numbers in
range (:func:`positive`, :func:`non_negative`, :func:`finite`, :func:`at_least`, :func:`in_range`)
and outputs that are not folders. All are typer callbacks or parsers, so a bad value is the
option's usage error (one 'error:' line naming the option and the value, exit code 2) while the
command line is read, before any work."""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from ..errors import HalteresError, NonFiniteError, ShapeError


def choice_option(values: tuple[str, ...], text: str) -> Any:
    """A typer option that takes one of the library's 'values' (its own choice tuple), listed in the help."""
    return typer.Option(parser=choice(values), metavar="CHOICE", help=f"{text} One of: {', '.join(values)}.")


def choice(values: tuple[str, ...]) -> Callable[[str], str]:
    """A typer 'parser' accepting exactly the library's 'values' (its choice tuple)."""

    def parse(text: str) -> str:
        if text not in values:
            raise typer.BadParameter(f"must be one of {', '.join(map(repr, values))}; got {text!r}")
        return text

    return parse


def numbers(text: str, n: int, form: str) -> tuple[float, ...]:
    """'n' comma-separated finite numbers ('form' names them, e.g. 'H,V (degrees)').

    One word, not 'n' (typer would read a tuple option as 'n' separate words); a bad value
    raises :class:`ShapeError`, which :func:`comma_list` turns into the option's usage error.
    """
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ShapeError(f"must be {n} comma-separated numbers {form}; got {text!r}") from None
    if len(v) != n:
        raise ShapeError(f"must be {n} comma-separated numbers {form}; got {len(v)} in {text!r}")
    if not all(math.isfinite(x) for x in v):
        raise NonFiniteError(f"must be finite numbers {form}; got {text!r}")
    return v


# The narrowest field of view taken: a 3 m lens on a 5 mm sensor. Narrower is a telescope, whose
# pixel angle (under 2e-5 rad on 100 pixels) a MEMS gyro's noise over one frame would swamp.
MIN_FOV_DEG = 0.1


def fov_pair(text: str | None) -> tuple[float, float] | None:
    """'H,V' in degrees, each in [MIN_FOV_DEG, 180); None stays None."""
    if text is None:
        return None
    h, v = numbers(text, 2, "H,V (degrees)")
    if not (MIN_FOV_DEG <= h < 180 and MIN_FOV_DEG <= v < 180):
        raise ShapeError(f"H,V must each lie in [{MIN_FOV_DEG:g}, 180) degrees; got {text!r}")
    return h, v


def bias_triple(text: str | None) -> tuple[float, float, float] | None:
    """'WX,WY,WZ' in rad/s; None stays None."""
    if text is None:
        return None
    x, y, z = numbers(text, 3, "WX,WY,WZ (rad/s)")
    return x, y, z


def intrinsics(text: str | None) -> tuple[float, float, float, float] | None:
    """'fx,fy,cx,cy' in pixels, focal lengths positive; None stays None."""
    if text is None:
        return None
    fx, fy, cx, cy = numbers(text, 4, "fx,fy,cx,cy (pixels)")
    if not (fx > 0 and fy > 0):
        raise ShapeError(f"the focal lengths fx, fy must be positive; got {text!r}")
    return fx, fy, cx, cy


def still_pair(text: str | None) -> tuple[float, float] | None:
    """'START,STOP' in s; None stays None."""
    if text is None:
        return None
    a, b = numbers(text, 2, "START,STOP (s)")
    if not a < b:
        raise ShapeError(f"START must come before STOP; got {text!r}")
    return a, b


def offsets_triple(text: str | None) -> tuple[float, float, float] | None:
    """'X,Y,Z' gyro offsets in LSB; None stays None."""
    if text is None:
        return None
    x, y, z = numbers(text, 3, "X,Y,Z (LSB)")
    return x, y, z


def crop_box(text: str | None) -> tuple[int, int, int, int] | None:
    """'X0,Y0,W,H' in stored pixels: whole numbers, the corner at least 0, the size at least 1."""
    if text is None:
        return None
    v = numbers(text, 4, "X0,Y0,W,H (pixels)")
    if not all(x == int(x) for x in v) or min(v[:2]) < 0 or min(v[2:]) < 1:
        raise ShapeError(f"X0,Y0 must be whole numbers >= 0 and W,H whole numbers >= 1; got {text!r}")
    x0, y0, w, h = (int(x) for x in v)
    return x0, y0, w, h


def comma_list(parse: Callable[[str | None], Any]) -> Callable[[str | None], str | None]:
    """A typer 'callback' that checks a comma-separated option with 'parse' (one of the above)
    while the command line is read, before any work: a bad value is the option's usage error."""

    def check(value: str | None) -> str | None:
        try:
            parse(value)
        except HalteresError as exc:  # ShapeError, NonFiniteError
            raise typer.BadParameter(str(exc)) from None
        return value

    return check


def fov_option(text: str) -> Any:
    """The '--fov H,V' option (full field of view in degrees, horizontal and vertical), one word as
    every command spells it ('--K', '--gyro-bias' and '--axis-map' too); read with :func:`fov_pair`."""
    return typer.Option("--fov", metavar="H,V", callback=comma_list(fov_pair), help=f"{text} One word H,V, e.g. 60,40.")


def bias_option(text: str) -> Any:
    """The '--gyro-bias WX,WY,WZ' option in rad/s; read with :func:`bias_triple`."""
    return typer.Option("--gyro-bias", metavar="WX,WY,WZ", callback=comma_list(bias_triple), help=text)


# --- one set of rules for every command's numbers and outputs (typer callbacks) ----------------


def rule(
    what: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> Callable[[Any], Any]:
    """A typer 'callback' that refuses a value (or any element of a tuple value) that is not
    finite or lies outside 'low .. high' (open ends excluded): click's error then names the
    option, and 'what' says the rule (e.g. "positive"), with the value given. None passes."""

    def inside(x: float) -> bool:
        return (low is None or (x > low if low_open else x >= low)) and (
            high is None or (x < high if high_open else x <= high)
        )

    def check(value: Any) -> Any:
        if value is None:
            return None
        for x in value if isinstance(value, tuple) else (value,):
            if not math.isfinite(x):
                raise typer.BadParameter(f"must be a finite number; got {x!r}")
            if not inside(x):
                raise typer.BadParameter(f"must be {what}; got {x!r}")
        return value

    return check


finite = rule("finite")
positive = rule("positive (> 0)", low=0, low_open=True)
non_negative = rule("at least 0", low=0)


def at_least(n: float) -> Callable[[Any], Any]:
    return rule(f"at least {n:g}", low=n)


def in_range(low: float, high: float, *, low_open: bool = False, high_open: bool = False) -> Callable[[Any], Any]:
    lo, hi = ("(" if low_open else "[") + f"{low:g}", f"{high:g}" + (")" if high_open else "]")
    return rule(f"in {lo}, {hi}", low=low, high=high, low_open=low_open, high_open=high_open)


def output_file(value: Path | None) -> Path | None:
    """A typer 'callback' for an output file: refused before any work when it is a folder, or
    when the folder it would go in does not exist (the write at the end would fail)."""
    if value is None:
        return None
    if value.is_dir():
        raise typer.BadParameter(f"{str(value)!r} is a folder; give the file to write")
    parent = value.parent if str(value.parent) else Path(".")
    if not parent.is_dir():
        raise typer.BadParameter(f"the folder {str(parent)!r} of {str(value)!r} does not exist")
    return value


def output_folder(value: Path | None) -> Path | None:
    """A typer 'callback' for an output folder (created if missing): refused before any work when it is a file."""
    if value is not None and value.exists() and not value.is_dir():
        raise typer.BadParameter(f"{str(value)!r} is a file; give a folder")
    return value


def out_option(text: str) -> Any:
    """The '-o/--out' option of a command that writes one file (checked by :func:`output_file`)."""
    return typer.Option("-o", "--out", callback=output_file, help=text)


def grouped_options(
    name: str, options: dict[str, tuple[Any, Any]], build: Callable[..., Any]
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """A decorator that gives a command the 'options' (parameter name: (annotation, default)),
    declared once for every command that takes them; the command receives 'build(**values)' as
    its keyword-only parameter 'name' instead (its own signature names 'name', typer never sees it)."""

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        sig = inspect.signature(fn, eval_str=True)
        own = [p for p in sig.parameters.values() if p.name != name]
        shared = [
            inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=d, annotation=a)
            for n, (a, d) in options.items()
        ]

        @functools.wraps(fn)
        def command(*args: Any, **kw: Any) -> Any:
            values = {n: kw.pop(n) for n in options}
            return fn(*args, **kw, **{name: build(**values)})

        command.__signature__ = sig.replace(parameters=[*own, *shared])  # type: ignore[attr-defined]
        return command

    return decorate
