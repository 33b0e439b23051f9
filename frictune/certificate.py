"""Old path of :mod:`frictune.verification.certificate`, kept until 0.3: importing it gives that module itself."""

import sys

from .verification import certificate

sys.modules[__name__] = certificate
