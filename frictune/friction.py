"""Old path of :mod:`frictune.model.friction`, kept until 0.3: importing it gives that module itself."""

import sys

from .model import friction

sys.modules[__name__] = friction
