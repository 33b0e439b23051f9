"""Old path of :mod:`frictune.model.sampling`, kept until 0.3: importing it gives that module itself."""

import sys

from .model import sampling

sys.modules[__name__] = sampling
