"""Linear stability certificate over an inertia interval (issue 13, point 2).

Checked against brute force (eigenvalues on 10,000 inertias), against hand-derived
crossings and margins, and the drive's loop matrix against simulations of the sampled
controller."""

import math
from fractions import Fraction

import numpy as np
import pytest
from scipy.linalg import expm

from frictune.verification.certificate import (Certificate, _hurwitz, _hurwitz_minor, _margin, _ratio, _Sampled, _schur,
                                               certify,
                                  sampled_matrix)
from frictune.errors import InputError
from frictune.model.friction import Friction
from frictune.model.sampling import SampledController, Sampling, linear_matrix
from frictune.model.schemes import Indri, Mallon, Plant
from frictune.simulation.simulate import simulate

TABLE1 = Friction.preset("table1")
B1 = 0.5 * (TABLE1.positive.B + TABLE1.negative.B)
#: a brute-force margin this close to zero is within the eigenvalues' rounding (a double
#: pole's eigenvalues are only accurate to ~sqrt(eps)): no verdict to compare
ROUNDING = 1e-7


def viscous(B):
    """A friction with only its viscous part (the linear loop's plant)."""
    return Friction.symmetric(0.0, 0.0, 0.05, 1.0, B)


def continuous_matrices(sch, friction, J):
    """``linear_matrix`` evaluated on an array of inertias at once (the scheme's own
    equations at every J; independent of the certificate's affine split)."""
    A = linear_matrix(sch, Plant(J, friction))
    return np.moveaxis(np.array([np.broadcast_arrays(*row, J)[:-1] for row in A], float), -1, 0)


def brute_margins(sch, friction, J, sampling):
    M = continuous_matrices(sch, friction, J) if sampling is None else sampled_matrix(sch, friction, J, sampling)
    return _margin(np.linalg.eigvals(M), "continuous" if sampling is None else "sampled")


def random_design(rng, name, Jlo, Jhi, continuous=False):
    """Gains spread around the stability boundary. Continuous Indri loses stability for
    J above about Jhat (1 + mu Kv/Kp)(1 + Kv/mu) + B/mu (test below): weak damping there."""

    def lu(a, b):
        return float(np.exp(rng.uniform(np.log(a), np.log(b))))

    Jhat = lu(Jlo / 4, (1 if continuous else 4) * Jhi)
    if name == "indri":
        w = lu(5, 300)
        return Indri(w * w, 2 * w * (lu(0.003, 0.3) if continuous else lu(0.01, 1)), w * lu(0.2, 10), Jhat=Jhat)
    w = lu(10, 500)
    return Mallon(Jhat * w * w, Jhat * 2 * w * lu(0.05, 1), w * lu(0.5, 20), Jhat=Jhat, bhat=lu(0.01, 0.2),
                  model_friction=TABLE1)


LOOPS = {
    "continuous": None,
    "sampled": Sampling(1e-3),
    "delay": Sampling(1e-3, delay=1),
    "filter": Sampling(1e-3, velocity_filter=150.0),
    "delay+filter+euler": Sampling(2e-3, delay=1, velocity_filter=80.0, observer="euler"),
}


def agreement(loop, designs, seed):
    """Random designs (both schemes) on random intervals, random viscous B (0, Table 1,
    heavy damping up to B Ts/J ~ 5): certificate vs eigenvalues on 10,000 inertias.
    Returns the verdicts of the cases not within rounding of zero."""
    rng = np.random.default_rng(seed)
    sampling = LOOPS[loop]
    verdicts = []
    for trial in range(designs):
        name = ("indri", "mallon", "indri")[trial % 3] if sampling is None else ("indri", "mallon")[trial % 2]
        Jlo = float(np.exp(rng.uniform(np.log(0.005), np.log(0.05))))
        Jhi = Jlo * float(np.exp(rng.uniform(np.log(1.5), np.log(10))))
        B = (0.0, B1, float(np.exp(rng.uniform(np.log(0.5), np.log(50)))))[trial % 4 % 3]
        fr = viscous(B)
        sch = random_design(rng, name, Jlo, Jhi, sampling is None)
        cert = certify(sch, fr, (Jlo, Jhi), sampling=sampling)
        J = np.geomspace(Jlo, Jhi, 10_000)
        m = brute_margins(sch, fr, J, sampling)
        if np.min(np.abs(m)) < ROUNDING:
            continue
        assert cert.linear_stable == bool(np.all(m > 0)), (sch, B, (Jlo, Jhi), cert, m.min())
        if not cert.linear_stable:
            assert brute_margins(sch, fr, np.array([cert.where]), sampling)[0] < 0, (sch, cert)
        assert cert.margin <= m.min() + 1e-9  # the margin found is at least as small as the grid's
        verdicts.append(cert.linear_stable)
    return verdicts


@pytest.mark.parametrize("loop", list(LOOPS))
def test_certificate_agrees_with_brute_force(loop):
    """The exact verdict equals np's eigenvalues on 10,000 inertias wherever their margin
    is not within rounding of zero, and ``where`` is unstable by the eigenvalues; both
    verdicts occur in every loop (Mallon's continuous linear loop is stable for every J,
    see below: there the unstable cases are Indri's)."""
    verdicts = agreement(loop, 24, seed=list(LOOPS).index(loop))
    assert len(verdicts) >= 20
    assert sum(verdicts) >= 4 and len(verdicts) - sum(verdicts) >= 4, verdicts


@pytest.mark.slow
@pytest.mark.parametrize("loop", list(LOOPS))
def test_certificate_agrees_with_brute_force_many(loop):
    """The same on 200 more designs per loop (about 1,000 in all, a few minutes)."""
    verdicts = agreement(loop, 200, seed=100 + list(LOOPS).index(loop))
    assert len(verdicts) >= 180 and 0.2 < np.mean(verdicts) < 0.9, np.mean(verdicts)


def test_routh_crossing_computed_by_hand():
    """Indri with its own Jhat, plant J: the frozen cubic (docs/design.md, "Indri"; rho = Jhat/J
    and d = B/J) has a2 = (Jhat (Kv + mu) + B)/J, a1 = Jhat (Kp + mu Kv)/J, a0 = Jhat mu Kp/J,
    so a2 a1 = a0 at J* = (Jhat (Kv + mu) + B)(Kp + mu Kv)/(mu Kp): stable below, unstable above."""
    Kp, Kv, mu, Jhat = 102.0, 1.0, 100.0, 0.02
    Jstar = (Jhat * (Kv + mu) + B1) * (Kp + mu * Kv) / (mu * Kp)
    assert 0.013 < Jstar < 0.052
    sch = Indri(Kp, Kv, mu, Jhat=Jhat)
    cert = certify(sch, TABLE1, (0.013, 0.052))
    assert not cert.linear_stable and cert.where > Jstar
    assert cert.crossings == pytest.approx([Jstar], rel=1e-14)
    assert cert.pole.real > 0 and "unstable at J = " in str(cert)
    assert certify(sch, TABLE1, (0.013, Jstar * (1 - 1e-9))).linear_stable
    above = certify(sch, TABLE1, (Jstar * (1 + 1e-9), 0.052))
    assert not above.linear_stable and above.crossings == ()
    # the plotted scan changes sign at the hand-derived crossing and its minimum is the margin's
    J, m = cert.scan
    k = int(np.flatnonzero(np.diff(m > 0))[0])
    assert J[k] <= Jstar <= J[k + 1] and m.min() >= cert.margin - 1e-12
    line = cert.plot().axes[0].lines[0]
    assert np.array_equal(line.get_xdata(), J) and np.array_equal(line.get_ydata(), m)
    # the polynomial of Indri's own frozen_polynomial agrees at the crossing
    _, a2, a1, a0 = sch.frozen_polynomial(Jstar, d=B1 / Jstar)
    assert a2 * a1 == pytest.approx(a0, rel=1e-12)


def test_known_inertia_poles_are_mu_and_the_pd_pair():
    """Indri with Jhat = J and no viscous friction: the poles are -mu and the roots of
    s^2 + Kv s + Kp at every J (docs/design.md, "Indri"), so the margin is min(1, Kv / (2 sqrt(Kp)))."""
    for Kp, Kv, mu in ((900.0, 30.0, 50.0), (400.0, 60.0, 10.0), (2500.0, 5.0, 300.0)):
        cert = certify(Indri(Kp, Kv, mu), viscous(0.0), (0.013, 0.052))
        assert cert.linear_stable and cert.where is None
        assert cert.margin == pytest.approx(min(1.0, Kv / (2 * math.sqrt(Kp))), rel=1e-9)
        assert str(cert).startswith("linear loop certified stable for all J in [0.013, 0.052] (continuous)")


def test_mallon_continuous_loop_is_stable_for_every_inertia():
    """Derived: with a = bhat/Jhat + L + n2/Jhat, Mallon's linear loop (r = 0) has
    a2 a1 - a0 = [a (a B + L n2) + n1 n2/Jhat + (B/J)(a B + L n2 + n1)] / J > 0, so it is
    Hurwitz for every J > 0 and positive gains, even 1000x off Jhat."""
    rng = np.random.default_rng(5)
    for _ in range(10):
        n1, n2, L = (float(np.exp(rng.uniform(-3, 6))) for _ in range(3))
        sch = Mallon(n1, n2, L, Jhat=0.02, bhat=0.05, model_friction=TABLE1)
        assert certify(sch, TABLE1, (2e-5, 20.0)).linear_stable


def test_exact_polynomial_tests_against_roots():
    """Routh (Hurwitz), Jury through the Moebius map (Schur) and Orlando's formula for the
    Hurwitz minor, in exact arithmetic, against np.roots on random polynomials."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        n = int(rng.integers(1, 7))
        roots = rng.normal(size=n) * 0.6 + 1j * rng.normal(size=n) * 0.6
        roots = np.concatenate([roots[: n // 2], roots[: n // 2].conj(), roots.real[n // 2 * 2:]])
        p = np.real(np.poly(roots))[::-1]  # lowest degree first
        q = [Fraction(float(c)) for c in p]
        r = np.roots(p[::-1])
        if np.min(np.abs(r.real)) > 1e-9:
            assert _hurwitz(q) == bool(np.all(r.real < 0))
        if np.min(np.abs(np.abs(r) - 1)) > 1e-9:
            assert _schur(q) == bool(np.all(np.abs(r) < 1))
        if n >= 2:
            pairs = [r[i] + r[j] for i in range(n) for j in range(i + 1, n)]
            orlando = (-1) ** (n * (n - 1) // 2) * np.prod(pairs).real
            D = _hurwitz_minor([int(c * 2**60) for c in q])
            assert float(D) / 2 ** (60 * (n - 1)) == pytest.approx(orlando, rel=1e-7, abs=1e-12)


def test_sampled_matrix_matches_the_drive_simulated():
    """The probed loop matrix iterated against (a) SampledController (no quantisation) with
    the plant stepped by scipy's expm of the continuous plant, and (b) the product's
    event-driven sampled simulator with a friction that has only its viscous part: equal
    to rounding over 400 samples from a 1 mrad offset, delays and filters included."""
    fr = viscous(B1)
    for sch in (Indri(900.0, 60.0, 50.0, Jhat=0.026), Mallon(0.4, 0.02, 150.0, Jhat=0.026, bhat=0.0809,
                                                               model_friction=TABLE1)):
        for s in (Sampling(1e-3), Sampling(1e-3, delay=1, velocity_filter=200.0), Sampling(2e-3, velocity_filter=100.0),
                  Sampling(1e-3, delay=1, observer="euler")):
            J, q0 = 0.04, 1e-3
            M = sampled_matrix(sch, fr, J, s)
            lin = sch.for_plant(Plant(J, fr)).linear_part()
            ctrl = SampledController(lin, s, q0, 0.0)
            X0 = np.array([q0, 0.0, *(float(c) for c in ctrl.c), q0] + [0.0] * (s.velocity_filter is not None)
                          + [0.0] * s.delay)
            Ad = expm(np.array([[0, 1, 0], [0, -B1 / J, 1 / J], [0, 0, 0]]) * s.Ts)
            sim = simulate(lin, Plant(J, fr), qr=0.0, q0=q0, horizon=400 * s.Ts, dt_out=s.Ts, sampling=s)
            X, x = X0.copy(), np.array([q0, 0.0])
            for k in range(400):
                assert abs(X[0] - x[0]) < 1e-11 * q0 and abs(X[1] - x[1]) < 1e-9 * q0
                assert abs(X[0] - sim.q[k]) < 1e-11 * q0
                x = (Ad @ np.array([x[0], x[1], float(ctrl.sample(x[0]))]))[:2]
                X = M @ X


def test_zoh_terms_and_their_enclosure():
    """The plant's ZOH over one sample, ``q+ = q + (Ts - B b1) v + b1 tau`` and
    ``v+ = (1 - B s/Ts) v + (s/Ts) tau``, against scipy's expm of the continuous plant, for
    no to heavy damping (both branches of r(x)); and the monotonicity of ``s`` in ``1/J``
    and of ``r = b1/s`` in ``x = B Ts/J`` that the trapezoid enclosure relies on."""
    for Ts in (1e-3, 4e-3):
        for B in (0.0, B1, 5.0, 80.0):
            fam = _Sampled(Indri(900.0, 60.0, 50.0, Jhat=0.026), viscous(B), Sampling(Ts))
            for J in (0.005, 0.013, 0.052, 0.5):
                Ad = expm(np.array([[0, 1, 0], [0, -B / J, 1 / J], [0, 0, 0]]) * Ts)
                s, b1 = fam.zoh(J)
                assert [Ts - B * b1, 1 - B * s / Ts, b1, s / Ts] == pytest.approx(
                    [Ad[0, 1], Ad[1, 1], Ad[0, 2], Ad[1, 2]], rel=1e-12)
    x = np.concatenate([np.geomspace(1e-9, 50, 20001), [1 - 1e-12, 1.0, 1 + 1e-12]])
    x.sort()
    r = _ratio(x)
    assert np.all(np.diff(r) >= 0) and r[0] == pytest.approx(0.5)
    assert _ratio(np.array([1 - 1e-12]))[0] == pytest.approx(_ratio(np.array([1.0]))[0], rel=1e-14)
    xs = np.array([1e-3, 0.3, 0.99, 1.5, 7.0])
    assert _ratio(xs) == pytest.approx(1 / -np.expm1(-xs) - 1 / xs, rel=1e-13)
    light = _Sampled(Indri(900.0, 60.0, 50.0, Jhat=0.026), viscous(B1), Sampling(1e-3))
    s_of_w = light.zoh(1 / np.geomspace(1, 1e4, 999))[0]
    assert np.all(np.diff(s_of_w) > 0)  # s = (Ts/B)(1 - e^-x), x = B Ts w


def test_sampled_loop_unstable_interval_and_result_object():
    """High gains at 1 kHz: Schur stability is lost at small J; the verdict names an
    unstable J (|z| > 1) and the crossing, the dict holds the contract's keys."""
    sch = Indri(4e4, 300.0, 300.0, Jhat=0.026)
    cert = certify(sch, TABLE1, (0.013, 0.052), sampling=Sampling(1e-3, delay=1))
    assert isinstance(cert, Certificate) and not cert.linear_stable and cert.loop == "sampled"
    assert abs(cert.pole) > 1 and 0.013 <= cert.where < cert.crossings[0]
    m = brute_margins(sch, TABLE1, np.geomspace(0.013, 0.052, 2000), Sampling(1e-3, delay=1))
    J = np.geomspace(0.013, 0.052, 2000)
    assert J[m < 0].max() == pytest.approx(cert.crossings[0], rel=2e-3)
    d = cert.to_dict()
    assert list(d)[:4] == ["linear_stable", "interval", "loop", "where"] and d["interval"] == [0.013, 0.052]
    assert str(cert).startswith("linear loop NOT stable for all J in [0.013, 0.052] (sampled): unstable at J = ")
    ok = certify(Indri(900.0, 60.0, 50.0, Jhat=0.026), TABLE1, (0.013, 0.052), sampling=Sampling(1e-3))
    assert ok.linear_stable and ok.to_dict()["where"] is None and 0 < ok.margin < 1


def test_sampled_boundary_just_outside_the_interval_is_resolved(monkeypatch):
    """The stability boundary 1e-5 (relative) outside the interval: the first enclosure
    over the whole interval is too coarse, the subdivided ones certify it; 1e-5 inside, the
    unstable end is named."""
    sch, s = Indri(4e4, 300.0, 300.0, Jhat=0.026), Sampling(1e-3, delay=1)
    (Jc,) = certify(sch, TABLE1, (0.013, 0.052), sampling=s).crossings
    J = np.geomspace(Jc * (1 + 1e-5), 0.052, 10_000)
    assert brute_margins(sch, TABLE1, J, s).min() > 1e-6
    tried = []
    certified_on = _Sampled._certified_on
    monkeypatch.setattr(_Sampled, "_certified_on", lambda self, a, b: tried.append(certified_on(self, a, b)) or tried[-1])
    assert certify(sch, TABLE1, (J[0], J[-1]), sampling=s).linear_stable
    assert tried[0] is False and len(tried) > 3 and tried.count(False) * 2 + 1 == len(tried)  # a binary tree
    bad = certify(sch, TABLE1, (Jc * (1 - 1e-5), 0.052), sampling=s)
    assert not bad.linear_stable and Jc * (1 - 1e-5) <= bad.where < Jc and abs(bad.pole) > 1
    assert "|z| = 1 + " in str(bad)


def test_bad_input():
    sch = Indri(900.0, 60.0, 50.0, Jhat=0.026)
    for ival in ((0.05, 0.01), (0.0, 0.05), (-1, 1), (0.01, float("inf")), ("a", 1), (1,)):
        with pytest.raises(InputError, match="interval"):
            certify(sch, TABLE1, ival)
    with pytest.raises(InputError, match="Jhat"):
        certify(Indri(900.0, 60.0, 50.0), TABLE1, (0.013, 0.052), sampling=Sampling(1e-3))
    with pytest.raises(InputError, match="Friction"):
        certify(sch, None, (0.013, 0.052))
    with pytest.raises(InputError, match="scheme"):
        certify("indri", TABLE1, (0.013, 0.052))
