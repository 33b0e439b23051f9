"""Inertia and friction from time series by multiple shooting (CasADi + IPOPT).

Model (docs/design.md, section 1), states ``x = (q, v)``::

    q' = v,     J v' = tau - F_f(v) - offset,     F_f(0) in [-Fs_-, +Fs_+] (stick)

A dynamic fit is four things, each in its own module:

* :mod:`.problem`: *what* is fitted (records, friction model, free and fixed
  parameters, the data-driven start);
* :mod:`.model`: the discrete plant the fit steps (the exact set-valued law's
  Moreau-Jean time stepping with a smoothing width, or the tanh-smoothed law by RK4);
* :mod:`.nlp`: *how* it is transcribed (multiple shooting, IPOPT, covariance);
* :mod:`.solve`: how it is driven to the answer (the homotopy in the smoothing
  width, the exact check with the event-driven simulator);

and beside them :mod:`.result` (table, report, validation, plot), :mod:`.protocol` (the
open-loop exact-simulation score a model is judged by) and :mod:`.cli` (``frictune
identify dynamic``). The public names (``fit_dynamic``, ``DynamicFit``,
``DynamicProblem``) are importable from :mod:`frictune.identify`.
"""
