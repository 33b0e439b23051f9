"""Old path of :mod:`frictune.tune.transcription.layout`, kept until 0.3: importing it gives that module itself."""

import sys

from .transcription import layout

sys.modules[__name__] = layout
