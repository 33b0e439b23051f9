"""The two-mass axis in the time domain: the batch simulator against an accurate integration
of the same equations, a stiff shaft against the rigid axis, and the verification that runs
every move on it."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from frictune.cli import main
from frictune.model.friction import Friction
from frictune.model.resonance import Resonance
from frictune.model.sampling import Sampling
from frictune.model.schemes import Indri, Plant
from frictune.simulation.batch import simulate_batch
from frictune.tune import Spec, TuneProblem, verify
from frictune.tune.verify import variant_step

TABLE1 = Friction.preset("table1")
VISCOUS = Friction.symmetric(0.0, 0.0, 0.01, 1.0, B=0.05)  # no Coulomb friction: a linear axis


def _reference(sch, res, J, qr, t):
    """The closed loop on the two-mass axis (the resonance's own state space), DOP853 at 1e-10."""
    A, b, _ = res.state_space(J, 0.05)

    def rhs(_, x):
        c = tuple(x[4:])
        tau = float(sch.torque(x[0], x[1], c, qr))
        return np.r_[A @ x[:4] + b * tau, [float(d) for d in sch.controller_rhs(x[0], x[1], c, qr, excess=0.0)]]

    x0 = np.r_[np.zeros(4), [float(c) for c in sch.initial_state(0.0, 0.0, qr)]]
    return solve_ivp(rhs, (0, t[-1]), x0, method="DOP853", rtol=1e-10, atol=1e-14, t_eval=t).y[0]


def test_the_batch_two_mass_axis_converges_to_the_accurate_solution_at_first_order():
    """A fast design on a lightly damped 100 Hz shaft: the error halves with the step and is
    0.1 % of the move at 0.1 ms (a shaft updated after the motor moved, anti-damped, fails)."""
    J, qr = 0.052, 1e-3
    res = Resonance(2 * math.pi * 100, 0.05, 1.0)
    sch = Indri(1902.0, 92.1, 79.9, Jhat=0.026).for_plant(Plant(J, VISCOUS))
    t = np.linspace(0.0, 1.0, 1001)
    ref = _reference(sch, res, J, qr, t)
    err = {}
    for dt in (1e-4, 5e-5):
        q = simulate_batch(sch, Plant(J, VISCOUS), qr=qr, horizon=1.0, dt=dt, resonance=res, dt_out=1e-3).q[0]
        err[dt] = np.max(np.abs(q - ref)) / qr
    assert err[1e-4] < 2e-3, err
    assert 1.7 < err[1e-4] / err[5e-5] < 2.3, err


def test_a_stiff_shaft_is_the_rigid_axis():
    """With friction: a 1 kHz shaft gives the rigid axis's moves (the motor carries the load)."""
    sch = Indri(900.0, 60.0, 50.0, Jhat=0.026, tau_max=2.869)
    res = Resonance(2 * math.pi * 1000, 0.05, 1.0)
    dt = variant_step(res, None)
    qr = np.array([1.0, -0.01])
    rigid = simulate_batch(sch, Plant(0.026, TABLE1), qr=qr, horizon=0.6, dt=dt).metrics()
    shaft = simulate_batch(sch, Plant(0.026, TABLE1), qr=qr, horizon=0.6, dt=dt, resonance=res).metrics()
    assert np.allclose(shaft.settling_time, rigid.settling_time, rtol=0.02)
    assert np.allclose(shaft.ise, rigid.ise, rtol=0.02)


def test_the_step_resolves_the_resonance():
    res = Resonance(2 * math.pi * 100)
    assert variant_step(res, Sampling(Ts=1e-3)) == pytest.approx(2e-4)  # 5 substeps, w dt = 0.126
    with pytest.raises(Exception, match="does not resolve"):
        simulate_batch(Indri(900.0, 60.0, 50.0), Plant(0.026, TABLE1), horizon=0.1, dt=1e-3, resonance=res)


@pytest.fixture(scope="module")
def drive():
    return Sampling(Ts=1e-3, counts=65536)


def test_verification_runs_every_move_on_the_two_mass_axis(drive):
    """A fast design passes its rigid verification; with the encoder on the load behind a
    20 Hz shaft its moves diverge or hunt there, and the verification says so."""
    gains = {"Kp": 4900.0, "Kv": 140.0, "mu": 70.0}
    kw = dict(Jhat=0.026, moves=[0.01, 1.0], sampling=drive, spec=Spec(max_sensitivity=None))
    rigid = verify(TuneProblem("indri", TABLE1, [0.013, 0.052], **kw), gains, dense=False, sampling=drive)
    assert rigid.passed and "variant_passed" not in rigid.table
    axis = Resonance(2 * math.pi * 20, 0.05, 1.0, "load")
    two = verify(TuneProblem("indri", TABLE1, [0.013, 0.052], resonance=axis, **kw), gains, dense=False,
                 sampling=drive, label="fast design")
    t = two.table
    assert two.label == "fast design" and two.variant == "on the two-mass axis"  # the design's name is kept
    assert not two.passed and not t.variant_passed.any()
    assert all(("on the two-mass axis: diverges" in r or "on the two-mass axis: hunting" in r
                or "on the two-mass axis: not in its" in r) for r in t.reason), t.reason.tolist()
    assert f"on the two-mass axis (exact sampled simulator): {len(t)} failed" in two.summary()
    assert all(r.endswith("(exact sampled simulator)") for r in t.variant_reason), t.variant_reason.tolist()


def test_simulate_takes_the_resonance(tmp_path, capsys):
    """The two-mass axis runs on the exact simulator, the drive's loop and the continuous
    one (the reference engine's), and on the batch one when asked."""
    out = tmp_path / "r.json"
    args = ["simulate", "--scheme", "indri", "--gains", "Kp=1902,Kv=92.1,mu=79.9", "--jhat", "0.026",
            "--inertia", "0.052", "--step", "0.01", "--horizon", "1", "--resonance", "100Hz"]
    assert main(args + ["--sample-time", "0.001", "--out", str(out)]) == 0
    std = capsys.readouterr()
    assert "first resonance 100 Hz" in std.out and "(exact;" in std.out and "batch simulator" not in std.err
    import json

    doc = json.loads(out.read_text())
    assert doc["task"]["resonance"]["frequency_hz"] == pytest.approx(100) and doc["task"]["simulator"] == "exact"
    assert main(args) == 0
    std = capsys.readouterr()
    assert "(exact; continuous" in std.out and "note" not in std.err
    assert main(args + ["--simulator", "batch"]) == 0
    assert "(batch; continuous" in capsys.readouterr().out
