"""Inertia and friction from time series by multiple shooting (CasADi + IPOPT).

Model (docs/design.md, section 1), states ``x = (q, v)``::

    q' = v,     J v' = tau - F_f(v) - offset,     F_f(0) in [-Fs_-, +Fs_+] (stick)

A dynamic fit is four things, each in its own module:

* :mod:`.dynamic_problem`: *what* is fitted (records, friction model, free and fixed
  parameters, the data-driven start);
* :mod:`.dynamic_model`: the discrete plant the fit steps (the exact set-valued law's
  Moreau-Jean time stepping with a smoothing width, or the tanh-smoothed law by RK4);
* :mod:`.dynamic_nlp`: *how* it is transcribed (multiple shooting, IPOPT, covariance);
* :mod:`.dynamic_solve`: how it is driven to the answer (the homotopy in the smoothing
  width, the exact check with the event-driven simulator);
* :mod:`.dynamic_result`: the result (table, report, validation, plot), and
  :mod:`.protocol`: the open-loop exact-simulation score a model is judged by.

This module is the public face: ``fit_dynamic``, ``DynamicFit``, ``DynamicProblem``.
"""

from .dynamic_model import LAWS, relative_error, simulate
from .dynamic_problem import DynamicProblem, initial_guess
from .dynamic_result import DynamicFit
from .dynamic_solve import EXACT_TOL, HOMOTOPY, default_model, fit_dynamic
from .protocol import SimulationScore, simulation_score

__all__ = ["DynamicProblem", "DynamicFit", "fit_dynamic", "initial_guess", "simulate", "relative_error", "LAWS",
           "HOMOTOPY", "EXACT_TOL", "default_model", "SimulationScore", "simulation_score"]
