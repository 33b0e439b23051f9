"""Old path of :mod:`frictune.simulation.engine`, kept until 0.3: importing it gives that module itself."""

import sys

from .simulation import engine

sys.modules[__name__] = engine
