"""EMPS-like synthetic experiments with exact stick-slip, for sweeps and tests.

A record is the exact event-driven simulation (:func:`frictune.simulation.simulate.simulate_held`)
of a mass with Coulomb + viscous friction and an offset under a multisine force, its
position quantised like an incremental encoder and optionally noisy. Parameters are drawn
in physical ranges around the EMPS estimates (mass 50-150 kg, Coulomb 10-30 N, viscous
100-300 N s/m, offset -5..5 N). Each record starts at rest under a force inside the stick
band, so the measured start (position, first-difference velocity 0) is the true one.
"""

from __future__ import annotations

import numpy as np

from frictune.model.friction import Friction
from frictune.model.schemes import Plant

from .timeseries import TimeSeries

__all__ = ["emps_like_record", "RANGES"]

#: Parameter ranges (uniform): mass [kg], Coulomb [N], viscous [N s/m], offset [N].
RANGES = {"J": (50.0, 150.0), "Fc": (10.0, 30.0), "B": (100.0, 300.0), "offset": (-5.0, 5.0)}


def emps_like_record(rng: np.random.Generator, n: int = 3000, dt: float = 1e-3, resolution: float = 1e-6,
                     noise: float = 0.0, name: str = "synthetic") -> tuple[TimeSeries, float, Friction]:
    """One synthetic record and the parameters that made it.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the parameters, the multisine phases and the noise.
    n, dt : int, float
        Samples and sample time [s].
    resolution : float
        Encoder quantisation of the position [m] (0: none).
    noise : float
        Standard deviation of white position noise added before quantisation [m].

    Returns
    -------
    record, J, friction
    """
    draw = {k: rng.uniform(*r) for k, r in RANGES.items()}
    fr = Friction.symmetric(draw["Fc"], draw["Fc"], 1.0, 1.0, draw["B"], draw["offset"])
    t = np.arange(n) * dt
    freqs = np.array([0.3, 0.7, 1.3, 2.1, 3.7])  # Hz: slow reversals with long stick phases and fast content
    phases = rng.uniform(0.0, 2 * np.pi, freqs.size)
    tau = draw["offset"] + 0.9 * draw["Fc"] * np.sin(2 * np.pi * freqs[:, None] * t + phases[:, None]).sum(axis=0)
    tau[:50] = draw["offset"] + 0.5 * draw["Fc"]  # at rest, inside the stick band
    res = simulate_held_positions(Plant(draw["J"], fr), tau, dt)
    q = res + noise * rng.standard_normal(n)
    if resolution > 0:
        q = np.round(q / resolution) * resolution
    return TimeSeries(t, q, tau, None, name, units={"t": "s", "q": "m", "tau": "N"}), draw["J"], fr


def simulate_held_positions(plant: Plant, tau: np.ndarray, dt: float) -> np.ndarray:
    """Exact positions at the samples under the held force (from rest at 0)."""
    from frictune.simulation.simulate import simulate_held

    return simulate_held(plant, tau, dt, 0.0, 0.0, per=1).q[: tau.size]
