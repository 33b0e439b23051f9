"""The certificate's decision (:mod:`frictune.verification.certificate`): the exact tests on
polynomials whose roots are known by hand, the verdict of a polynomial family over an
interval (where its guardians vanish, which pieces are stable, where the verdict changes),
and the continuous loop of Indri's closed-form crossing ``J*`` (stable below, unstable
above): the exact test at one inertia, the inertia reported as unstable, the least stable
pole. Written against the survivors of a mutation run (docs/performance.md, "mutation testing")."""

from fractions import Fraction

import numpy as np
import pytest

from frictune.errors import InputError
from frictune.model.friction import Friction
from frictune.model.sampling import Sampling
from frictune.model.schemes import Indri
from frictune.verification.certificate import (_Continuous, _family_stable, _family_verdict, _has_root01, _hurwitz,
                                               _schur, certify)

TABLE1 = Friction.preset("table1")
B1 = 0.5 * (TABLE1.positive.B + TABLE1.negative.B)
# Indri, own Jhat: Hurwitz iff a2 a1 > a0, i.e. J < J* (tests/test_certificate.py derives it)
KP, KV, MU, JHAT = 102.0, 1.0, 100.0, 0.02
JSTAR = (JHAT * (KV + MU) + B1) * (KP + MU * KV) / (MU * KP)


# ----------------------------------------------------------------------------- exact root-location tests
@pytest.mark.parametrize("q, stable", [
    ([1, 3, 2, 1], True),       # s^3 + 2 s^2 + 3 s + 1: a2 a1 = 6 > a0 = 1
    ([1, 1, 1, 1], False),      # (s + 1)(s^2 + 1): roots on the axis, not strictly stable
    ([3, 2, 1, 1], False),      # a2 a1 = 2 < a0 = 3
    ([-2, -3, -1], True),       # -(s + 1)(s + 2): the sign of the whole polynomial does not matter
    ([1, 4, 6, 4, 1], True),    # (s + 1)^4
    ([1, 2, 3, 4, 0], False),   # degree drops: a root at infinity
    ([2, 0, 1], False),         # s^2 + 2: imaginary pair
    ([1, 1], True), ([-1, 1], False),
    ([Fraction(1, 2), Fraction(3, 2), 1], True),  # (s + 1/2)(s + 1) in rationals
])
def test_hurwitz_by_hand(q, stable):
    assert _hurwitz(q) is stable
    roots = np.roots(np.array([float(c) for c in q[::-1]]))
    assert stable == bool(q[-1] != 0 and np.all(roots.real < -1e-9))


@pytest.mark.parametrize("p, stable", [
    ([-1, 2], True),            # z = 1/2
    ([-2, 1], False),           # z = 2
    ([1, 0, 4], True),          # z = +-j/2
    ([-1, 0, 1], False),        # z = +-1: on the circle
    ([1, -3, 2], False),        # (z - 1)(2 z - 1): one root on the circle
])
def test_schur_by_hand(p, stable):
    assert _schur(p) is stable


@pytest.mark.parametrize("g, root", [
    ([1, -3, 2], True),         # roots 1/2 and 1
    ([2, -3, 1], True),         # roots 1 and 2: one at the end
    ([0, 1], True),             # root at 0
    ([], True),                 # identically zero
    ([5], False), ([1, 1], False), ([2, -1], False),  # constant; root -1; root 2
    ([1, -2], True),            # root 1/2
    ([2, -4, 4], False),        # 4x^2 - 4x + 2: no real root
    ([3, -16, 16], True),       # roots 1/4, 3/4 (Bernstein form of mixed signs)
    ([1, -4, 4], True),         # (2x - 1)^2: a double root
    ([6, -5, 1], False),        # roots 2 and 3
    ([2, -6, 6], False),        # 6x^2 - 6x + 2 > 0 (complex roots), its Bernstein form of mixed signs
    ([2, 0, 1], False),         # 2 + x^2 (a zero coefficient, no root)
    ([0, 1, 1], True),          # x + x^2: root at 0 (and at -1)
    ([1, 1, -2], True),         # roots 1 and -1/2: at the end
])
def test_has_root_in_the_unit_interval_by_hand(g, root):
    assert _has_root01(g) is root


def test_family_stable_over_the_unit_interval():
    # s^2 + s + q0(lam): Hurwitz iff q0 > 0
    assert _family_stable([[1, 1], [1], [1]])          # q0 = 1 + lam
    assert not _family_stable([[1, -2], [1], [1]])     # q0 = 1 - 2 lam: crosses at 1/2
    assert not _family_stable([[-1, 2], [1], [1]])     # unstable at 0
    assert not _family_stable([[2, -2], [1], [1]])     # reaches q0 = 0 at lam = 1


# ----------------------------------------------------------------------------- a family over an interval
def _verdict(q0, lo, hi):
    """s^2 + s + q0(lam) on [lo, hi]: Hurwitz iff q0(lam) > 0."""
    return _family_verdict([q0, [1], [1]], Fraction(lo), Fraction(hi))


def test_family_verdict_crossing_inside():
    stable, samples, marks = _verdict([1, -2], 0, 1)  # stable on [0, 1/2), unstable after
    assert stable is False
    assert samples == [(0, True), (1, False)]
    assert len(marks) == 1 and marks[0][0] == Fraction(1, 2) and marks[0][1] is True
    assert _verdict([1, -2], 0, Fraction(1, 4))[0] is True   # before the crossing: stable, no root
    assert _verdict([1, -2], Fraction(3, 4), 1)[:2] == (False, [(Fraction(3, 4), False)])


def test_family_verdict_two_crossings_and_the_piece_between():
    stable, samples, marks = _verdict([3, -16, 16], 0, 1)  # q0 < 0 between 1/4 and 3/4
    assert stable is False
    assert samples == [(0, True), (Fraction(1, 2), False), (1, True)]
    assert [(m, c) for m, c in marks] == [(Fraction(1, 4), True), (Fraction(3, 4), True)]


def test_family_verdict_a_root_at_an_end_touches_without_a_change():
    # q0 = lam - 1/2 on [1/2, 1]: zero at the lower end, stable inside
    stable, samples, marks = _verdict([-1, 2], Fraction(1, 2), 1)
    assert stable is False and samples == [(1, True)] and marks == [(Fraction(1, 2), False)]
    # q0 = 1 - 2 lam on [0, 1/2]: zero at the upper end
    stable, samples, marks = _verdict([1, -2], 0, Fraction(1, 2))
    assert stable is False and samples == [(0, True)] and marks == [(Fraction(1, 2), False)]
    # roots at 1/4 and at the upper end 1/2, stable between
    stable, samples, marks = _verdict([-1, 6, -8], 0, Fraction(1, 2))
    assert samples == [(0, False), (Fraction(3, 8), True)]
    assert marks == [(Fraction(1, 4), True), (Fraction(1, 2), False)]


def test_family_verdict_a_guardian_that_vanishes_everywhere():
    assert _verdict([0], 0, 1) == (False, [(0, False)], [])
    # a non-zero constant guardian never vanishes: the family is decided at one point
    assert _verdict([1], 0, 1) == (True, [(0, True)], [])


# ----------------------------------------------------------------------------- the continuous loop of Indri
def test_the_exact_test_at_one_inertia_follows_the_closed_form_crossing():
    fam = _Continuous(Indri(KP, KV, MU, Jhat=JHAT), TABLE1)
    assert fam.stable_at(0.9 * JSTAR) and fam.stable_at(0.5 * JSTAR)
    assert not fam.stable_at(1.1 * JSTAR) and not fam.stable_at(2 * JSTAR)


def test_not_certified_reports_an_unstable_inertia_inside_the_interval_and_its_pole():
    sch = Indri(KP, KV, MU, Jhat=JHAT)
    lo, hi = 0.013, 0.052
    cert = certify(sch, TABLE1, (lo, hi))
    assert cert.linear_stable is False and cert.loop == "continuous" and cert.interval == (lo, hi)
    assert JSTAR < cert.where <= hi
    fam = _Continuous(sch, TABLE1)
    assert not fam.stable_at(cert.where)
    poles = np.linalg.eigvals(fam.matrix(np.array([cert.where]))[0])
    assert cert.pole == pytest.approx(poles[np.argmax(poles.real / np.abs(poles))], rel=1e-9)
    assert cert.pole.real > 0
    # the smallest margin over the interval is at its unstable end, negative
    assert cert.margin < 0 and lo <= cert.margin_at <= hi


def test_certified_reports_no_inertia_and_the_pole_at_the_smallest_margin():
    sch = Indri(KP, KV, MU, Jhat=JHAT)
    cert = certify(sch, TABLE1, (0.013, 0.5 * JSTAR))
    assert cert.linear_stable is True and cert.where is None and cert.crossings == ()
    fam = _Continuous(sch, TABLE1)
    poles = np.linalg.eigvals(fam.matrix(np.array([cert.margin_at]))[0])
    rel = -poles.real / np.abs(poles)
    assert cert.margin == pytest.approx(rel.min(), rel=1e-9)
    assert cert.pole == pytest.approx(poles[np.argmin(rel)], rel=1e-9)
    assert 0 < cert.margin < 1


def test_the_sampled_loop_is_chosen_by_a_sampling():
    sch = Indri(900.0, 60.0, 50.0, Jhat=0.026)
    cert = certify(sch, TABLE1, (0.02, 0.03), sampling=Sampling(1e-3))
    assert cert.loop == "sampled" and cert.linear_stable is True and cert.interval == (0.02, 0.03)
    assert 0 < cert.margin < 1 and abs(cert.pole) == pytest.approx(1 - cert.margin, rel=1e-9)


def test_certify_refuses_a_sampling_that_is_not_one():
    with pytest.raises(InputError, match="sampling must be a frictune.model.sampling.Sampling"):
        certify(Indri(900.0, 60.0, 50.0, Jhat=0.026), TABLE1, (0.02, 0.03), sampling=1e-3)


# ----------------------------------------------------------------------------- the sampled loop's enclosure
def _sampled(friction=TABLE1):
    from frictune.verification.certificate import _Sampled

    return _Sampled(Indri(900.0, 60.0, 50.0, Jhat=0.026), friction, Sampling(1e-3, delay=1))


def _inside(V, p, tol=1e-12):
    """``p`` inside the convex polygon ``V`` (or on the segment when V has two vertices)."""
    V = [(float(a), float(b)) for a, b in V]
    if len(V) == 2:
        (x0, y0), (x1, y1) = V
        cross = (x1 - x0) * (p[1] - y0) - (y1 - y0) * (p[0] - x0)
        along = ((p[0] - x0) * (x1 - x0) + (p[1] - y0) * (y1 - y0)) / ((x1 - x0) ** 2 + (y1 - y0) ** 2)
        return abs(cross) <= tol * max(abs(x1), abs(y1)) ** 2 and -tol <= along <= 1 + tol
    signs = [np.sign((V[(i + 1) % 4][0] - V[i][0]) * (p[1] - V[i][1]) - (V[(i + 1) % 4][1] - V[i][1]) * (p[0] - V[i][0]))
             for i in range(4)]
    return all(s >= 0 for s in signs) or all(s <= 0 for s in signs)


@pytest.mark.parametrize("B", [B1, 0.0], ids=["viscous", "no-viscous"])
def test_the_trapezoid_holds_the_zoh_curve_of_its_inertias(B):
    """Every (s, b1) of the exact ZOH for J in [Jlo, Jhi] lies in the enclosure the edges are
    checked on; one outside the interval does not (the enclosure is of this interval)."""
    fr = Friction.symmetric(0.5, 0.4, 0.07, 1.0, B)
    sys = _sampled(fr)
    for lo, hi in ((0.013, 0.052), (0.02, 0.021)):
        V = sys._trapezoid(1 / Fraction(hi), 1 / Fraction(lo))
        assert len(V) == (2 if B == 0 else 4)
        for J in np.geomspace(lo, hi, 201):
            assert _inside(V, sys.zoh(J)), J
        assert not _inside(V, sys.zoh(0.5 * lo)) and not _inside(V, sys.zoh(2 * hi))


def _schur_numeric(sys, s, b1):
    r = np.roots(np.asarray([float(c) for c in sys._coeffs(s, b1)][::-1], float))
    return float(np.max(np.abs(r)))


def test_an_edge_is_stable_exactly_when_every_point_on_it_is():
    """The exact edge test against the roots at 2001 points of the segment, on segments that
    stay stable and segments that leave the stable region (each walked from both ends),
    well away from the boundary so that the numeric side is sure. (In this loop's (s, b1)
    plane no segment with stable ends was found to leave the region in its middle: 3,000
    random ones tried.)"""
    sys = _sampled()
    s0, b0 = (Fraction(float(x)) for x in sys.zoh(0.026))
    cases = 0
    # b1 alone, s alone, both, and segments where b1 falls or grows against s (where the
    # direction of b1 along the edge decides: (5, 10) is stable, (5, -8) is not)
    for ks, kb in ((1.0, 1.0), (3.0, 3.0), (8.0, 8.0), (20.0, 1.0), (1.0, 20.0), (30.0, 30.0), (0.2, 0.2),
                   (5.0, 10.0), (5.0, -8.0), (3.0, 20.0), (3.0, -10.0), (0.2, 15.0)):
        for P, Q in (((s0, b0), (s0 * Fraction(ks), b0 * Fraction(kb))),
                     ((s0 * Fraction(ks), b0 * Fraction(kb)), (s0, b0))):
            t = np.linspace(0.0, 1.0, 2001)
            worst = max(_schur_numeric(sys, float(P[0]) + x * float(Q[0] - P[0]), float(P[1]) + x * float(Q[1] - P[1]))
                        for x in t)
            if abs(worst - 1.0) < 1e-3:
                continue  # too close to the boundary for a numeric verdict
            assert sys._edge(P, Q) == (worst < 1.0), (ks, kb, worst)
            cases += 1
    assert cases >= 16


@pytest.mark.parametrize("B", [B1, 0.0], ids=["viscous", "no-viscous"])
def test_the_enclosure_is_tight_at_the_curves_ends(B):
    """The corners are the ZOH curve's ends: s(wa), s(wb) and r = b1/s at both ends, up to
    the 1e-12 padding against rounding (a wider enclosure certifies less than it could)."""
    sys = _sampled(Friction.symmetric(0.5, 0.4, 0.07, 1.0, B))
    wa, wb = 1 / Fraction(0.052), 1 / Fraction(0.013)
    V = [(float(a), float(b)) for a, b in sys._trapezoid(wa, wb)]
    (sa, ba), (sb, bb) = sys.zoh(0.052), sys.zoh(0.013)
    if B == 0:
        assert np.allclose(V, [(sa, ba), (sb, bb)], rtol=1e-12, atol=0)
        return
    ra, rb = ba / sa, bb / sb
    assert np.allclose(V, [(sa, ra * sa), (sb, ra * sb), (sb, rb * sb), (sa, rb * sa)], rtol=1e-11, atol=0)


def test_every_edge_of_the_enclosure_is_checked(monkeypatch):
    """The interval is certified only when all four edges of its enclosure are stable: each
    edge failing alone refuses it, and the edges checked are exactly the polygon's sides."""
    sys = _sampled()
    wa, wb = 1 / Fraction(0.052), 1 / Fraction(0.013)
    V = sys._trapezoid(wa, wb)
    sides = {(V[i], V[(i + 1) % 4]) for i in range(4)}
    seen = []
    monkeypatch.setattr(sys, "_edge", lambda P, Q: seen.append((P, Q)) or True)
    assert sys._certified_on(wa, wb) and set(seen) == sides and len(seen) == 4
    for bad in sides:
        monkeypatch.setattr(sys, "_edge", lambda P, Q, bad=bad: (P, Q) != bad)
        assert not sys._certified_on(wa, wb), bad
    flat = _sampled(Friction.symmetric(0.5, 0.4, 0.07, 1.0, 0.0))  # no viscous term: the curve is one segment
    V, seen = flat._trapezoid(wa, wb), []
    monkeypatch.setattr(flat, "_edge", lambda P, Q: seen.append((P, Q)) or True)
    assert flat._certified_on(wa, wb) and seen == [(V[0], V[1])] and V[0] != V[1]
