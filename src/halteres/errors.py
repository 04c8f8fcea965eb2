"""Error types. Every one is a ``ValueError`` whose message names the argument and the value."""

from __future__ import annotations

__all__ = [
    "EmptyRecordingError",
    "FormatError",
    "HalteresError",
    "MethodError",
    "NonFiniteError",
    "RangeError",
    "ResourceError",
    "ShapeError",
    "TimestampError",
]


class HalteresError(ValueError):
    """Base class of every error halteres raises on bad input."""


class ShapeError(HalteresError):
    """An array has the wrong number of dimensions or disagrees in size with another."""


class NonFiniteError(HalteresError):
    """An array holds NaN or infinity, or a number that must be finite is not."""


class RangeError(HalteresError):
    """A number lies outside its allowed range: a negative duration, a zero frequency, an angle
    past its limit, a path that leaves its scene."""


class ResourceError(HalteresError):
    """A request or an input would need more memory than is available; refused before allocating."""


class TimestampError(HalteresError):
    """Timestamps go backwards, repeat, wrap, or do not cover the times asked for."""


class EmptyRecordingError(HalteresError):
    """A recording has no frames or no gyro samples, or too few for the operation."""


class MethodError(HalteresError):
    """An unknown method, reference or other choice was named, or options that do not go together."""


class FormatError(HalteresError):
    """A file is truncated, foreign, or of an unsupported schema version."""


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices``; raise :class:`MethodError` otherwise."""
    if not isinstance(value, str) or value not in choices:
        raise MethodError(f"{name} must be one of {', '.join(map(repr, choices))}; got {value!r}")
    return value
