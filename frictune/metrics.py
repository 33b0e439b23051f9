"""Old path of :mod:`frictune.simulation.metrics`, kept until 0.3: importing it gives that module itself."""

import sys

from .simulation import metrics

sys.modules[__name__] = metrics
