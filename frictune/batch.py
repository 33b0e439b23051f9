"""Old path of :mod:`frictune.simulation.batch`, kept until 0.3: importing it gives that module itself."""

import sys

from .simulation import batch

sys.modules[__name__] = batch
