"""Sampled-data loop (Ts, encoder quantisation, hold, delay) against the continuous one."""

import numpy as np
import pytest

from frictune.simulation.batch import simulate_batch
from frictune.cli import main
from frictune.errors import InputError
from frictune.model.sampling import Sampling, linear_poles, realisability
from frictune.model.schemes import Indri, Mallon, table1_plant
from frictune.simulation.simulate import simulate

PLANT = table1_plant()


@pytest.mark.parametrize("sch", [Mallon(0.4, 0.02, 150.0), Indri(900.0, 60.0, 50.0)], ids=str)
def test_sampled_converges_to_continuous_first_order(sch):
    """Ideal encoder, no delay: the gap to the exact continuous response (event-driven)
    halves when Ts halves (zero-order hold: first order in Ts)."""
    gaps = []
    for Ts in (4e-3, 2e-3, 1e-3):
        ref = simulate(sch, PLANT, qr=1.0, horizon=1.5, dt_out=Ts / 10)
        b = simulate_batch(sch, PLANT, qr=1.0, horizon=1.5, dt=Ts / 10, sampling=Sampling(Ts))
        gaps.append(np.max(np.abs(b.q[0] - ref.q)))
    rates = np.array(gaps[:-1]) / np.array(gaps[1:])
    assert np.all((1.6 < rates) & (rates < 2.5)), (gaps, rates)
    assert gaps[-1] < 0.02


def test_sampled_event_driven_and_batch_agree():
    """Both simulators run the same discrete controller; the batch plant substep
    (Ts/20) is first order, the event-driven plant exact between samples."""
    for sch in (Mallon(0.4, 0.02, 150.0), Indri(900.0, 60.0, 50.0)):
        s = Sampling(1e-3, counts=65536)
        ev = simulate(sch, PLANT, qr=1.0, horizon=1.0, dt_out=1e-4, sampling=s)
        b = simulate_batch(sch, PLANT, qr=1.0, horizon=1.0, dt=5e-5, sampling=s)
        assert np.max(np.abs(ev.q - b.q[0, ::2])) < 2e-3
        assert ev.metrics().stuck == b.result(0).metrics().stuck


def test_fast_observer_verifies_continuous_but_not_sampled():
    """docs/design.md, hard numerics: n1 ~ 400, n2 ~ 20, L ~ 16,000 is fine in continuous
    time and useless at 1 kHz with a forward-Euler observer."""
    sch = Mallon(400.0, 20.0, 16000.0)
    cont = simulate_batch(sch, PLANT, qr=1.0, horizon=1.0, dt=2e-5).result(0).metrics()
    assert cont.settling_time is not None and cont.settling_time < 0.5 and not cont.stuck and not cont.diverged
    s = Sampling(1e-3, observer="euler")
    samp = simulate_batch(sch, PLANT, qr=1.0, horizon=1.0, dt=1e-4, sampling=s).result(0).metrics()
    assert samp.diverged and samp.settling_time is None
    msgs = realisability(sch, PLANT, s)
    assert any("-1.6e+04" in m and "too fast" in m for m in msgs)
    assert any("forward-Euler observer is unstable" in m for m in msgs)
    # the seed's gains are realisable at 1 kHz
    assert realisability(Mallon(0.4, 0.02, 150.0), PLANT, s) == []


def test_linear_poles_match_the_frozen_polynomial():
    """Indri, no friction slope: the poles are the roots of the derived frozen cubic with
    d = B/J (viscous damping), an independent check of the numeric Jacobian."""
    sch = Indri(900.0, 60.0, 50.0)
    B = 0.5 * (PLANT.friction.positive.B + PLANT.friction.negative.B)
    poly = sch.for_plant(PLANT).frozen_polynomial(PLANT.J, d=B / PLANT.J)
    assert np.allclose(np.sort_complex(linear_poles(sch, PLANT)), np.sort_complex(np.roots(poly)), rtol=1e-6)


def test_quantisation_indri_hunts_inside_one_count():
    """2^12 counts/rev: Indri's differenced velocity and its integrating observer make the
    axis hunt, but the motion stays within one encoder count of the target."""
    res = 2 * np.pi / 4096
    b = simulate_batch(Indri(900.0, 60.0, 50.0), PLANT, qr=np.array([1.0, -1.0]), horizon=12.0, dt=1e-4,
                       sampling=Sampling(1e-3, counts=4096))
    m = b.metrics()
    for i in range(2):
        tail = b.t > 6.0
        assert np.ptp(b.q[i, tail]) < res and abs(m.final_error[i]) < res
        assert m.limit_cycle[i]  # repeated reversals inside the count: hunting, not convergence
    ideal = simulate_batch(Indri(900.0, 60.0, 50.0), PLANT, qr=1.0, horizon=3.0, dt=1e-4, sampling=Sampling(1e-3))
    assert abs(ideal.metrics().final_error[0]) < 1e-6


def test_quantisation_mallon_observer_hunts_at_coarse_resolution():
    """Mallon's observer turns every count into a jump of L*res in vhat, which flips the
    friction compensation: with 2^12 counts the loop hunts over many counts; with 2^16 it
    sticks within a count."""
    coarse = simulate_batch(Mallon(0.4, 0.02, 150.0), PLANT, qr=1.0, horizon=16.0, dt=2e-4,
                            sampling=Sampling(1e-3, counts=4096))
    fine = simulate_batch(Mallon(0.4, 0.02, 150.0), PLANT, qr=1.0, horizon=16.0, dt=2e-4,
                          sampling=Sampling(1e-3, counts=65536))
    tail = coarse.t > 8.0
    assert coarse.metrics().limit_cycle[0] and np.ptp(coarse.q[0, tail]) > 10 * 2 * np.pi / 4096
    assert not fine.metrics().limit_cycle[0] and np.ptp(fine.q[0, tail]) < 2 * np.pi / 65536


def test_delay_and_filter_run_and_bad_sampling_input():
    b = simulate_batch(Indri(400.0, 40.0, 30.0), PLANT, qr=1.0, horizon=1.0, dt=1e-4,
                       sampling=Sampling(1e-3, counts=65536, delay=1, velocity_filter=200.0))
    assert b.tau[0, 0] == 0.0 and not b.metrics().diverged[0]
    for kw in (dict(Ts=0), dict(Ts=1e-3, counts=1), dict(Ts=1e-3, delay=4), dict(Ts=1e-3, delay=1.5), dict(Ts=1e-3, delay=-1),
                   dict(Ts=1e-3, observer="rk4"),
               dict(Ts=1e-3, counts=100, resolution=1e-3)):
        with pytest.raises(InputError):
            Sampling(**kw)
    with pytest.raises(InputError, match="divide"):
        simulate_batch(Indri(400.0, 40.0, 30.0), PLANT, horizon=0.1, dt=3e-4, sampling=Sampling(1e-3))


def test_cli_sampled_simulation(capsys):
    assert main(["simulate", "--scheme", "mallon", "--gains", "n1=400,n2=20,L=16000", "--sample-time", "0.001",
                 "--observer", "euler", "--simulator", "batch", "--horizon", "0.5"]) == 0
    out, err = capsys.readouterr()
    assert "diverged           True" in out and "too fast" in err
    assert main(["simulate", "--scheme", "indri", "--encoder-counts", "4096"]) == 2
    assert "needs --sample-time" in capsys.readouterr().err


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("sch", [Mallon(2.34, 0.306, 585.0), Mallon(0.4, 0.02, 80.0), Indri(76.0, 14.4, 52.0)], ids=str)
def test_sampled_fast_plant_path_matches_dop853(sch, delay, monkeypatch):
    """The sampled loop's RK4 held-torque pieces (with located stops and reversals) agree
    with the general event-driven DOP853 path, taken when the friction slope is unbounded.
    Ideal encoder: with quantisation a 1e-9 difference can cross a count edge and change
    the loop (the floor is discontinuous), so that comparison would test chaos, not accuracy."""
    import frictune.model.friction as fr

    s = Sampling(1e-3, delay=delay)
    for J in (0.013, 0.052):
        fast = simulate(sch, table1_plant(J), qr=-1.0, horizon=2.0, dt_out=5e-4, sampling=s)
        with monkeypatch.context() as m:
            m.setattr(fr.StribeckSide, "max_slope", lambda self: float("inf"))
            ref = simulate(sch, table1_plant(J), qr=-1.0, horizon=2.0, dt_out=5e-4, sampling=s)
        assert np.max(np.abs(fast.q - ref.q)) < 1e-7
        assert np.max(np.abs(fast.v - ref.v)) < 1e-5
        assert [k for _, k in fast.events] == [k for _, k in ref.events]
