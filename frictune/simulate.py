"""Old path of :mod:`frictune.simulation.simulate`, kept until 0.3: importing it gives that module itself."""

import sys

from .simulation import simulate

sys.modules[__name__] = simulate
