"""Old path of :mod:`frictune.codegen.export`, kept until 0.3: importing it gives that module itself."""

import sys

from .codegen import export

sys.modules[__name__] = export
