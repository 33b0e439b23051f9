"""What a design tolerates that the rigid model leaves out: its robustness card.

Per inertia, from the linearised loop of :mod:`frictune.model.frequency` (continuous, or
the sampled loop exactly with the hold and the drive's delay):

- the rigid axis's sensitivity peak ``Ms`` and its gain, phase and delay margins;
- a **first resonance** swept from half the loop's gain crossover up to the Nyquist
  frequency (a continuous design: ten crossovers) at a stated damping, load/motor inertia
  ratio and encoder place (:class:`~frictune.model.resonance.Resonance`): the ranges of
  resonance frequency in which ``Ms`` exceeds the spec (ends found by root finding on
  ``Ms(f) - spec``), the worst ``Ms`` and where;
- the **extra delay** it tolerates: for a drive the largest number of whole samples added
  to its computation delay with the loop still stable, and with ``Ms`` still within the
  spec; continuously, the delay margin in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model.frequency import frequency_grid, margins, transfer_functions, two_mass_state_space, viscous
from ..model.resonance import Resonance
from ..model.sampling import Sampling

__all__ = ["RobustnessCard", "InertiaCard", "robustness_card"]

#: resonance frequencies of the sweep (geometric), before the ends are refined
_SWEEP = 48
#: frequencies of each sensitivity sweep inside the resonance sweep
_POINTS = 3000
#: extra samples of delay looked at
_MAX_EXTRA = 10


@dataclass(frozen=True)
class InertiaCard:
    """The card at one inertia (frequencies in Hz, delays in samples or seconds)."""

    J: float
    rigid: dict
    ranges: list  # [[f_lo, f_hi], ...] Hz where Ms > spec
    worst_ms: float
    worst_hz: float
    extra_delay_stable: int | None  # samples (None: continuous)
    extra_delay_within_spec: int | None

    def to_dict(self) -> dict:
        return {"J": self.J, "rigid": self.rigid, "resonance_ranges_hz": self.ranges, "worst_ms": self.worst_ms,
                "worst_resonance_hz": self.worst_hz, "extra_delay_stable": self.extra_delay_stable,
                "extra_delay_within_spec": self.extra_delay_within_spec}

    def line(self, spec: float) -> str:
        r = self.rigid
        where = ", ".join(f"{a:.3g}-{b:.3g} Hz" for a, b in self.ranges) or "none"
        worst = "unstable" if not math.isfinite(self.worst_ms) else f"{self.worst_ms:.3g}"
        if self.extra_delay_stable is None:
            delay = f"delay margin {1e3 * r['delay_margin']:.3g} ms"
        else:
            delay = (f"+{self.extra_delay_stable} samples of delay stable, +{self.extra_delay_within_spec} within "
                     f"Ms {spec:g}")
        return (f"J={self.J:.4g}: rigid Ms {r['ms']:.3g}, GM {r['gain_margin']:.3g}, PM {r['phase_margin']:.3g} deg; "
                f"resonance with Ms > {spec:g}: {where} (worst {worst} at {self.worst_hz:.3g} Hz); {delay}")


@dataclass(frozen=True)
class RobustnessCard:
    """A design's robustness card (:func:`robustness_card`)."""

    spec: float
    damping: float
    ratio: float
    encoder: str
    sweep_hz: tuple
    sampling: Sampling | None
    inertias: list = field(default_factory=list)
    #: the moves under LuGre presliding, one entry per level (:func:`frictune.tune.verify.
    #: presliding_verdicts`): counts, displacement [rad], scenarios, failed, slowest settling [s]
    presliding: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"max_sensitivity": self.spec, "resonance_sweep": {"damping": self.damping, "ratio": self.ratio,
                                                                "encoder": self.encoder, "from_hz": self.sweep_hz[0],
                                                                "to_hz": self.sweep_hz[1]},
                "loop": "sampled" if self.sampling is not None else "continuous",
                "inertias": [c.to_dict() for c in self.inertias], "presliding": list(self.presliding)}

    def presliding_text(self) -> str:
        """``"presliding 1 count: 40 moves pass (slowest 0.32 s); ..."`` (empty without levels)."""
        out = []
        for p in self.presliding:
            if not p["failed"]:
                verdict = f"{p['scenarios']} moves pass (slowest {p['slowest']:.3g} s)"
            else:
                verdict = f"{p['failed']} of {p['scenarios']} moves fail ({p.get('why') or 'see the report'})"
            out.append(f"{p['counts']:g} count{'s' if p['counts'] != 1 else ''}: {verdict}")
        return ("LuGre presliding " + "; ".join(out)) if out else ""

    def summary(self) -> str:
        """One line: the union over the inertias of the resonance ranges, the worst Ms and
        where, and the worst delay tolerance."""
        bad = [c for c in self.inertias if c.ranges]
        if bad:
            union = []
            for a, b in sorted(r for c in bad for r in c.ranges):
                if union and a <= union[-1][1]:
                    union[-1][1] = max(union[-1][1], b)
                else:
                    union.append([a, b])
            w = max(bad, key=lambda c: c.worst_ms)
            res = (" or ".join(f"{a:.3g}-{b:.3g} Hz" for a, b in union) + f": a resonance there raises Ms above "
                   f"{self.spec:g} (J " + ", ".join(f"{c.J:.4g}" for c in bad) +
                   f"; worst {f'{w.worst_ms:.3g}' if math.isfinite(w.worst_ms) else 'unstable'} at "
                   f"{w.worst_hz:.3g} Hz, J {w.J:.4g})")
        else:
            res = f"no resonance from {self.sweep_hz[0]:.3g} to {self.sweep_hz[1]:.3g} Hz raises Ms above {self.spec:g}"
        if self.sampling is not None:
            d = min(c.extra_delay_within_spec for c in self.inertias)
            dl = f"{d} more samples of delay keep Ms within {self.spec:g}"
        else:
            d = min(c.rigid["delay_margin"] for c in self.inertias)
            dl = f"delay margin {1e3 * d:.3g} ms"
        pre = self.presliding_text()
        return f"robustness (zeta {self.damping:g}, load/motor {self.ratio:g}): {res}; {dl}" + (f"; {pre}" if pre else "")

    def __str__(self) -> str:
        head = (f"robustness card, {'sampled' if self.sampling is not None else 'continuous'} linear loop; resonance "
                f"swept {self.sweep_hz[0]:.3g}-{self.sweep_hz[1]:.3g} Hz at zeta {self.damping:g}, load/motor "
                f"inertia {self.ratio:g}, encoder on the {self.encoder}")
        pre = self.presliding_text()
        return "\n".join([head] + ["  " + c.line(self.spec) for c in self.inertias] + ([f"  {pre}"] if pre else []))

    def __repr__(self) -> str:
        return f"RobustnessCard({len(self.inertias)} inertias, Ms spec {self.spec:g})"


class _Loop:
    """One design at one inertia as polynomials: ``K = nK/dK`` (python-control, once) and
    the axis ``nP/dP`` of each resonance (scipy's ``ss2tf`` of the held state space), so
    that a resonance sweep costs a polynomial root finding and a vectorised evaluation
    per point (:func:`~frictune.model.frequency.peak_sensitivity` checks it in the tests)."""

    def __init__(self, scheme, plant, sampling):
        K, P = transfer_functions(scheme, plant, sampling)
        self.K, self.P = K, P  # the rigid loop K P: the extra-delay count's
        self.nK, self.dK = np.asarray(K.num[0][0], float), np.asarray(K.den[0][0], float)
        self.plant, self.sampling = plant, sampling
        w = frequency_grid(sampling, _POINTS, None)
        self.x = 1j * w if sampling is None else np.exp(1j * w * sampling.Ts)
        self.KK = np.polyval(self.nK, self.x) / np.polyval(self.dK, self.x)

    def ms(self, resonance: Resonance) -> float:
        from scipy.signal import ss2tf

        A, b, c = two_mass_state_space(float(self.plant.J), viscous(self.plant.friction), self.sampling, resonance)
        nP, dP = ss2tf(A, b[:, None], c[None, :], np.zeros((1, 1)))
        nP = _trim(nP[0])
        char = np.polyadd(np.polymul(self.nK, nP), np.polymul(self.dK, dP))
        r = np.roots(char)
        if (np.any(r.real >= 0) if self.sampling is None else np.any(np.abs(r) >= 1)):
            return math.inf
        L = self.KK * np.polyval(nP, self.x) / np.polyval(dP, self.x)
        return float(np.max(np.abs(1.0 / (1.0 + L))))


def _trim(p: np.ndarray) -> np.ndarray:
    """Leading coefficients that are rounding (ss2tf leaves ~1e-16 of the largest) removed."""
    big = np.abs(p).max()
    k = int(np.argmax(np.abs(p) > 1e-12 * big))
    return p[k:]


def _ranges(f, spec: float, grid: np.ndarray) -> list:
    """``(ranges, worst, where)``: the intervals of ``grid`` where ``f > spec`` (their inner
    ends refined by Brent's method on ``log f``, to 1e-4 relative; an unstable loop counts
    as above), the largest ``f`` on the grid and its abscissa."""
    from scipy.optimize import brentq

    vals = np.array([f(x) for x in grid])
    above = vals > spec
    out = []

    def g(lx):
        v = f(math.exp(lx))
        return (min(v, 1e6) if math.isfinite(v) else 1e6) - spec

    i = 0
    while i < grid.size:
        if not above[i]:
            i += 1
            continue
        j = i
        while j + 1 < grid.size and above[j + 1]:
            j += 1
        lo = grid[i] if i == 0 else math.exp(brentq(g, math.log(grid[i - 1]), math.log(grid[i]), xtol=1e-4))
        hi = grid[j] if j == grid.size - 1 else math.exp(brentq(g, math.log(grid[j]), math.log(grid[j + 1]),
                                                                  xtol=1e-4))
        out.append([lo, hi])
        i = j + 1
    k = int(np.argmax(np.where(np.isfinite(vals), vals, np.inf)))
    return out, float(vals[k]), float(grid[k])


def robustness_card(scheme, plants, sampling: Sampling | None = None, spec: float = 2.0, damping: float = 0.05,
                    ratio: float = 1.0, encoder: str = "motor", sweep_hz: tuple | None = None) -> RobustnessCard:
    """The robustness card of one design over the given plants (one per inertia).

    Parameters
    ----------
    scheme : Scheme
        The design (gains and model parameters set).
    plants : list of Plant
        One rigid plant per inertia of the interval.
    sampling : Sampling, optional
        The drive (its delay is the base of the extra-delay count).
    spec : float
        The sensitivity peak the card measures against (``--max-sensitivity``).
    damping, ratio, encoder
        The swept resonance's damping, load/motor inertia ratio and encoder place.
    sweep_hz : (float, float), optional
        Resonance sweep [Hz] (default: half the lowest gain crossover to the Nyquist
        frequency, or ten times the highest crossover for a continuous design).

    Returns
    -------
    RobustnessCard
    """
    rigid = [margins(scheme, p, sampling) for p in plants]
    if sweep_hz is None:
        wc = [m.crossover for m in rigid if math.isfinite(m.crossover) and m.crossover > 0] or [1.0]
        top = 0.5 / sampling.Ts if sampling is not None else 10 * max(wc) / (2 * math.pi)
        sweep_hz = (0.5 * min(wc) / (2 * math.pi), top * (1 - 1e-6))
    grid = np.geomspace(sweep_hz[0], sweep_hz[1], _SWEEP)
    cards = []
    for p, m in zip(plants, rigid):
        loop = _Loop(scheme, p, sampling)

        def f(hz, loop=loop):
            return loop.ms(Resonance(2 * math.pi * hz, damping, ratio, encoder))

        ranges, worst, where = _ranges(f, spec, grid)
        stable = within = None
        if sampling is not None:
            stable = within = 0
            for k in range(1, _MAX_EXTRA + 1):
                ms = _delayed_ms(loop.K * loop.P, k, sampling)
                if not math.isfinite(ms):
                    break
                stable = k
                if ms <= spec and within == k - 1:
                    within = k
        cards.append(InertiaCard(float(p.J), m.to_dict(), ranges, worst, where, stable, within))
    return RobustnessCard(spec, damping, ratio, encoder, tuple(sweep_hz), sampling, cards)


def _delayed_ms(L, k: int, sampling: Sampling) -> float:
    """``Ms`` of the sampled loop gain ``L`` with ``k`` more samples of delay (``z^-k``;
    inf when python-control's closed loop has a pole on or outside the unit circle)."""
    import control

    Lk = L * control.tf([1.0], [1.0] + [0.0] * k, sampling.Ts)
    if np.any(np.abs(control.feedback(Lk, 1).poles()) >= 1):
        return math.inf
    w = frequency_grid(sampling)
    return float(np.max(np.abs(1.0 / (1.0 + Lk(np.exp(1j * w * sampling.Ts))))))
