"""Old path of :mod:`frictune.tune.strategies.refine`, kept until 0.3: importing it gives that module itself."""

import sys

from .strategies import refine

sys.modules[__name__] = refine
