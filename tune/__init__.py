"""Robust gain tuning over inertia (and friction) uncertainty sets (``frictune.tune``).

>>> from frictune.tune import tune                       # doctest: +SKIP
>>> res = tune("mallon", "table1", "0.013:0.052:5", settle=1.0)   # doctest: +SKIP
>>> print(res)                                            # doctest: +SKIP

The problem (:class:`TuneProblem`) is separate from its transcription
(:class:`~frictune.tune.transcription.nlp.RobustNLP`) and from the exact re-verification
(:func:`~frictune.tune.verify.verify`).
"""

from .api import Comparison, TuneResult, tune
from .problem import Spec, TuneProblem, default_bounds, parse_inertia_set, parse_scale_set
from .verify import Verification, verify

__all__ = [
    "tune", "TuneResult", "Comparison", "TuneProblem", "Spec", "parse_inertia_set", "parse_scale_set",
    "default_bounds", "Verification", "verify",
]
