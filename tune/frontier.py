"""Old path of :mod:`frictune.tune.strategies.frontier`, kept until 0.3: importing it gives that module itself."""

import sys

from .strategies import frontier

sys.modules[__name__] = frontier
