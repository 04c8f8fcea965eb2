"""The controller: balance steering from the left and right flow, and looming-triggered saccades.

Two cues come from each frame pair's left and right horizontal image motion ``w_l, w_r`` (rad/s,
positive rightward, :mod:`halteres.avoid.cues`), over half the field of view ``F / 2``:

- expansion ``eta = (w_r - w_l) / (F / 2)``, 1/s: for a wall straight ahead at distance ``d``
  approached at speed ``v``, the mean bearing of a half is ``F / 4`` and its bearing rate
  ``(v / d) F / 4``, so ``eta = v / d``: the inverse time to contact;
- balance ``beta = (w_r + w_l) / (F / 2)``, 1/s: positive when the right half moves faster than
  the left, i.e. the right side is nearer.

Both pass a first-order low-pass (``filter_tau_s``). While cruising the robot turns at
``balance_gain * beta`` (away from the nearer side: a positive rate turns left). When the filtered
expansion exceeds ``loom_threshold_inv_s`` a looming detection fires and the robot makes a
saccade: ``saccade_deg`` at full turn rate away from the nearer side (left when ``beta >= 0``),
flow ignored, then for ``refractory_s`` more while the turn's flow leaves the pipeline; the
filters restart from the first pair after it. Ignoring flow during saccades keeps the robot's own turn out of both arms
alike; outside saccades, the balance loop's own turn is in the raw flow (``+2 w / (F / 2)`` in
``beta``), which is what derotation removes.

The flow's gain (the thesis's ``s_u``, here the contrast normalisation's pixels per frame times
the pixel's angle and the frame rate) enters only through ``loom_threshold_inv_s / s_u`` and
``s_u * balance_gain``; the vector holds those two, so tuning them is tuning the flow's gain.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import FormatError, ShapeError

__all__ = ["DEFAULT_GAINS", "GAIN_BOUNDS", "Controller", "Gains"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Gains:
    """Every gain of the controller (see the module docstring).

    Attributes
    ----------
    loom_threshold_inv_s : float
        Filtered expansion (1/s, an inverse time to contact) that fires a detection.
    balance_gain : float
        Turn rate (rad/s) per unit of filtered balance (1/s): dimensionless.
    filter_tau_s : float
        Time constant of the cues' low-pass, s.
    saccade_deg : float
        Turn of a saccade, deg.
    refractory_s : float
        Time after a saccade during which flow is still ignored, s.
    """

    loom_threshold_inv_s: float = 0.2
    balance_gain: float = 0.15
    filter_tau_s: float = 0.2
    saccade_deg: float = 120.0
    refractory_s: float = 0.12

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
    "balance_gain": (0.0, 1.0),
    "filter_tau_s": (0.02, 2.0),
    "saccade_deg": (10.0, 180.0),
    "refractory_s": (0.0, 2.0),
}
DEFAULT_GAINS = Gains()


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
        self._fresh = True  # the filters start from the first pair they see

    def step(self, t_s: float, w_left: float, w_right: float, dt_s: float) -> tuple[float, bool]:
        """One frame pair seen at ``t_s``: the turn command (rad/s) and whether looming fired."""
        g = self.gains
        if t_s < self._turn_until:
            return self._turn, False
        if t_s < self._busy_until:
            return 0.0, False
        if np.isfinite(w_left) and np.isfinite(w_right):
            a = 1.0 if self._fresh else 1.0 - float(np.exp(-dt_s / g.filter_tau_s))
            self.eta += a * ((w_right - w_left) / self.half_fov_rad - self.eta)
            self.beta += a * ((w_right + w_left) / self.half_fov_rad - self.beta)
            self._fresh = False
        if self.eta > g.loom_threshold_inv_s:
            direction = 1.0 if self.beta >= 0 else -1.0
            self._turn = direction * self.max_turn_rad_s
            self._turn_until = t_s + np.deg2rad(g.saccade_deg) / self.max_turn_rad_s
            self._busy_until = self._turn_until + g.refractory_s
            self._fresh = True
            return self._turn, True
        return g.balance_gain * self.beta, False
