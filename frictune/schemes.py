"""Old path of :mod:`frictune.model.schemes`, kept until 0.3: importing it gives that module itself."""

import sys

from .model import schemes

sys.modules[__name__] = schemes
