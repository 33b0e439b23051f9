"""Write ``table1_steady_state.csv``: a Table-1-style steady-state friction data set.

The friction is the seed's Table 1 (``Friction.preset("table1")``: asymmetric, beta = 1).
Speeds: 25 per direction, log-spaced from 0.01 to 3 rad/s (dense in the Stribeck region,
as a careful experiment would be). Torque = F_f(v) + Gaussian noise, standard deviation
0.004 N m (about 1 % of Fc; a drive's torque measurement after averaging a steady run),
independent per point, seed 20061402. Re-run to reproduce the file bit for bit::

    python data/make_table1_data.py            # writes data/table1_steady_state.csv
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from frictune.model.friction import Friction

SEED = 20061402
NOISE_STD = 0.004  # N m
SPEEDS = np.geomspace(0.01, 3.0, 25)  # rad/s, per direction
OUT = Path(__file__).resolve().parent / "table1_steady_state.csv"


def make(seed: int = SEED, noise_std: float = NOISE_STD, speeds: np.ndarray = SPEEDS,
         friction: Friction | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Velocities [rad/s] (positive then negative) and torques [N m] of the data set."""
    f = friction or Friction.preset("table1")
    v = np.concatenate([speeds, -speeds])
    tau = f.sliding(v) + np.random.default_rng(seed).normal(0.0, noise_std, v.size)
    return v, tau


def write(path: Path = OUT) -> Path:
    v, tau = make()
    lines = ["velocity [rad/s],torque [N m]"] + [f"{a:.6f},{b:.6f}" for a, b in zip(v, tau)]
    path.write_text("\n".join(lines) + "\n")
    return path


if __name__ == "__main__":
    print(f"wrote {write(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT)}")
