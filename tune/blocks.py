"""Old path of :mod:`frictune.tune.transcription.derivatives`, kept until 0.3: importing it gives that module itself."""

import sys

from .transcription import derivatives

sys.modules[__name__] = derivatives
