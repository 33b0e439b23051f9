"""Warnings of numpy, scipy, pandas, matplotlib and CasADi in the tool's own words.

The commands validate their inputs so that these libraries have nothing to warn about;
:func:`translated_warnings` is the net under that: it records every Python warning raised
while a command runs and prints each kind once, after the command, as one line saying
what it means for the result (never the library's raw text and source line).
"""

from __future__ import annotations

import contextlib
import re
import warnings
from typing import Iterator

__all__ = ["translated_warnings", "explain"]

_NUMPY = (
    (re.compile(r"overflow", re.I),
     "a computation overflowed (a number beyond 1.8e308): some input is far outside its usual range, so the result "
     "is not trustworthy; check the magnitudes and units of the inputs"),
    (re.compile(r"divide by zero|division by zero", re.I),
     "a division by zero occurred: a quantity that should be non-zero was zero (a constant signal, a zero "
     "speed or step); the affected values are infinite or undefined"),
    (re.compile(r"invalid value|nan", re.I),
     "a computation produced undefined values (NaN, e.g. 0/0 or inf - inf): the affected numbers of the result are "
     "missing; check the inputs for constant or degenerate data"),
    (re.compile(r"underflow", re.I), None),  # harmless: a result below 1e-308 became 0
)


def explain(category: type, message: str, module: str = "") -> str | None:
    """What a warning means, in one line (None: harmless, not shown).

    Parameters
    ----------
    category : type
        The warning class (``RuntimeWarning``, ``ComplexWarning``, ...).
    message : str
        The library's message.
    module : str
        Where it was raised (``numpy``, ``scipy.optimize``, ``matplotlib``).
    """
    name = category.__name__
    if name == "ComplexWarning":
        return ("complex numbers met a real computation and their imaginary parts were dropped; give real-valued "
                "data")
    if issubclass(category, RuntimeWarning):
        for pattern, text in _NUMPY:
            if pattern.search(message):
                return text
    if "Mean of empty slice" in message or "Degrees of freedom <= 0" in message:
        return "a statistic was taken over no data (an empty selection): that figure is undefined (NaN)"
    if name in ("IntegrationWarning", "ODEintWarning"):
        return "the numerical integration did not reach its accuracy: the simulated values are approximate"
    if name == "OptimizeWarning":
        return "the optimizer could not estimate its covariance: the uncertainty figures are undefined"
    if module.startswith("matplotlib") or "matplotlib" in name.lower():
        return "the figure may be incomplete: the plotting library could not draw part of it (e.g. a log axis " \
               "with no positive values)"
    if issubclass(category, (DeprecationWarning, PendingDeprecationWarning, FutureWarning)):
        return None  # about the libraries' future, not about this result
    first = message.strip().splitlines()[0] if message.strip() else name
    lib = module.split(".")[0] or "a library"
    return f"{lib} reported a problem it could not resolve ({name}): {first[:120]}"


@contextlib.contextmanager
def translated_warnings() -> Iterator[list[str]]:
    """Record warnings while the block runs instead of printing them.

    Yields a list that, when the block ends, holds one ``"warning: ..."`` line per
    distinct meaning (see :func:`explain`); the caller decides where they go (the CLI
    prints them unless the command ended with a bad-input error, whose one line is the
    answer).
    """
    lines: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")  # each location once: a loop cannot pile up records
        try:
            yield lines
        finally:
            seen = set()
            for w in caught:
                module = getattr(w, "module", "") or _module_of(w.filename)
                text = explain(w.category, str(w.message), module)
                if text and text not in seen:
                    seen.add(text)
                    lines.append(f"warning: {text}")


def _module_of(filename: str) -> str:
    """``.../site-packages/scipy/optimize/_x.py`` -> ``scipy.optimize``."""
    m = re.search(r"site-packages[/\\](\w+)(?:[/\\](\w+))?", filename or "")
    if not m:
        return ""
    return m.group(1) + (f".{m.group(2)}" if m.group(2) else "")
