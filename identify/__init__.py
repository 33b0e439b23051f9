"""Friction and inertia identification (``frictune.identify``).

Static fits from steady-state (velocity, torque) pairs (a CasADi model with exact
derivatives, solved by a bounded Newton iteration with IPOPT as the fallback) and dynamic
fits from time series by multiple shooting (a CasADi NLP solved by IPOPT).
"""

from .readers import StaticData, read_csv_table, read_emps, read_epos, read_static, steady_plateaus
from .static import FitColumn, StaticFit, fit_static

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
]

# --- dynamic identification (identify/dynamic.py, identify/timeseries.py) ---------------
from .dynamic import DynamicFit, DynamicProblem, fit_dynamic  # noqa: E402
from .timeseries import TimeSeries, emps_record, read_timeseries  # noqa: E402

__all__ += ["fit_dynamic", "DynamicFit", "DynamicProblem", "TimeSeries", "read_timeseries", "emps_record"]
