"""Old path of :mod:`frictune.studies.study`, kept until 0.3: importing it gives that module itself."""

import sys

from .studies import study

sys.modules[__name__] = study
