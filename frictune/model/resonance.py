"""The axis's first resonance: motor and load coupled by a spring and a damper (two masses).

With ``J = Jm + Jl`` the axis's total inertia (the inertia the rigid model has), the load
to motor ratio ``r = Jl / Jm``, the reduced inertia ``J_red = Jm Jl / J``, the spring
``k = w_r^2 J_red`` and the damper ``c = 2 zeta sqrt(k J_red)`` (``w_r`` the first
resonance, ``zeta`` its damping), friction and viscous ``B`` on the motor side::

    Jm qm'' = tau - B qm' - k (qm - ql) - c (qm' - ql')
    Jl ql'' =             k (qm - ql) + c (qm' - ql')

The encoder reads ``qm`` (collocated) or ``ql``. Seen from the motor the axis has its
antiresonance at ``w_a = sqrt(k / Jl) = w_r / sqrt(1 + r)`` and its resonance at ``w_r``;
below both it is the rigid ``1 / (J s^2 + B s)``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validate import list_items, parse_pairs, real_text

__all__ = ["Resonance", "ENCODERS", "shaft_torque"]

#: where the encoder sits
ENCODERS = ("motor", "load")
_UNITS = {"hz": 2 * math.pi, "rad/s": 1.0}
#: the first resonances [rad/s] the option takes: from the frequency grid's start to 1 MHz (the model: up to 1 MHz)
W_RANGE = (0.1, 2 * math.pi * 1e6)


def shaft_torque(k, c, qm, vm, ql, vl):
    """The torque ``k (qm - ql) + c (qm' - ql')`` the coupling passes from motor to load
    (numbers or arrays; compiled as it stands by :mod:`frictune.simulation.engine`)."""
    return k * (qm - ql) + c * (vm - vl)


@dataclass(frozen=True)
class Resonance:
    """The first resonance of a two-mass axis.

    Parameters
    ----------
    frequency : float
        First resonance ``w_r`` [rad/s].
    damping : float
        Its damping ratio ``zeta``, in (0, 1).
    ratio : float
        Load to motor inertia ``Jl / Jm`` (> 0).
    encoder : {"motor", "load"}
        Where the position is measured.
    """

    frequency: float
    damping: float = 0.05
    ratio: float = 1.0
    encoder: str = "motor"

    def __post_init__(self) -> None:
        w, z, r = (float(self.frequency), float(self.damping), float(self.ratio))
        if not (math.isfinite(w) and w > 0):
            raise InputError(f"--resonance: the frequency must be positive and finite, got {self.frequency!r}")
        if w > W_RANGE[1]:
            raise InputError(f"--resonance: {w / (2 * math.pi):.3g} Hz is above {W_RANGE[1] / (2 * math.pi):.3g} Hz "
                             "(no drive resolves a shaft above 1 MHz): check the unit")
        if not (0 < z < 1):
            raise InputError(f"--resonance: zeta must be in (0, 1), got {self.damping!r}")
        if not (math.isfinite(r) and r > 0):
            raise InputError(f"--resonance: ratio (load / motor inertia) must be positive, got {self.ratio!r}")
        if self.encoder not in ENCODERS:
            raise InputError(f"--resonance: encoder must be one of {', '.join(ENCODERS)}, got {self.encoder!r}")
        object.__setattr__(self, "frequency", w)
        object.__setattr__(self, "damping", z)
        object.__setattr__(self, "ratio", r)

    @classmethod
    def parse(cls, text: str) -> "Resonance":
        """``"100Hz"``, ``"628rad/s,zeta=0.05,ratio=1,encoder=load"`` (the option's spelling)."""
        parts = list_items(text, "--resonance", "100Hz,zeta=0.05") if str(text).strip() else []
        if not parts:
            raise InputError("--resonance: give a frequency, e.g. 100Hz[,zeta=0.05,ratio=1,encoder=motor]")
        m = re.fullmatch(r"([-+0-9.eE]+)\s*(hz|rad/s)", parts[0], flags=re.IGNORECASE)
        if m is None:
            raise InputError(f"--resonance {parts[0]!r}: give the frequency with its unit, Hz or rad/s (e.g. 100Hz)")
        try:
            kw: dict = {"frequency": float(m.group(1)) * _UNITS[m.group(2).lower()]}
        except ValueError:
            raise InputError(f"--resonance {parts[0]!r}: {m.group(1)!r} is not a number") from None

        def value(raw: str, where: str):
            return raw if where.endswith("encoder") else real_text(raw, where)

        pairs = parse_pairs(",".join(parts[1:]).lower(), "--resonance", ("zeta", "ratio", "encoder"), value,
                            unknown="is not one of zeta=, ratio=, encoder=", example="zeta=0.05")
        names = {"zeta": "damping", "ratio": "ratio", "encoder": "encoder"}
        kw.update({names[k]: v for k, v in pairs.items()})
        if 0 < kw["frequency"] < W_RANGE[0]:  # the user's axis; a card's sweep may go lower
            raise InputError(f"--resonance {parts[0]!r}: below {W_RANGE[0] / (2 * math.pi):.3g} Hz, where the "
                             "frequency analysis starts (0.1 rad/s): check the unit")
        return cls(**kw)

    def inertias(self, J: float) -> tuple[float, float]:
        """``(Jm, Jl)`` of a total inertia ``J``."""
        Jm = J / (1.0 + self.ratio)
        return Jm, J - Jm

    def coupling(self, J):
        """Spring ``k`` [N m/rad] and damper ``c`` [N m s/rad] at total inertia ``J`` (a
        number or an array)."""
        Jm, Jl = self.inertias(J)
        Jr = Jm * Jl / J
        k = self.frequency**2 * Jr
        return k, 2.0 * self.damping * np.sqrt(k * Jr)

    def shaft(self, J):
        """The torque the coupling passes from motor to load at total inertia ``J``, as a
        function ``(qm, vm, ql, vl) -> k (qm - ql) + c (qm' - ql')`` (``k``, ``c`` computed once)."""
        k, d = self.coupling(J)
        return lambda qm, vm, ql, vl: shaft_torque(k, d, qm, vm, ql, vl)

    def antiresonance(self, J: float) -> float:
        """The undamped antiresonance ``sqrt(k / Jl)`` [rad/s] seen from the motor."""
        k, _ = self.coupling(J)
        return math.sqrt(k / self.inertias(J)[1])

    def state_space(self, J: float, B: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, b, c)`` of the state ``(qm, qm', ql, ql')`` with input ``tau`` and output the
        encoder's position."""
        Jm, Jl = self.inertias(J)
        k, d = self.coupling(J)
        A = np.array([[0.0, 1.0, 0.0, 0.0],
                      [-k / Jm, -(B + d) / Jm, k / Jm, d / Jm],
                      [0.0, 0.0, 0.0, 1.0],
                      [k / Jl, d / Jl, -k / Jl, -d / Jl]])
        b = np.array([0.0, 1.0 / Jm, 0.0, 0.0])
        c = np.array([1.0, 0.0, 0.0, 0.0]) if self.encoder == "motor" else np.array([0.0, 0.0, 1.0, 0.0])
        return A, b, c

    def describe(self) -> str:
        return (f"first resonance {self.frequency / (2 * math.pi):.4g} Hz, zeta {self.damping:g}, "
                f"load/motor inertia {self.ratio:g}, encoder on the {self.encoder}")

    def to_dict(self) -> dict:
        return {"frequency_hz": self.frequency / (2 * math.pi), "damping": self.damping, "ratio": self.ratio,
                "encoder": self.encoder}
