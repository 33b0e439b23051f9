"""Old path of :mod:`frictune.simulation.results`, kept until 0.3: importing it gives that module itself."""

import sys

from .simulation import results

sys.modules[__name__] = results
