"""Old path of :mod:`frictune.studies.demo`, kept until 0.3: importing it gives that module itself."""

import sys

from .studies import demo

sys.modules[__name__] = demo
