"""Old path of :mod:`frictune.cli.options`, kept until 0.3: importing it gives that module itself."""

import sys

from .cli import options

sys.modules[__name__] = options
