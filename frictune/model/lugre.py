"""Presliding: the LuGre friction model, whose limit of stiff bristles is the set-valued law.

The bristle deflection ``z`` [rad] obeys, with ``g(v)`` the Stribeck curve of the side
``v`` moves to (:func:`frictune.model.friction.stribeck_curve`, ``Fs``, ``Fc``, ``vs``,
``beta`` per direction)::

    z' = v - sigma0 |v| z / g(v)
    F  = sigma0 z + sigma1 z' + B v

At a constant speed ``z`` settles at ``sign(v) g(v) / sigma0`` and ``F`` is the Stribeck
curve with its viscous term; near rest the contact is a spring ``sigma0`` with damper
``sigma1``. ``sigma0`` comes from a presliding displacement ``x_p`` (the deflection at
breakaway, ``Fs / sigma0``; rad or encoder counts) and ``sigma1`` as a fraction ``zeta`` of
the bristle's critical damping ``2 sqrt(sigma0 J)``. As ``x_p -> 0`` the model tends to the
set-valued law of the rigid simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validate import parse_angle

__all__ = ["Presliding", "bristle_rate", "bristle_torque"]


def bristle_rate(z, v, g, sigma0):
    """``z' = v - sigma0 |v| z / g`` with ``g = g(v)`` the curve of the side ``v`` moves to
    (numbers or arrays; compiled as it stands by :mod:`frictune.simulation.engine`)."""
    return v - sigma0 * abs(v) * z / g


def bristle_torque(z, zdot, v, sigma0, sigma1, B):
    """The friction torque ``sigma0 z + sigma1 z' + B v`` of the bristles."""
    return sigma0 * z + sigma1 * zdot + B * v


@dataclass(frozen=True)
class Presliding:
    """LuGre presliding of an axis.

    Parameters
    ----------
    displacement : float
        Presliding displacement ``x_p = Fs / sigma0`` [rad] (``Fs`` the larger of the two
        sides'), > 0.
    damping : float
        ``sigma1`` as a fraction of the bristle's critical damping ``2 sqrt(sigma0 J)``, in (0, 1].
    """

    displacement: float
    damping: float = 0.1

    def __post_init__(self) -> None:
        x, z = float(self.displacement), float(self.damping)
        if not (math.isfinite(x) and x > 0):
            raise InputError(f"--presliding: the displacement must be positive and finite, got {self.displacement!r}")
        if not (0 < z <= 1):
            raise InputError(f"--presliding: damping must be in (0, 1], got {self.damping!r}")
        object.__setattr__(self, "displacement", x)
        object.__setattr__(self, "damping", z)

    @classmethod
    def parse(cls, text: str, count: float = 0.0) -> "Presliding":
        """``"10counts"`` (needs one encoder count [rad], ``count``) or ``"1e-4rad"``."""
        return cls(parse_angle(text, count, "--presliding"))

    def sigma0(self, friction) -> float:
        """Bristle stiffness [N m/rad]: the larger static friction over the displacement."""
        return float(max(np.max(friction.positive.Fs), np.max(friction.negative.Fs))) / self.displacement

    def frequency(self, friction, J) -> float:
        """The bristle spring's natural frequency ``sqrt(sigma0 / J)`` [rad/s] on the lightest
        inertia of ``J`` (what a fixed step must resolve)."""
        return math.sqrt(self.sigma0(friction) / float(np.min(J)))

    def sigma1(self, friction, J):
        """Bristle damping [N m s/rad] at inertia ``J`` (a number or an array)."""
        return 2.0 * self.damping * np.sqrt(self.sigma0(friction) * np.asarray(J, float))

    @staticmethod
    def bristle_step(z, v, g, sigma0, dt):
        """``z`` after ``dt`` at a frozen speed ``v`` and curve value ``g = g(v)``: the exact
        solution of the linear ODE, stable however stiff (``sigma0 |v| dt / g`` large)."""
        a = sigma0 * np.abs(v) / g
        with np.errstate(divide="ignore", invalid="ignore"):
            phi = np.where(a * dt > 1e-12, -np.expm1(-a * dt) / a, dt)
        return z + (v - a * z) * phi

    @staticmethod
    def force(z, z_new, v, sigma0, sigma1, dt):
        """``sigma0 z + sigma1 z'`` over a step (the viscous ``B v`` is the caller's)."""
        return sigma0 * z_new + sigma1 * (z_new - z) / dt

    def describe(self, count: float = 0.0) -> str:
        counts = f" ({self.displacement / count:.3g} counts)" if count > 0 else ""
        return f"LuGre presliding {self.displacement:.3g} rad{counts}, bristle damping {self.damping:g} of critical"

    def to_dict(self) -> dict:
        return {"displacement": self.displacement, "damping": self.damping}
