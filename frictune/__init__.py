"""frictune: identify friction, tune friction-compensating servo controllers, re-verify.

The core's folders are layers (docs/README.md, "Where a change goes"): the model
(:mod:`frictune.model`), the simulators (:mod:`frictune.simulation`), the stability
certificate (:mod:`frictune.verification`), the drive's C code (:mod:`frictune.codegen`),
studies (:mod:`frictune.studies`) and the command line (:mod:`frictune.cli`);
identification is :mod:`frictune.identify`, tuning :mod:`frictune.tune`.
"""

from .errors import FrictuneError, InputError, VerificationError

__version__ = "0.1.0"

#: public names loaded on first use (module ``__getattr__``), so ``import frictune`` and
#: ``frictune --help`` stay light: name -> submodule
_LAZY = {"Friction": "model.friction", "StribeckSide": "model.friction", "TABLE1_J": "model.friction",
         "load_friction": "model.friction"}


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        value = getattr(import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})

__all__ = [
    "Friction",
    "StribeckSide",
    "TABLE1_J",
    "load_friction",
    "FrictuneError",
    "InputError",
    "VerificationError",
    "__version__",
]
