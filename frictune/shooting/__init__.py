"""The multiple-shooting core both NLPs are built on: the tuning's (:mod:`frictune.tune.transcription`)
and the dynamic identification's (:mod:`frictune.identify.dynamic.nlp`).

Apart from either physical problem:

- :mod:`.method`: how a problem is transcribed and solved (how its time axis is cut into
  shooting intervals, the smoothing homotopy's widths, the integration substeps);
- :mod:`.homotopy`: the homotopy driver, the stages from the widest smoothing to the last
  with the problem's own stopping rule;
- :mod:`.blocks`: one interval's derivative blocks (constraint Jacobian, Lagrangian Hessian
  triangle, Gauss-Newton triangle, gradient) and their scatter into the global sparse
  matrices.
"""

from .blocks import interval_derivatives, scatter
from .homotopy import Stage, homotopy
from .method import FitMethod, Method, TuneMethod

__all__ = ["Method", "TuneMethod", "FitMethod", "homotopy", "Stage", "interval_derivatives", "scatter"]
