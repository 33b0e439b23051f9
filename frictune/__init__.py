"""frictune: identify friction, tune friction-compensating servo controllers, re-verify.

The shared core lives here (friction model, control schemes, simulators, metrics);
identification is :mod:`frictune.identify`, tuning :mod:`frictune.tune`.
"""

from .errors import FrictuneError, InputError, VerificationError
from .friction import Friction, StribeckSide, TABLE1_J, load_friction

__version__ = "0.1.0"

__all__ = [
    "Friction",
    "StribeckSide",
    "TABLE1_J",
    "load_friction",
    "FrictuneError",
    "InputError",
    "VerificationError",
    "__version__",
]
