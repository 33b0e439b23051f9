"""Old path of :mod:`frictune.tune.transcription.nlp`, kept until 0.3: importing it gives that module itself."""

import sys

from .transcription import nlp

sys.modules[__name__] = nlp
