"""Old name of :mod:`frictune.cli.study` (the ``frictune study`` command was ``frictune verify``
before 0.2), kept until 0.3: importing it gives that module itself."""

import sys

from .cli import study

sys.modules[__name__] = study
