"""The controller: balance steering from the left and right flow, and looming-triggered saccades.

Two cues come from each frame pair's left and right horizontal image motion ``w_l, w_r`` (rad/s,
positive rightward, :mod:`halteres.avoid.cues`), over half the field of view ``F / 2``:

- expansion ``eta = (w_r - w_l) / (F / 2)``, 1/s: for a wall straight ahead at distance ``d``
  approached at speed ``v``, the mean bearing of a half is ``F / 4`` and its bearing rate
  ``(v / d) F / 4``, so ``eta = v / d``: the inverse time to contact;
- balance ``beta = (w_r + w_l) / (F / 2)``, 1/s: positive when the right half moves faster than
  the left, i.e. the right side is nearer.

Each half's own inverse time to contact (its bearing rate over its mean bearing ``F / 4``) is
``w_r / (F / 4) = eta + beta`` on the right and ``-w_l / (F / 4) = eta - beta`` on the left.

Both cues pass a first-order low-pass (``filter_tau_s``). While cruising the robot turns at
``balance_gain * beta`` (away from the nearer side: a positive rate turns left). A looming
detection fires when the filtered looming score ``eta + side_weight * |beta|`` (an inverse time to
contact: the whole field's at ``side_weight = 0``, the nearer half's at 1, so that an obstacle in
one half or a wall approached obliquely also counts) exceeds ``loom_threshold_inv_s``. The robot
then makes a saccade away from the nearer side (left when ``beta >= 0``): at full turn rate and
``saccade_speed_frac`` of its forward speed (0 turns in place), by ``saccade_deg`` when one half
looms alone plus up to ``saccade_extra_deg`` more as both halves loom alike (the share is
``1 - min(|beta| / eta, 1)``: a wall dead ahead gets the whole extra turn). A detection within
``memory_s`` of the end of the last saccade's refractory time turns the same way again, so that a corner or a row
of boxes is left by going on round rather than by turning back and forth. During the saccade
and for ``refractory_s`` after it the flow is ignored (the turn's flow leaves the pipeline);
the filters then restart as the running mean of the pairs seen since (until the low-pass's own
weight is larger), and no detection fires before ``MIN_PAIRS`` pairs have been seen, so that one
noisy pair cannot chain saccades. Ignoring flow during saccades keeps the robot's own turn out of
both arms alike; outside saccades, the balance loop's own turn is in the raw flow
(``+2 w / (F / 2)`` in ``beta``), which is what derotation removes.

The flow's gain (the thesis's ``s_u``, here the contrast normalisation's pixels per frame times
the pixel's angle and the frame rate) enters only through ``loom_threshold_inv_s / s_u`` and
``s_u * balance_gain``; the vector holds those two, so tuning them is tuning the flow's gain.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..errors import FormatError, ShapeError

__all__ = ["DEFAULT_GAINS", "GAIN_BOUNDS", "MIN_PAIRS", "Command", "Controller", "Gains"]

FloatArray = NDArray[np.float64]
MIN_PAIRS = 3  # pairs the filters must see after a restart before a detection may fire


@dataclass(frozen=True)
class Gains:
    """Every gain of the controller (see the module docstring).

    Attributes
    ----------
    loom_threshold_inv_s : float
        Filtered looming score (1/s, an inverse time to contact) that fires a detection.
    side_weight : float
        Weight of ``|beta|`` in the looming score (0: the whole field's expansion; 1: the nearer half's).
    balance_gain : float
        Turn rate (rad/s) per unit of filtered balance (1/s): dimensionless.
    filter_tau_s : float
        Time constant of the cues' low-pass, s.
    saccade_deg : float
        Turn of a saccade when one half looms alone, deg.
    saccade_extra_deg : float
        Added to the turn as both halves loom alike, deg.
    saccade_speed_frac : float
        Forward speed during a saccade, as a fraction of the cruise speed (0: turn in place).
    refractory_s : float
        Time after a saccade during which flow is still ignored, s.
    memory_s : float
        A detection this soon after the last saccade's refractory time turns the same way as it, s.
    """

    loom_threshold_inv_s: float = 0.2
    side_weight: float = 0.5
    balance_gain: float = 0.15
    filter_tau_s: float = 0.2
    saccade_deg: float = 60.0
    saccade_extra_deg: float = 60.0
    saccade_speed_frac: float = 0.0
    refractory_s: float = 0.12
    memory_s: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise ShapeError(f"Gains.{f.name} must be a finite number; got {v!r}")
            lo, hi = GAIN_BOUNDS[f.name]
            if not lo <= v <= hi:
                raise ShapeError(f"Gains.{f.name} must lie in [{lo}, {hi}]; got {v!r}")

    def vector(self) -> FloatArray:
        """The gains as a vector, in the order of the fields."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=float)

    @classmethod
    def from_vector(cls, theta: FloatArray, *, clip: bool = False) -> Gains:
        """Gains from a vector in field order; ``clip`` moves each into its bounds first."""
        t = np.asarray(theta, dtype=float).ravel()
        names = [f.name for f in fields(cls)]
        if t.shape != (len(names),):
            raise ShapeError(f"theta must have {len(names)} values ({', '.join(names)}); got shape {t.shape}")
        if clip:
            t = np.array([np.clip(v, *GAIN_BOUNDS[n]) for v, n in zip(t, names, strict=True)])
        return cls(**{n: float(v) for n, v in zip(names, t, strict=True)})

    def save(self, path: str | Path, *, meta: dict[str, object] | None = None) -> None:
        """Write the gains as JSON (``{"schema": "halteres.avoid.gains", "version": 1, "gains": ...}``)."""
        doc = {"schema": "halteres.avoid.gains", "version": 1, "gains": asdict(self), "meta": meta or {}}
        p = Path(path)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=2) + "\n")
        tmp.replace(p)

    @classmethod
    def load(cls, path: str | Path) -> Gains:
        """Read gains written by :meth:`save`."""
        try:
            doc = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FormatError(f"cannot read gains from {str(path)!r}: {exc}") from exc
        if not isinstance(doc, dict) or doc.get("schema") != "halteres.avoid.gains" or doc.get("version") != 1:
            raise FormatError(f"{str(path)!r} is not a halteres.avoid.gains version 1 file")
        g = doc.get("gains")
        names = {f.name for f in fields(cls)}
        if not isinstance(g, dict) or set(g) != names:
            raise FormatError(f"{str(path)!r}: gains must name exactly {sorted(names)}; got {g!r}")
        return cls(**{k: float(v) for k, v in g.items()})


GAIN_BOUNDS: dict[str, tuple[float, float]] = {
    "loom_threshold_inv_s": (0.05, 5.0),
    "side_weight": (0.0, 1.0),
    "balance_gain": (0.0, 1.0),
    "filter_tau_s": (0.02, 2.0),
    "saccade_deg": (10.0, 180.0),
    "saccade_extra_deg": (0.0, 180.0),
    "saccade_speed_frac": (0.0, 1.0),
    "refractory_s": (0.0, 2.0),
    "memory_s": (0.0, 10.0),
}
DEFAULT_GAINS = Gains()


class Command(NamedTuple):
    """What the controller decides from one pair: turn rate (rad/s, positive left), forward speed
    as a fraction of the cruise speed, and whether a looming detection fired."""

    turn_rad_s: float
    speed_frac: float
    fired: bool


class Controller:
    """The controller's state machine: cruise, saccade, refractory.

    Parameters
    ----------
    gains : Gains
    half_fov_rad : float
        Half the horizontal field of view, ``W ifov_x / 2``.
    max_turn_rad_s : float
        The platform's turn-rate limit (a saccade turns at it).
    """

    def __init__(self, gains: Gains, *, half_fov_rad: float, max_turn_rad_s: float) -> None:
        self.gains = gains
        self.half_fov_rad = float(half_fov_rad)
        self.max_turn_rad_s = float(max_turn_rad_s)
        self.eta = 0.0
        self.beta = 0.0
        self._busy_until = -np.inf  # saccade and refractory
        self._turn_until = -np.inf
        self._turn = 0.0
        self._seen = 0  # pairs the filters have seen since they (re)started

    def looming(self) -> float:
        """The filtered looming score ``eta + side_weight * |beta|``, 1/s."""
        return self.eta + self.gains.side_weight * abs(self.beta)

    def saccade_deg(self) -> float:
        """The turn a detection would make now: more as both halves loom alike."""
        g = self.gains
        both = 1.0 - min(abs(self.beta) / self.eta, 1.0) if self.eta > 0 else 0.0
        return g.saccade_deg + g.saccade_extra_deg * both

    def step(self, t_s: float, w_left: float, w_right: float, dt_s: float) -> Command:
        """One frame pair seen at ``t_s``: the command (see :class:`Command`)."""
        g = self.gains
        if t_s < self._turn_until:
            return Command(self._turn, g.saccade_speed_frac, False)
        if t_s < self._busy_until:
            return Command(0.0, 1.0, False)
        if np.isfinite(w_left) and np.isfinite(w_right):
            self._seen += 1
            a = max(1.0 / self._seen, 1.0 - float(np.exp(-dt_s / g.filter_tau_s)))
            self.eta += a * ((w_right - w_left) / self.half_fov_rad - self.eta)
            self.beta += a * ((w_right + w_left) / self.half_fov_rad - self.beta)
        if self._seen >= MIN_PAIRS and self.looming() > g.loom_threshold_inv_s:
            direction = 1.0 if self.beta >= 0 else -1.0
            if t_s < self._busy_until + g.memory_s and self._turn != 0.0:
                direction = float(np.sign(self._turn))
            self._turn = direction * self.max_turn_rad_s
            self._turn_until = t_s + np.deg2rad(self.saccade_deg()) / self.max_turn_rad_s
            self._busy_until = self._turn_until + g.refractory_s
            self._seen = 0
            return Command(self._turn, g.saccade_speed_frac, True)
        return Command(g.balance_gain * self.beta, 1.0, False)
