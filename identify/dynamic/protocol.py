"""What an identified model predicts: the open-loop simulation score of a record.

A friction model is used by simulating it. The score here runs the *measured* torque of a
record through the identified plant with the exact, set-valued friction of
:func:`frictune.simulation.simulate.simulate_held` (stick holds ``v = 0`` exactly, breakaway above
``Fs``; the torque held over each sample as a drive applies it) and compares the
simulated position with the measured one. It shares nothing with a fit's smoothed model
or its discretisation, so it is the check of what the fit claims.

This is the EMPS protocol of the nonlinear system identification benchmarks (estimate on
``DATA_EMPS``, simulate the position open loop from the measured force ``gtau * vir`` over
``DATA_EMPS_PULSES``, report ``1000 x`` the RMSE of the position in metres, i.e. in mm,
skipping the first 20 samples). The simulation starts from the measured position and
the forward-difference velocity of the first two samples, and integrates at 1/20 of the
sample step (``PER``). With the published IDIM-LS parameters of the EMPS description
(M 95.1089, Fv 203.5034, Fc 20.3935, offset -3.1648) it gives 5.28 mm on DATA_EMPS and
8.39 mm on DATA_EMPS_PULSES
(`tests/test_identify_exact.py::test_protocol_reproduces_the_published_idim_ls_scores`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from frictune.errors import InputError
from frictune.model.friction import Friction
from frictune.model.schemes import Plant

from ..readers.timeseries import SAMPLING_TOL, TimeSeries

__all__ = ["SimulationScore", "simulate_record", "simulation_score", "check_validation_record", "SKIP", "PER"]

#: Samples left out at the start of the error (the protocol's transient window).
SKIP = 20
#: Integration points per sample (the protocol simulates at 1/20 of the sample step).
PER = 20


def initial_velocity(rec: TimeSeries) -> float:
    """The protocol's initial velocity: measured, else ``(q[1] - q[0]) / dt``."""
    if rec.v is not None:
        return float(rec.v[0])
    return float((rec.q[1] - rec.q[0]) / (rec.t[1] - rec.t[0]))


def simulate_record(J: float, friction: Friction, rec: TimeSeries, per: int = PER, x0=None) -> dict:
    """Run a record's measured torque through the plant with exact stick-slip friction.

    Parameters
    ----------
    J : float
        Inertia (or mass).
    friction : Friction
        Friction model (exact, set-valued at rest; its offset is a constant load).
    rec : TimeSeries
        Supplies the torque (held over each sample), the time step and the initial state
        (measured position, :func:`initial_velocity`).
    per : int
        Integration output points per sample.
    x0 : (q0, v0), optional
        Another initial state (e.g. a fit's own).

    Returns
    -------
    dict
        ``t``, ``q``, ``v`` at the record's samples and ``events`` (stick, breakaway,
        reversal times).
    """
    from frictune.simulation.simulate import simulate_held

    q0, v0 = (float(rec.q[0]), initial_velocity(rec)) if x0 is None else (float(x0[0]), float(x0[1]))
    res = simulate_held(Plant(float(J), friction), rec.tau, rec.dt, q0, v0, per=per)
    n = len(rec)
    return {"t": rec.t, "q": res.q[::per][:n], "v": res.v[::per][:n], "events": res.events}


@dataclass
class SimulationScore:
    """Open-loop exact-simulation error of a model on one record.

    Attributes
    ----------
    record : str
        Which record.
    rmse : float
        RMS position error after the first ``skip`` samples [position units].
    relerr : float
        ``100 ||q - q_sim|| / ||q||`` over the same samples [%] (EMPS eq. 11).
    skip, per : int
        Samples left out at the start; integration points per sample.
    events : int
        Friction events (stick, breakaway, reversal) of the simulation.
    t, q, q_sim : ndarray
        Time, measured and simulated position at every sample.
    """

    record: str
    rmse: float
    relerr: float
    skip: int
    per: int
    events: int
    t: np.ndarray = field(repr=False)
    q: np.ndarray = field(repr=False)
    q_sim: np.ndarray = field(repr=False)

    @property
    def score(self) -> float:
        """``1000 x rmse``: the protocol's figure (mm for a record in metres)."""
        return 1000.0 * self.rmse

    def summary(self) -> dict:
        """The numbers, for JSON."""
        return {"record": self.record, "rmse": self.rmse, "score_x1000": self.score, "relerr_position": self.relerr,
                "skip": self.skip, "per": self.per, "events": self.events,
                "simulator": "exact event-driven, held torque (frictune.simulation.simulate.simulate_held)"}

    def __str__(self) -> str:
        return (f"{self.record}: open-loop exact simulation from the measured torque, position RMSE "
                f"{self.score:.4g} x 1e-3 (mm for metres) after {self.skip} samples, relative error "
                f"{self.relerr:.3g} %, {self.events} friction events")


def simulation_score(J: float, friction: Friction, rec: TimeSeries, skip: int = SKIP, per: int = PER) -> SimulationScore:
    """The protocol score of a model on a record (see the module docstring).

    Raises
    ------
    InputError
        A record not longer than the ``skip`` window.
    """
    if len(rec) <= skip + 1:
        raise InputError(f"{rec.name}: {len(rec)} samples, not longer than the {skip}-sample window the simulation "
                         "score leaves out; use a longer record")
    sim = simulate_record(J, friction, rec, per)
    e = sim["q"][skip:] - rec.q[skip:]
    rmse = float(np.sqrt(np.mean(e ** 2)))
    rel = float(100.0 * np.linalg.norm(e) / max(np.linalg.norm(rec.q[skip:]), 1e-300))
    return SimulationScore(rec.name, rmse, rel, skip, per, len(sim["events"]), rec.t, rec.q, sim["q"])


def check_validation_record(estimation: TimeSeries, validation: TimeSeries, skip: int = SKIP) -> None:
    """A validation record must share the estimation record's units and sampling.

    Raises
    ------
    InputError
        Other units (when both records state theirs), another sample time (beyond
        ``SAMPLING_TOL``), or a record not longer than the ``skip`` window.
    """
    for key in ("t", "q", "tau"):
        a, b = estimation.units.get(key), validation.units.get(key)
        if a and b and a != b:
            raise InputError(f"{validation.name}: column '{validation.col(key)}' is in [{b}], the estimation record "
                             f"{estimation.name} in [{a}]; convert the validation record to the same units")
        if bool(a) != bool(b):  # one record states its unit, the other not: a match cannot be told
            raise InputError(f"{validation.name}: column '{validation.col(key)}' " + (
                f"states no unit, the estimation record {estimation.name} is in [{a}]" if a else
                f"is in [{b}], the estimation record {estimation.name} states none") + "; give both records in the "
                "same columns and units (a header such as 'q [m]')")
    d0, d1 = estimation.dt, validation.dt
    if abs(d1 / d0 - 1.0) > SAMPLING_TOL:
        raise InputError(f"{validation.name}: sampled every {d1:.6g} s, the estimation record every {d0:.6g} s; "
                         "resample the validation record to the same step")
    if len(validation) <= skip + 1:
        raise InputError(f"{validation.name}: {len(validation)} samples, not longer than the {skip}-sample window "
                         "the simulation score leaves out; use a longer record")
