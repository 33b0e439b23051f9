"""Exact stability certificate of the linearised closed loop over a whole inertia interval.

The loop is the one :func:`frictune.model.sampling.linear_matrix` builds (no Coulomb/Stribeck
terms, the plant's mean viscous ``B`` kept, a switching compensation dropped) and, for a
drive, its sampled counterpart (:class:`~frictune.model.sampling.SampledController` without
quantisation, plant discretised exactly under the zero-order hold). :func:`certify`
decides whether every pole is stable for *every* inertia ``J`` in ``[Jmin, Jmax]``.

Method (the same exact core for both loops)
--------------------------------------------
* **Polynomial families.** With ``w = 1/J`` the continuous matrix is ``A0 + w A1`` (only
  rows that contain ``J`` vary). Its characteristic polynomial is multilinear in the rows,
  so its coefficients are polynomials in ``w`` of degree at most the number of varying
  rows: they are computed exactly from the matrix entries (every float is a rational),
  by exact characteristic polynomials at a few ``w`` and interpolation, in integer
  arithmetic after one common positive scaling.
* **Guardian map.** A Hurwitz family ``q(lam)`` can only change stability where a root
  crosses the imaginary axis: at ``s = 0`` (``q_0 = 0``), at ``s = +-j omega`` (the Hurwitz
  determinant ``Delta_{n-1} = 0``, Orlando's formula ``prod_{i<j} (s_i + s_j)``) or through
  infinity (``q_n = 0``). Schur stability is mapped onto Hurwitz stability by
  ``z = (1 + s)/(1 - s)``. The guardians' real roots on the interval are counted and
  isolated exactly with Sturm sequences (integer pseudo-remainders; a Bernstein form of
  one strict sign is a shortcut to "no root"); between roots the verdict is constant and
  is decided by an exact Routh test at one rational point per piece. No tolerance enters
  the decision.
* **Sampled loop.** Over one sample the plant ``J v' = tau - B v`` under a held torque is
  ``q+ = q + (Ts - B b1) v + b1 tau``, ``v+ = (1 - B s/Ts) v + (s/Ts) tau`` with
  ``s = Ts^2 w phi1(-x)``, ``b1 = Ts^2 w phi2(-x)``, ``x = B Ts w``,
  ``phi1(-x) = (1 - e^{-x})/x``, ``phi2(-x) = (e^{-x} - 1 + x)/x^2`` (exact ZOH). So the
  closed-loop matrix is exactly affine in ``(s, b1)``; as ``s`` only enters the velocity
  row and ``b1`` the position row, both along the same vector, the characteristic
  polynomial is exactly affine in ``(s, b1)`` (checked). ``J`` moves ``(s, b1)`` along a
  transcendental curve. With ``B = 0`` it is the segment ``Ts^2 w (1, 1/2)``, certified as
  above. With ``B > 0``, on a sub-interval ``[w_a, w_b]`` the curve lies in the trapezoid
  ``s in [s(w_a), s(w_b)]``, ``b1/s in [r(x_a), r(x_b)]`` (``s`` increases with ``w``;
  ``r(x) = phi2/phi1 = 1/(1 - e^{-x}) - 1/x`` increases with ``x``, as
  ``r' = 1/x^2 - 1/(4 sinh^2(x/2)) > 0``), widened by a relative ``1e-12`` (far above the
  float error of evaluating ``s`` and ``r``). The polynomials over a trapezoid form a
  polytope of monic polynomials, which by the Edge Theorem (Bartlett, Hollot and Lin,
  Math. Control Signals Systems 1, 1988) is Schur stable iff its four edges are; each
  edge is a segment, decided exactly as above. A trapezoid
  that fails is split until it passes, an unstable point is found, or the sub-interval is
  narrower than ``1e-9`` relative (then the loop is reported not certified: its margin is
  zero to that precision).

What is certified: every ``J`` of the closed interval, for the matrix entries as the floats
of the scheme's own equations (and of ``SampledController``'s ``phi`` and filter constant)
give them. For a controller with its own ``Jhat`` the split ``A0 + w A1`` is exact (it is
probed at ``J = 1`` and ``1/2``); for one that follows ``J`` it is exact to rounding
(checked at ``J = 1/4``). ``linear_stable = False`` means not certified: ``where`` is then a ``J``
shown unstable by the exact test (the least stable one found), or a point on the stability
boundary. The margin and its ``J`` are found numerically (eigenvalues on a grid, refined).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from fractions import Fraction
from functools import lru_cache

import numpy as np

from ..errors import InputError
from ..model.friction import Friction
from ..model.sampling import SampledController, Sampling, linear_matrix
from ..model.schemes import HeldTorque, Plant, Scheme

__all__ = ["Certificate", "certify", "sampled_matrix"]

#: relative widening of the sampled loop's enclosures (float error of s, r is < 1e-15)
_PAD = Fraction(1, 10**12)
#: a sampled sub-interval narrower than this (relative) that still fails is not certified
_MIN_WIDTH = 1e-9
#: margin-scan grid (geometric in J, ends included)
_GRID = 129


# ---------------------------------------------------------------------------- result
@dataclass(frozen=True)
class Certificate:
    """Verdict of :func:`certify` for one loop.

    Attributes
    ----------
    linear_stable : bool
        Every pole stable for every ``J`` in ``interval`` (decided exactly).
    interval : tuple of float
        ``(Jmin, Jmax)`` [kg m^2/rad].
    loop : {"continuous", "sampled"}
    where : float or None
        A ``J`` where the loop is not stable (the least stable one found); None when certified.
    margin : float
        Smallest stability margin found: continuous ``-max Re(p)/|p|`` over the poles,
        sampled ``1 - max |z|``.
    margin_at : float
        The ``J`` of ``margin``.
    pole : complex
        The least stable pole at ``where`` (or at ``margin_at`` when certified) [1/s, or z].
    crossings : tuple of float
        ``J`` values where the verdict changes inside the interval (continuous: exact roots
        of the guardian polynomial; sampled: located by bisection on the eigenvalues).
    scan : tuple of ndarray
        ``(J, margin)``: the margin on the scan's geometric grid (informative; the verdict
        is the exact test's), for :meth:`plot`.
    """

    linear_stable: bool
    interval: tuple
    loop: str
    where: float | None
    margin: float
    margin_at: float
    pole: complex
    crossings: tuple = ()
    scan: tuple = field(default=(), repr=False, compare=False)

    def plot(self, path=None):
        """The stability margin over the inertia interval (log J): the scan's grid, zero
        (the stability boundary) dashed, the smallest margin marked, the crossings dotted
        red. Saved to ``path`` when given; returns the figure."""
        from ..plotting import finish, subplots

        fig, ax = subplots(figsize=(6.5, 3.2), path=path, constrained_layout=True)
        if self.scan:
            ax.semilogx(*self.scan, "-", lw=1.2, label="margin on the scan grid")
        ax.axhline(0.0, color="k", ls="--", lw=0.8)
        ax.plot([self.margin_at], [self.margin], "o", color="C1", label=f"smallest {self.margin:.3g}")
        for j in self.crossings:
            ax.axvline(j, color="r", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("J [kg m^2]")
        ax.set_ylabel("-max Re p/|p|" if self.loop == "continuous" else "1 - max |z|")
        a, b = self.interval
        ax.set_title(f"{self.loop} linear loop, J in [{a:.4g}, {b:.4g}]: "
                     + ("certified stable" if self.linear_stable else f"NOT stable at J = {self.where:.4g}"), fontsize=9)
        ax.legend(fontsize=8)
        return finish(fig, path)

    def to_dict(self) -> dict:
        """The GAINS.json ``certificate`` entry (contract keys first)."""
        return {"linear_stable": bool(self.linear_stable), "interval": [float(x) for x in self.interval],
                "loop": self.loop, "where": None if self.where is None else float(self.where),
                "margin": float(self.margin), "margin_at": float(self.margin_at),
                "crossings": [float(x) for x in self.crossings]}

    def _pole(self) -> str:
        p = complex(self.pole)
        if self.loop == "sampled":
            d = abs(p) - 1
            mag = f"1 {'+' if d >= 0 else '-'} {abs(d):.2g}" if abs(d) < 1e-4 else f"{abs(p):.6g}"
            return f"pole z = {p.real:.6g}{p.imag:+.6g}j, |z| = {mag}"
        return f"pole {p.real:.4g}{p.imag:+.4g}j 1/s"

    def __repr__(self) -> str:
        a, b = self.interval
        verdict = "stable" if self.linear_stable else f"NOT stable at J={self.where:.4g}"
        return (f"Certificate({self.loop}, J in [{a:.4g}, {b:.4g}]: {verdict}, margin {self.margin:.3g} at "
                f"J={self.margin_at:.4g}, {len(self.crossings)} crossing(s))")

    def to_pandas(self):
        """One row: the verdict, the interval, the margin and where, the least stable pole."""
        import pandas as pd

        p = complex(self.pole)
        return pd.DataFrame([{"loop": self.loop, "linear_stable": bool(self.linear_stable),
                              "J_min": float(self.interval[0]), "J_max": float(self.interval[1]),
                              "where": np.nan if self.where is None else float(self.where),
                              "margin": float(self.margin), "margin_at": float(self.margin_at),
                              "pole_real": p.real, "pole_imag": p.imag,
                              "crossings": ", ".join(f"{j:.6g}" for j in self.crossings)}])

    def report(self) -> str:
        """The verdict in words (what ``str()`` prints)."""
        return str(self)

    def __str__(self) -> str:
        a, b = self.interval
        span = f"[{a:.4g}, {b:.4g}] ({self.loop})"
        if self.linear_stable:
            return (f"linear loop certified stable for all J in {span}; "
                    f"smallest margin {self.margin:.3g} at J = {self.margin_at:.4g} (it covers the unsaturated "
                    "linear loop: the torque limit and the friction nonlinearity are the exact verification's)")
        p = complex(self.pole)
        out = abs(p) > 1 if self.loop == "sampled" else p.real > 0
        how = "unstable" if out else "on the stability boundary"
        text = f"linear loop NOT stable for all J in {span}: {how} at J = {self.where:.4g} ({self._pole()})"
        if self.crossings:
            text += "; stability changes at J = " + ", ".join(f"{j:.6g}" for j in self.crossings)
        return text


# ---------------------------------------------------------------------------- public API
def certify(scheme: Scheme, friction: Friction, interval, sampling: Sampling | None = None) -> Certificate:
    """Certify that the linearised loop is stable for every inertia in ``interval``.

    Parameters
    ----------
    scheme : Scheme
        Controller with numeric gains and its own model (``Jhat``, ``bhat``), as
        ``TuneProblem.make_scheme(gains)`` returns it. A scheme without ``Jhat`` follows
        the plant's ``J`` (continuous loop only).
    friction : Friction
        The plant's friction; only its viscous ``B`` (mean of both directions) enters.
    interval : (float, float)
        ``(Jmin, Jmax)``, ``0 < Jmin <= Jmax``.
    sampling : Sampling, optional
        None: the continuous loop. Otherwise the drive's discrete loop (Schur test) with
        its delay, velocity filter and observer discretisation; quantisation is ignored.

    Returns
    -------
    Certificate
        See the module docstring for exactly what is certified.
    """
    lo, hi = _check(scheme, friction, interval, sampling)
    family = _Continuous(scheme, friction) if sampling is None else _Sampled(scheme, friction, sampling)
    return family.certify(lo, hi)


def sampled_matrix(scheme: Scheme, friction: Friction, J, sampling: Sampling) -> np.ndarray:
    """Matrix ``M`` of the drive's linear loop ``X[k+1] = M X[k]`` at inertia ``J``.

    The state is ``(q, v, c..., q_prev[, v_f][, pending...])``: plant position and velocity
    at the sample, controller state, last encoder reading, filtered velocity (with a
    filter) and the torques waiting out the delay (one per sample of delay). ``J`` may be an array (one matrix
    per entry, stacked on the first axis).
    """
    _check(scheme, friction, (np.min(J), np.max(J)), sampling)
    if sampling is None:
        raise InputError("sampled_matrix needs the drive's Sampling")
    return _Sampled(scheme, friction, sampling).matrix(np.asarray(J, float))


def _check(scheme, friction, interval, sampling) -> tuple[float, float]:
    if not isinstance(scheme, Scheme):
        raise InputError(f"certify needs a control scheme (frictune.model.schemes), not {type(scheme).__name__}")
    for k, v in scheme.gains().items():
        if not (np.ndim(v) == 0 and isinstance(v, (int, float, np.number))):
            raise InputError(f"certify needs numeric gains: {k}={v!r}")
    if not isinstance(friction, Friction):
        raise InputError("certify needs the plant's Friction model (its viscous B enters the linear loop)")
    if sampling is not None and not isinstance(sampling, Sampling):
        raise InputError("sampling must be a frictune.model.sampling.Sampling (or None for the continuous loop)")
    try:
        lo, hi = (float(x) for x in interval)
    except (TypeError, ValueError):
        raise InputError(f"inertia interval {interval!r} must be two numbers (Jmin, Jmax)") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise InputError(f"inertia interval ({lo:g}, {hi:g}) must satisfy 0 < Jmin <= Jmax")
    return lo, hi


# ---------------------------------------------------------------------------- the two loops
class _Continuous:
    """``A(w) = A0 + w A1`` probed from :func:`linear_matrix` (exact for powers of two)."""

    loop = "continuous"

    def __init__(self, scheme, friction):
        def at(J):
            return np.array(linear_matrix(scheme, Plant(J, friction)), float)

        # w = 1 and w = 2: scaling by a power of two is exact, so for a controller with its
        # own Jhat the split is exact (A1 is the plant's acceleration row times J)
        A1 = at(0.5) - at(1.0)
        A0 = at(1.0) - A1
        scale = np.abs(A0).max() + 4 * np.abs(A1).max()
        if not np.allclose(at(0.25), A0 + 4 * A1, rtol=0, atol=1e-12 * scale):
            raise RuntimeError("the linearised loop is not affine in 1/J: the certificate does not apply")
        self.A0, self.A1 = A0, A1
        self.p = _charpoly_family(_fmat(A0), _fmat(A1))  # coefficients, polynomials in w

    def matrix(self, J):
        w = 1.0 / np.asarray(J, float)
        return self.A0 + w[..., None, None] * self.A1

    def margins(self, J):
        return _margin(np.linalg.eigvals(self.matrix(J)), self.loop)

    def stable_at(self, J: float) -> bool:
        return _hurwitz([_peval(c, 1 / Fraction(J)) for c in self.p])

    def certify(self, Jlo, Jhi) -> Certificate:
        scan = _Scan(self, Jlo, Jhi)
        wlo, whi = 1 / Fraction(Jhi), 1 / Fraction(Jlo)
        stable, samples, roots = _family_verdict(self.p, wlo, whi)
        if stable:
            return scan.result(True, None, ())
        bad = [1 / t for t, ok in samples if not ok]
        change = sorted(float(1 / r) for r, changes in roots if changes)
        where = scan.worst_of(bad) if bad else float(1 / roots[0][0])  # else: only touches the boundary
        return scan.result(False, where, tuple(change))


class _Sampled:
    """The drive's discrete loop, affine in the plant's ZOH quantities ``(s, b1)``."""

    loop = "sampled"

    def __init__(self, scheme, friction, sampling):
        self.Ts = sampling.Ts
        # the plant's viscous coefficient as the linearised loop uses it (one place)
        self.B = -linear_matrix(HeldTorque(0.0), Plant(1.0, friction))[1][1]
        K, names = _controller_map(scheme, friction, sampling, 1.0)
        if not np.array_equal(K, _controller_map(scheme, friction, sampling, 0.5)[0]):
            raise InputError("the sampled certificate needs a controller with its own model inertia (give Jhat): "
                             "a controller that follows the plant's J is not a drive's")
        # state X = (q, v, y[1:]) where y = (q, c..., q_prev[, v_f][, pending]) is the
        # controller's input; K maps y to (tau, y[1:] at the next sample)
        n = len(names) + 1
        idx = [0] + list(range(2, n))
        U = np.zeros(n)
        U[idx] = K[0]
        W = U.copy()
        W[1] -= self.B  # tau - B v: the direction along which b1 and s move the plant rows
        M0 = np.zeros((n, n))
        M0[0, 0], M0[0, 1], M0[1, 1] = 1.0, self.Ts, 1.0
        M0[2:, idx] = K[1:]
        self.M0, self.W = M0, W
        F, Ts = _fmat(M0), Fraction(self.Ts)
        Wf = [Fraction(x) for x in W]
        Mb = [[Fraction(0)] * n for _ in range(n)]
        Ms = [[Fraction(0)] * n for _ in range(n)]
        Mb[0] = Wf  # q+ = q + (Ts - B b1) v + b1 tau
        Ms[1] = [x / Ts for x in Wf]  # v+ = (1 - B s/Ts) v + (s/Ts) tau
        c00 = _charpoly(F)
        cs = _psub(_charpoly(_madd(F, Ms)), c00)
        cb = _psub(_charpoly(_madd(F, Mb)), c00)
        csb = _psub(_psub(_psub(_charpoly(_madd(_madd(F, Ms), Mb)), c00), cs), cb)
        if any(csb):
            raise RuntimeError("the sampled characteristic polynomial is not affine in the plant's ZOH terms")
        self.c00, self.cs, self.cb = c00, cs, cb
        # their Moebius images as integer vectors (one positive scale): the edges' families
        self.N = [_mobius(c) for c in _integer_family([c00, cs, cb])]

    def _s_r(self, w):
        """``s`` and ``r = b1/s`` of the plant's exact ZOH at ``w = 1/J`` (floats or arrays)."""
        w = np.asarray(w, float)
        x = self.B * self.Ts * w
        return self.Ts**2 * w * _phi1(x), _ratio(x)

    def zoh(self, J):
        """``(s, b1)`` of the plant's exact ZOH at inertia ``J`` (floats or arrays)."""
        s, r = self._s_r(1.0 / np.asarray(J, float))
        return s, s * r

    def matrix(self, J):
        s, b1 = self.zoh(J)
        s, b1 = np.asarray(s)[..., None], np.asarray(b1)[..., None]
        M = np.broadcast_to(self.M0, s.shape[:-1] + self.M0.shape).copy()
        M[..., 0, :] += b1 * self.W
        M[..., 1, :] += s / self.Ts * self.W
        return M

    def margins(self, J):
        return _margin(np.linalg.eigvals(self.matrix(J)), self.loop)

    def _coeffs(self, s, b1):
        return [a + s * p + b1 * r for a, p, r in zip(self.c00, self.cs, self.cb)]

    def stable_at(self, J: float) -> bool:
        s, b1 = self.zoh(float(J))
        return _schur(self._coeffs(Fraction(float(s)), Fraction(float(b1))))

    def _edge(self, P, Q) -> bool:
        """Schur stable along the segment ``P -> Q`` in the ``(s, b1)`` plane?"""
        (sp, bp), (sq, bq) = P, Q
        L = _lcm_den((sp, bp, sq, bq))  # the family times L: integers, same roots and signs
        s0, b0, s1, b1 = int(sp * L), int(bp * L), int((sq - sp) * L), int((bq - bp) * L)
        return _family_stable([[L * a + s0 * c + b0 * d, s1 * c + b1 * d] for a, c, d in zip(*self.N)])

    def _trapezoid(self, wa: Fraction, wb: Fraction):
        """Vertices of a quadrilateral in ``(s, b1)`` that holds the ZOH curve for w in [wa, wb]."""
        if self.B == 0:  # the curve is the segment Ts^2 w (1, 1/2): exact
            h2 = Fraction(self.Ts) ** 2
            return [(h2 * wa, h2 * wa / 2), (h2 * wb, h2 * wb / 2)]
        sa, ra = (Fraction(float(v)) for v in self._s_r(float(wa)))
        sb, rb = (Fraction(float(v)) for v in self._s_r(float(wb)))
        sa, sb, ra, rb = sa * (1 - _PAD), sb * (1 + _PAD), ra * (1 - _PAD), rb * (1 + _PAD)
        return [(sa, ra * sa), (sb, ra * sb), (sb, rb * sb), (sa, rb * sa)]

    def _certified_on(self, wa: Fraction, wb: Fraction) -> bool:
        V = self._trapezoid(wa, wb)
        edges = [(V[0], V[1])] if len(V) == 2 else [(V[i], V[(i + 1) % 4]) for i in range(4)]
        return all(self._edge(P, Q) for P, Q in edges)

    def certify(self, Jlo, Jhi) -> Certificate:
        scan = _Scan(self, Jlo, Jhi)
        if not self.stable_at(scan.margin_at):  # the least stable grid point already fails
            return scan.result(False, scan.margin_at, scan.crossings())
        stack = [(1 / Fraction(Jhi), 1 / Fraction(Jlo))]
        while stack:
            wa, wb = stack.pop()
            if self._certified_on(wa, wb):
                continue
            wm = (wa + wb) / 2
            bad = [1 / w for w in (wa, wm, wb) if not self.stable_at(float(1 / w))]
            if bad:
                return scan.result(False, scan.worst_of(bad), scan.crossings())
            if float(wb - wa) <= _MIN_WIDTH * float(wb):  # margin zero to this precision
                return scan.result(False, float(1 / wm), scan.crossings())
            stack += [(wa, wm), (wm, wb)]
        return scan.result(True, None, ())


def _controller_map(scheme, friction, sampling, J):
    """Matrix of the sampled controller's affine update, probed from SampledController.

    Input ``y = (q, c..., q_prev[, v_f][, pending...])`` (one entry per sample of delay);
    output rows: the applied torque, then ``y[1:]`` at the next sample. No quantisation;
    reference 0 (so the map is linear).
    """
    sch = scheme.for_plant(Plant(J, friction)).linear_part()
    s = replace(sampling, counts=None, resolution=None)
    m = sch.n_ctrl
    names = ["q"] + [f"c{i}" for i in range(m)] + ["q_prev"]
    pending = [f"pending{i}" for i in range(sampling.delay)]
    names += ["v_f"] * (sampling.velocity_filter is not None) + pending
    k = len(names)
    X = np.vstack([np.zeros(k), np.eye(k)])  # probe 0 is the origin, probe j the unit vector e_j
    ctrl = SampledController(sch, s, 0.0, 0.0, n=k + 1)
    col = dict(zip(names, X.T))
    ctrl.c = tuple(col[f"c{i}"].copy() for i in range(m))
    ctrl.q_prev = col["q_prev"].copy()
    ctrl.v_f = col["v_f"].copy() if "v_f" in col else np.zeros(k + 1)
    ctrl.pending = [col[p].copy() for p in pending]
    tau = np.asarray(ctrl.sample(col["q"].copy()), float)
    out = [tau, *ctrl.c, ctrl.q_prev] + [ctrl.v_f] * ("v_f" in col) + list(ctrl.pending)
    Y = np.array([np.broadcast_to(np.asarray(o, float), (k + 1,)) for o in out])
    return Y[:, 1:] - Y[:, :1], names


def _phi1(x):
    """``(1 - e^{-x})/x`` (1 at 0)."""
    x = np.asarray(x, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(x > 0, -np.expm1(-x) / np.where(x > 0, x, 1.0), 1.0)


#: Bernoulli numbers B_2 .. B_20: r(x) = 1/2 + sum B_2k x^(2k-1)/(2k)!
_BERNOULLI = (1 / 6, -1 / 30, 1 / 42, -1 / 30, 5 / 66, -691 / 2730, 7 / 6, -3617 / 510, 43867 / 798, -174611 / 330)


def _ratio(x):
    """``r(x) = phi2(-x)/phi1(-x) = 1/(1 - e^{-x}) - 1/x`` (1/2 at 0), increasing in x.

    Series for ``x < 1`` (truncation < 1e-17), closed form above (cancellation < 4 ulp)."""
    x = np.asarray(x, float)
    xs = np.minimum(x, 1.0)
    series = 0.5 + sum(b * xs ** (2 * k + 1) / math.factorial(2 * k + 2) for k, b in enumerate(_BERNOULLI))
    with np.errstate(invalid="ignore", divide="ignore"):
        big = np.where(x >= 1, 1 / -np.expm1(-np.maximum(x, 1)) - 1 / np.maximum(x, 1), 0.0)
    return np.where(x < 1, series, big)


# ---------------------------------------------------------------------------- margins
def _margin(poles: np.ndarray, loop: str) -> np.ndarray:
    """Per row of poles: continuous ``min -Re(p)/|p|``, sampled ``1 - max |z|``."""
    if loop == "sampled":
        return 1.0 - np.abs(poles).max(axis=-1)
    mag = np.abs(poles)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(mag > 0, -poles.real / np.where(mag > 0, mag, 1.0), 0.0)
    return rel.min(axis=-1)


class _Scan:
    """The smallest margin over the interval: a geometric grid, then two zoomed grids
    around its minimum (vectorised eigenvalues; the margin is informative, not certified)."""

    def __init__(self, family, Jlo, Jhi):
        self.f, self.lo, self.hi = family, Jlo, Jhi
        J = np.unique(np.geomspace(Jlo, Jhi, _GRID)) if Jhi > Jlo else np.array([Jlo])
        m = family.margins(J)
        self.J, self.m = J, m
        grid, vals = J, m
        for _ in range(2):
            i = int(np.argmin(vals))
            a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
            if b <= a:
                break
            grid = np.geomspace(a, b, 33)
            vals = family.margins(grid)
        i, k = int(np.argmin(vals)), int(np.argmin(m))
        self.margin_at, self.margin = (float(grid[i]), float(vals[i])) if vals[i] < m[k] else (float(J[k]), float(m[k]))

    def worst_of(self, Js) -> float:
        """The least stable of some inertias (each shown unstable by the exact test)."""
        Js = [float(j) for j in Js]
        if self.margin < 0 and not self.f.stable_at(self.margin_at):
            Js.append(self.margin_at)
        return min(Js, key=lambda j: float(self.f.margins(np.array([j]))[0]))

    def crossings(self) -> tuple:
        """Sign changes of the margin on the grid, each located by zooming 33-point grids to
        1e-13 relative (sampled loop; the continuous loop has exact ones)."""
        out = []
        for k in np.nonzero(np.diff(self.m > 0))[0]:
            a, b = float(self.J[k]), float(self.J[k + 1])
            for _ in range(12):
                if b - a <= 1e-13 * b:
                    break
                J = np.linspace(a, b, 33)
                flips = np.nonzero(np.diff(self.f.margins(J) > 0))[0]
                if not flips.size:  # the change is below the eigenvalues' rounding
                    break
                a, b = float(J[flips[0]]), float(J[flips[0] + 1])
            out.append(0.5 * (a + b))
        return tuple(out)

    def result(self, ok: bool, where, crossings) -> Certificate:
        J = self.margin_at if where is None else float(where)
        poles = np.linalg.eigvals(self.f.matrix(np.array([J])))[0]
        pole = poles[np.argmin(_margin(poles[:, None], self.f.loop))]
        return Certificate(bool(ok), (float(self.lo), float(self.hi)), self.f.loop, None if ok else J,
                           self.margin, self.margin_at, complex(pole), tuple(crossings), (self.J, self.m))


# ---------------------------------------------------------------------------- exact core
# Polynomials are lists of integers or Fractions, lowest degree first. A family is a list,
# one entry per power of z (or s), of polynomials in the family's parameter. Integer
# versions are positive multiples of the rational ones: the same roots and signs.

def _fmat(A) -> list:
    return [[Fraction(float(x)) for x in row] for row in np.asarray(A, float)]


def _madd(A, B) -> list:
    return [[a + b for a, b in zip(ra, rb)] for ra, rb in zip(A, B)]


def _psub(p, q):
    return [a - b for a, b in zip(p, q)]


def _pmul(p, q):
    out = [0] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        if a:
            for j, b in enumerate(q):
                out[i + j] += a * b
    return out


def _trim(p):
    p = list(p)
    while p and p[-1] == 0:
        p.pop()
    return p


def _peval(p, x):
    """``p(x)``: exact for integer or rational coefficients and ``x``."""
    acc = 0
    for c in reversed(p):
        acc = acc * x + c
    return acc


def _lcm_den(values) -> int:
    d = 1
    for v in values:
        d = d * v.denominator // math.gcd(d, v.denominator)
    return d


def _integers(values) -> list:
    """Rationals times one positive integer, as integers."""
    values = list(values)
    if all(isinstance(v, int) for v in values):
        return values
    D = _lcm_den(Fraction(v) for v in values)
    return [int(v * D) for v in values]


def _integer_family(q: list) -> list:
    """A family (or a list of polynomials) times one positive integer."""
    flat = _integers([c for poly in q for c in poly])
    out, i = [], 0
    for poly in q:
        out.append(flat[i:i + len(poly)])
        i += len(poly)
    return out


def _charpoly(M) -> list:
    """Exact ``det(z I - M)``, lowest degree first (monic), of a rational matrix.

    Faddeev-LeVerrier on the integer matrix ``D M`` (its divisions by ``k`` are exact);
    the integer products run through numpy object arrays (Python integers, no rounding)."""
    n = len(M)
    D = _lcm_den(x for row in M for x in row)
    A = np.array([[int(x * D) for x in row] for row in M], dtype=object)
    c = [0] * (n + 1)
    c[n] = 1
    Mk = np.zeros((n, n), dtype=object)
    eye = np.eye(n, dtype=int).astype(object)
    for k in range(1, n + 1):
        Mk = A.dot(Mk) + eye * c[n - k + 1]
        c[n - k] = -int(np.trace(A.dot(Mk))) // k
    return [Fraction(c[k], D ** (n - k)) for k in range(n + 1)]


def _charpoly_family(M0, M1) -> list:
    """``det(z I - M0 - lam M1)`` as a family: coefficients polynomial in ``lam`` (exact,
    integer, times a positive constant).

    The determinant is linear in each row, so the degree is at most the number of rows of
    ``M1`` that are not zero: evaluate at that many + 1 integers and interpolate."""
    d = sum(any(x != 0 for x in row) for row in M1)
    vals = _integer_family([_charpoly([[a + t * b for a, b in zip(r0, r1)] for r0, r1 in zip(M0, M1)])
                            for t in range(d + 1)])
    return [_interpolate([v[k] for v in vals]) for k in range(len(M0) + 1)]


def _interpolate(values: list) -> list:
    """``d!`` times the polynomial through ``(t, values[t])``, ``t = 0 .. d`` (integers;
    Newton's forward differences)."""
    d = len(values) - 1
    diffs, row = [], list(values)
    for _ in range(d + 1):
        diffs.append(row[0])
        row = [row[i + 1] - row[i] for i in range(len(row) - 1)]
    out, basis = [0] * (d + 1), [1]  # basis = t (t-1) ... (t-k+1)
    for k in range(d + 1):
        f = diffs[k] * (math.factorial(d) // math.factorial(k))
        for i, b in enumerate(basis):
            out[i] += f * b
        basis = [a - k * b for a, b in zip([0] + basis, basis + [0])]
    return out


@lru_cache(maxsize=None)
def _mobius_matrix(n: int) -> tuple:
    """``T`` with ``q = T p``: ``q(s) = (1 - s)^n p((1 + s)/(1 - s))`` (Schur -> Hurwitz)."""
    T = [[0] * (n + 1) for _ in range(n + 1)]
    for j in range(n + 1):
        poly = [1]
        for _ in range(j):
            poly = [a + b for a, b in zip(poly + [0], [0] + poly)]  # * (1 + s)
        for _ in range(n - j):
            poly = [a - b for a, b in zip(poly + [0], [0] + poly)]  # * (1 - s)
        for k in range(n + 1):
            T[k][j] = poly[k]
    return tuple(tuple(r) for r in T)


def _mobius(p: list) -> list:
    return [sum(t * c for t, c in zip(row, p) if t) for row in _mobius_matrix(len(p) - 1)]


def _hurwitz(q: list) -> bool:
    """Exact strict Hurwitz test of ``sum q_k s^k`` (rationals or integers): Routh's first
    column, fraction-free (each row scaled by a positive number)."""
    n = len(q) - 1
    q = _integers(q)
    if q[n] < 0:
        q = [-c for c in q]
    if q[n] == 0 or any(c <= 0 for c in q):
        return False
    r0, r1 = list(q[n::-2]), list(q[n - 1::-2])
    for _ in range(n - 1):
        if r1[0] <= 0:
            return False
        nxt = [r1[0] * (r0[j + 1] if j + 1 < len(r0) else 0) - r0[0] * (r1[j + 1] if j + 1 < len(r1) else 0)
               for j in range(len(r0) - 1)] or [0]
        g = math.gcd(*nxt)
        r0, r1 = r1, [c // g for c in nxt] if g > 1 else nxt
    return r1[0] > 0


def _schur(p: list) -> bool:
    """Exact strict Schur test (all roots in ``|z| < 1``) through the Möbius map."""
    return _hurwitz(_mobius(p))


def _det(M):
    """Exact determinant of an integer matrix (fraction-free Bareiss)."""
    n = len(M)
    if n == 0:
        return 1
    A = [list(row) for row in M]
    sign, prev = 1, 1
    for k in range(n - 1):
        if A[k][k] == 0:
            swap = next((i for i in range(k + 1, n) if A[i][k] != 0), None)
            if swap is None:
                return 0
            A[k], A[swap] = A[swap], A[k]
            sign = -sign
        for i in range(k + 1, n):
            for j in range(k + 1, n):
                A[i][j] = (A[i][j] * A[k][k] - A[i][k] * A[k][j]) // prev
        prev = A[k][k]
    return sign * A[n - 1][n - 1]


def _hurwitz_minor(q: list):
    """``Delta_{n-1}`` of ``sum q_k s^k`` (integers): zero iff two roots add up to zero
    (Orlando's formula ``Delta_{n-1} = +-q_n^{n-1} prod_{i<j} (s_i + s_j)``)."""
    n = len(q) - 1
    a = q[::-1]  # descending: a[0] s^n + a[1] s^(n-1) + ...

    def coef(k):
        return a[k] if 0 <= k <= n else 0

    return _det([[coef(2 * j + 1 - i) for j in range(n - 1)] for i in range(n - 1)])


def _guardians(q: list) -> list:
    """Integer polynomials in the family's parameter whose roots are the only places where
    the Hurwitz family ``q`` can change stability: ``q_0``, ``q_n`` and ``Delta_{n-1}``."""
    q = _integer_family(q)
    n = len(q) - 1
    deg = max(len(c) for c in q) - 1
    out = [q[0], q[n]]
    if n >= 2:
        vals = [_hurwitz_minor([_peval(c, t) for c in q]) for t in range((n - 1) * deg + 1)]
        out.append(_interpolate(vals))
    return [_trim(g) for g in out]


def _prem(a: list, b: list) -> list:
    """A positive multiple of the remainder of ``a / b`` (integers), made primitive."""
    if b[-1] < 0:
        b = [-c for c in b]  # the same remainder
    a = list(a)
    while len(a) >= len(b) and a:
        la, shift = a[-1], len(a) - len(b)
        a = [b[-1] * c for c in a]
        for i, c in enumerate(b):
            a[shift + i] -= la * c
        a = _trim(a)
    g = math.gcd(*a) if a else 1
    return [c // g for c in a] if g > 1 else a


def _derivative(p: list) -> list:
    return _trim([k * c for k, c in enumerate(p)][1:])


def _sturm(p: list) -> list:
    """Sturm sequence of an integer polynomial (members positive multiples of the classical)."""
    seq = [p, _derivative(p)]
    while len(seq[-1]) > 1:
        r = _prem(seq[-2], seq[-1])
        if not r:
            break
        seq.append([-c for c in r])
    return seq


def _variations(seq: list, x) -> int:
    signs = [v for v in (_peval(p, x) for p in seq) if v != 0]
    return sum((a > 0) != (b > 0) for a, b in zip(signs, signs[1:]))


def _squarefree(p: list) -> list:
    """``p / gcd(p, p')`` as integers: the same real roots, all simple."""
    a, b = p, _derivative(p)
    while b:
        a, b = b, _prem(a, b)
    if len(a) <= 1:
        return p
    q, r = [Fraction(0)] * (len(p) - len(a) + 1), [Fraction(c) for c in p]
    for i in range(len(q) - 1, -1, -1):  # exact long division by a
        q[i] = r[i + len(a) - 1] / a[-1]
        for j, c in enumerate(a):
            r[i + j] -= q[i] * c
    return _integers(q)


def _roots(p: list, lo: Fraction, hi: Fraction) -> list:
    """The distinct real roots of the integer polynomial ``p`` in ``[lo, hi]``, each as an
    exact rational bracket ``(l, u)`` with the root in ``[l, u]`` (``l == u``: an exact
    root); sorted, disjoint, refined to about 1e-16 relative."""
    p = _squarefree(_trim(p))
    if len(p) <= 1:
        return []
    seq = _sturm(p)

    def count(a, b):  # distinct roots in (a, b]
        return _variations(seq, a) - _variations(seq, b)

    found = [(lo, lo)] if _peval(p, lo) == 0 else []
    stack = [(lo, hi)]
    while stack:
        a, b = stack.pop()
        k = count(a, b)
        if k > 1:
            m = (a + b) / 2
            stack += [(a, m), (m, b)]
        elif k == 1:
            found.append((a, b))
    out = []
    for a, b in sorted(found):
        if a == b or _peval(p, b) == 0:
            out.append((b, b))
            continue
        while _peval(p, a) == 0:  # a is the exact root of the bracket before: move off it
            m = (a + b) / 2
            if count(m, b) == 1:
                a = m
            elif _peval(p, m) == 0:
                a = b = m
                break
            else:
                b = m
        sa = _peval(p, a)
        for _ in range(200):  # bisection on the sign: p is square-free, one root inside
            if a == b or b - a <= max(abs(a), abs(b)) * Fraction(1, 10**16):
                break
            m = (a + b) / 2
            sm = _peval(p, m)
            if sm == 0:
                a = b = m
            elif (sm > 0) == (sa > 0):
                a, sa = m, sm
            else:
                b = m
        out.append((a, b))
    return out


def _family_verdict(p: list, lo: Fraction, hi: Fraction):
    """Exact verdict for the Hurwitz family ``p(lam)``, ``lam in [lo, hi]``.

    Returns ``(stable everywhere, samples, roots)``: ``samples`` are ``(point, stable)``,
    one per piece between the guardians' roots, in order; ``roots`` are ``(root, changes)``
    with ``changes`` true when the verdict differs on its two sides."""
    guard = [g for g in _guardians(p) if len(g) != 1]  # a non-zero constant never vanishes
    if any(not g for g in guard):  # a guardian vanishes identically: on the boundary everywhere
        return False, [(lo, False)], []
    prod = [1]
    for g in guard:
        prod = _pmul(prod, g)
    roots = _roots(prod, lo, hi)
    # piece i lies between roots i-1 and i; the first and last may be empty (a root at an end)
    points = [lo if _peval(prod, lo) != 0 else None]
    points += [(u + l) / 2 for (_, u), (l, _) in zip(roots, roots[1:])]
    if roots:
        points.append(hi if _peval(prod, hi) != 0 else None)
    verdict = [None if t is None else _hurwitz([_peval(c, t) for c in p]) for t in points]
    samples = [(t, ok) for t, ok in zip(points, verdict) if t is not None]
    if not roots:
        return verdict[0], samples, []
    marks = [((l + u) / 2, None not in (verdict[i], verdict[i + 1]) and verdict[i] != verdict[i + 1])
             for i, (l, u) in enumerate(roots)]
    return False, samples, marks


def _family_stable(q: list) -> bool:
    """Whether the Hurwitz family ``q(lam)`` (integers) is stable for every ``lam`` in
    ``[0, 1]``: stable at 0, and no guardian has a root in ``[0, 1]``."""
    return _hurwitz([c[0] for c in q]) and not any(_has_root01(g) for g in _guardians(q))


def _has_root01(g: list) -> bool:
    """Whether the integer polynomial ``g`` vanishes somewhere in ``[0, 1]``."""
    if not g:
        return True
    d = len(g) - 1
    if d == 0:
        return False
    if g[0] == 0 or sum(g) == 0:
        return True
    if d == 1:
        return (g[0] > 0) != (g[0] + g[1] > 0)
    # Bernstein coefficients on [0, 1] (times d!): one strict sign means no root
    bern = [sum(math.comb(i, k) * math.factorial(k) * math.factorial(d - k) * g[k] for k in range(i + 1))
            for i in range(d + 1)]
    if all(b > 0 for b in bern) or all(b < 0 for b in bern):
        return False
    seq = _sturm(g)  # distinct roots in (0, 1]; 0 and 1 are not roots
    return _variations(seq, 0) != _variations(seq, 1)
