"""Old path of :mod:`frictune.tune.strategies.search`, kept until 0.3: importing it gives that module itself."""

import sys

from .strategies import search

sys.modules[__name__] = search
