"""Friction and inertia identification (``frictune.identify``).

Static fits from steady-state (velocity, torque) pairs (a CasADi model with exact
derivatives, solved by a bounded Newton iteration with IPOPT as the fallback) and dynamic
fits from time series by multiple shooting (a CasADi NLP solved by IPOPT). The parts:
:mod:`.readers` (measurements from files), :mod:`.models` (the friction models both fits
use), :mod:`.static` and :mod:`.dynamic` (the two fits), :mod:`.cli` (``frictune identify``).
"""

from .dynamic.problem import DynamicProblem
from .dynamic.result import DynamicFit
from .dynamic.solve import fit_dynamic
from .readers.steady import StaticData, read_csv_table, read_emps, read_epos, read_static, steady_plateaus
from .readers.timeseries import TimeSeries, emps_record, read_timeseries
from .static.fit import FitColumn, StaticFit, fit_static

__all__ = [
    "StaticData",
    "read_static",
    "read_csv_table",
    "read_epos",
    "read_emps",
    "steady_plateaus",
    "fit_static",
    "StaticFit",
    "FitColumn",
    "fit_dynamic",
    "DynamicFit",
    "DynamicProblem",
    "TimeSeries",
    "read_timeseries",
    "emps_record",
]
