"""C99 code of the verified sampled controller (``frictune export``).

What the drive runs must be what verification simulated, so nothing here re-states an
equation. The generated ``step`` is :meth:`frictune.model.sampling.SampledController.step` (the
backward-difference velocity, its optional filter, the controller/observer update ``c +=
phi * controller_rhs`` with the verified discretisation ``phi``, the one-sample delay)
evaluated on CasADi SX symbols, which calls the scheme's own ``torque`` and
``controller_rhs`` (Mallon's compensation through the model friction's Stribeck curve,
its standstill band included). Its ``init`` is the scheme's ``initial_state``. The SX
graph is then written out as straight-line C, one statement per CasADi instruction.

Why not a template filled with numbers probed from the scheme: the loop is affine in the
state only up to the compensation, so a template would have to spell that term out by
hand, which is exactly the second copy of an equation to avoid. Why not CasADi's own C
generator: it emits its calling convention (argument/work arrays, sparsity tables as
globals, unused parameters that ``-Wextra -Werror`` rejects) around a body that is this
same instruction list. Translating the instructions keeps CasADi's operation order, so
the C performs the floating-point operations that numpy performs in the Python
controller, less the identities CasADi drops when it builds the graph (``x * 1``, and
without a velocity filter ``v_f + (v_raw - v_f)``, which it reads as ``v_raw``: the
documented backward difference, where numpy may round one ulp away). Besides those, only
``exp`` differs (libm against numpy's, in its last bit); the tests bound the torque at
1e-12 relative; of the demo's 30,000 samples per scheme all but a few dozen are bit-equal.

The generated code has no globals (every constant is a literal), no allocation (the
caller owns the state, ``PREFIX_state`` in the header or ``PREFIX_state_size()`` bytes),
includes only ``<math.h>`` and compiles with ``cc -std=c99 -Wall -Wextra -Werror
-pedantic -O2``.

Encoder convention. :class:`~frictune.model.sampling.Sampling` reads ``q_m = floor(q/res) res``;
the drive hands the controller that reading, ``q_meas = count * PREFIX_RESOLUTION``: the
same double product, so the C and the simulation see identical inputs. The controller
must not quantise again: ``floor((k res)/res)`` is ``k - 1`` for about 7 % of counts.
``init(q0)`` takes the reading at rest; the simulation starts from a true position whose
reading is ``q0`` (verification starts at ``q0 = 0``, on a count).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import __version__
from ..errors import InputError
from ..model.friction import Friction, load_friction
from ..model.sampling import MAX_DELAY, OBSERVERS, SampledController, Sampling, check_velocity_filter, realisability
from ..model.schemes import Plant, Scheme, check_scheme_options, load_gains
from ..outputs import temp_prefix
from ..validate import check_simulation, option

__all__ = ["CController", "ExportResult", "generate", "export_gains", "test_vectors", "standstill_from_doc", "FILES"]

#: file names of an export with the default prefix (``{name}.h``, ``{name}.c`` otherwise)
FILES = ("frictune_ctrl.h", "frictune_ctrl.c", "test_vectors.csv", "README.md")
DEFAULT_NAME = "frictune_ctrl"
#: A C identifier (ASCII; matched whole, so a trailing newline is not one)
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


# --------------------------------------------------------------------------- SX -> C
def _ops_table():
    import casadi as ca

    binary = {ca.OP_ADD: "{0} + {1}", ca.OP_SUB: "{0} - {1}", ca.OP_MUL: "{0} * {1}", ca.OP_DIV: "{0} / {1}",
              ca.OP_POW: "pow({0}, {1})", ca.OP_CONSTPOW: "pow({0}, {1})", ca.OP_FMIN: "fmin({0}, {1})",
              ca.OP_FMAX: "fmax({0}, {1})", ca.OP_COPYSIGN: "copysign({0}, {1})", ca.OP_ATAN2: "atan2({0}, {1})",
              ca.OP_FMOD: "fmod({0}, {1})", ca.OP_HYPOT: "hypot({0}, {1})",
              ca.OP_LT: "({0} < {1} ? 1.0 : 0.0)", ca.OP_LE: "({0} <= {1} ? 1.0 : 0.0)",
              ca.OP_EQ: "({0} == {1} ? 1.0 : 0.0)", ca.OP_NE: "({0} != {1} ? 1.0 : 0.0)",
              ca.OP_AND: "({0} != 0.0 && {1} != 0.0 ? 1.0 : 0.0)", ca.OP_OR: "({0} != 0.0 || {1} != 0.0 ? 1.0 : 0.0)",
              ca.OP_IF_ELSE_ZERO: "({0} != 0.0 ? {1} : 0.0)"}
    unary = {ca.OP_ASSIGN: "{0}", ca.OP_NEG: "-{0}", ca.OP_EXP: "exp({0})", ca.OP_LOG: "log({0})",
             ca.OP_SQRT: "sqrt({0})", ca.OP_SQ: "{0} * {0}", ca.OP_TWICE: "2.0 * {0}", ca.OP_INV: "1.0 / {0}",
             ca.OP_FABS: "fabs({0})", ca.OP_FLOOR: "floor({0})", ca.OP_CEIL: "ceil({0})", ca.OP_TANH: "tanh({0})",
             ca.OP_SINH: "sinh({0})", ca.OP_COSH: "cosh({0})", ca.OP_SIN: "sin({0})", ca.OP_COS: "cos({0})",
             ca.OP_TAN: "tan({0})", ca.OP_ATAN: "atan({0})", ca.OP_ASIN: "asin({0})", ca.OP_ACOS: "acos({0})",
             ca.OP_ERF: "erf({0})", ca.OP_EXPM1: "expm1({0})", ca.OP_LOG1P: "log1p({0})",
             ca.OP_NOT: "({0} == 0.0 ? 1.0 : 0.0)",
             # sgn as numpy and CasADi define it: 0 at 0, NaN stays NaN
             ca.OP_SIGN: "({0} > 0.0 ? 1.0 : ({0} < 0.0 ? -1.0 : {0}))"}
    return ca, binary, unary


def _literal(x: float) -> str:
    if not math.isfinite(x):
        raise ValueError(f"the controller's expression holds a non-finite constant {x!r}")
    s = repr(float(x))  # shortest text that reads back as the same double
    return s if any(ch in s for ch in ".en") else s + ".0"


def _c_body(fun, inputs: list[list[str]], outputs: list[list[str]], indent: str = "    ") -> list[str]:
    """C statements evaluating the SX function ``fun``: ``inputs[i][j]`` is the C expression
    of input ``i``, element ``j``; ``outputs[i][j]`` the C lvalue of output ``i``, element
    ``j``. One statement per CasADi instruction, in CasADi's order."""
    ca, binary, unary = _ops_table()
    n_w = fun.sz_w()
    lines = [indent + "double " + ", ".join(f"w{i}" for i in range(n_w)) + ";"] if n_w else []
    for k in range(fun.n_instructions()):
        op, o, i = fun.instruction_id(k), fun.instruction_output(k), fun.instruction_input(k)
        if op == ca.OP_INPUT:
            rhs, dst = inputs[i[0]][i[1]], f"w{o[0]}"
        elif op == ca.OP_OUTPUT:
            rhs, dst = f"w{i[0]}", outputs[o[0]][o[1]]
        elif op == ca.OP_CONST:
            rhs, dst = _literal(fun.instruction_constant(k)), f"w{o[0]}"
        elif op in binary:
            rhs, dst = binary[op].format(f"w{i[0]}", f"w{i[1]}"), f"w{o[0]}"
        elif op in unary:
            rhs, dst = unary[op].format(f"w{i[0]}"), f"w{o[0]}"
        else:  # pragma: no cover - an operation the schemes do not use
            raise NotImplementedError(f"CasADi operation {op} has no C translation in frictune.codegen.export")
        lines.append(f"{indent}{dst} = {rhs};")
    return lines


# --------------------------------------------------------------------------- the controller
@dataclass(frozen=True)
class CController:
    """The sampled controller as CasADi functions, and the C code written from them.

    Attributes
    ----------
    scheme : Scheme
        The scheme with its model (``for_plant`` applied).
    sampling : Sampling
        Sample time, encoder, delay, discretisation.
    step : casadi.Function
        ``(x, q_ref, q_meas) -> (tau, x_next)``: :meth:`SampledController.step`.
    init : casadi.Function
        ``q0 -> x``: at rest at the encoder reading ``q0``.
    layout : tuple of str
        What each element of the state ``x`` is.
    """

    scheme: Scheme
    sampling: Sampling
    step: Any
    init: Any
    layout: tuple

    @classmethod
    def build(cls, scheme: Scheme, sampling: Sampling) -> "CController":
        """Evaluate :class:`SampledController` on SX symbols (its numeric constants, ``phi``
        and the filter's ``alpha``, from a numeric instance)."""
        import casadi as ca

        ctrl = SampledController(scheme, sampling, 0.0, 0.0)
        n = scheme.n_ctrl
        d = sampling.delay
        layout = ("q_prev [rad]", "v_f [rad/s]", *(f"c{i}" for i in range(n))) + tuple(
            f"pending torque {i + 1} of {d} [N m]" for i in range(d))
        x = ca.SX.sym("x", len(layout))
        q_ref, q_meas, q0 = ca.SX.sym("q_ref"), ca.SX.sym("q_meas"), ca.SX.sym("q0")
        ctrl.phi = float(ctrl.phi)
        ctrl.qr = q_ref
        ctrl.q_prev, ctrl.v_f = x[0], x[1]
        ctrl.c = tuple(x[2 + i] for i in range(n))
        ctrl.pending = [x[2 + n + i] for i in range(d)]
        tau = ctrl.step(q_meas)
        nxt = [ctrl.q_prev, ctrl.v_f, *ctrl.c, *ctrl.pending]
        step = ca.Function("step", [x, q_ref, q_meas], [tau, ca.vertcat(*nxt)])
        c0 = scheme.initial_state(q0, 0.0, q_ref)
        x0 = [q0, 0.0, *c0] + [0.0] * d
        x0 = ca.vertcat(*[ca.SX(v) if isinstance(v, float) else v for v in x0])
        if ca.depends_on(x0, q_ref):
            raise InputError(f"the {scheme.name} scheme's initial state depends on the target: it cannot be "
                             f"initialised at rest from the position alone")
        return cls(scheme, sampling, step, ca.Function("init", [q0], [x0]), layout)

    def evaluate(self, q_ref, q_meas, q0=None) -> np.ndarray:
        """Torques of the CasADi step over a sequence (a check of the graph; the C is the product)."""
        q_ref, q_meas = np.broadcast_arrays(np.asarray(q_ref, float), np.asarray(q_meas, float))
        x = self.init(q_meas[0] if q0 is None else q0)
        out = np.empty(q_meas.size)
        for k, (r, m) in enumerate(zip(q_ref.ravel(), q_meas.ravel())):
            tau, x = self.step(x, r, m)
            out[k] = float(tau)
        return out

    def c_code(self, name: str = DEFAULT_NAME, notes: list[str] | None = None) -> tuple[str, str]:
        """``(header, source)`` of the C99 controller with prefix ``name``."""
        check_c_name(name)
        N = len(self.layout)
        s, sch = self.sampling, self.scheme
        up = name.upper()
        about = [f"{sch}", f"{s.describe()}"] + list(notes or [])
        head = [f"/* {name}.h: {sch.name} controller generated by frictune {__version__} ('frictune export').",
                " * Do not edit: re-export from the gains file instead.", " *"]
        head += [f" * {line}" for line in about]
        head += [" */", f"#ifndef {up}_H", f"#define {up}_H", "",
                 f"#define {up}_TS {_literal(s.Ts)} /* sample time [s]: call {name}_step once per sample */",
                 f"#define {up}_RESOLUTION {_literal(s.step)} /* encoder [rad/count] verified with: q_meas = count * "
                 f"{up}_RESOLUTION (0: ideal) */",
                 f"#define {up}_DELAY {int(s.delay)} /* samples between a reading and its torque (the verified "
                 f"delay is inside {name}_step) */",
                 f"#define {up}_STATE_DOUBLES {N}", "",
                 "/* The controller state; allocate one per axis (static, on the stack, or "
                 f"{name}_state_size() bytes aligned for double). */",
                 f"typedef struct {{ double x[{N}]; }} {name}_state;", "",
                 "#ifdef __cplusplus", 'extern "C" {', "#endif", "",
                 "/* bytes of state */",
                 f"int {name}_state_size(void);",
                 "/* at rest at the encoder reading q0 [rad] */",
                 f"void {name}_init(void *state, double q0);",
                 "/* torque [N m] for this sample, held until the next call; q_ref the target [rad],",
                 " * q_meas the encoder position [rad] as the drive reads it (count * RESOLUTION) */",
                 f"double {name}_step(void *state, double q_ref, double q_meas);", "",
                 "#ifdef __cplusplus", "}", "#endif", "", f"#endif /* {up}_H */", ""]
        lay = "\n".join(f" *   x[{i}] {what}" for i, what in enumerate(self.layout))
        x_in = [[f"x[{i}]" for i in range(N)], ["q_ref"], ["q_meas"]]
        src = [f"/* {name}.c: generated by frictune {__version__} ('frictune export'); see {name}.h. Do not edit.",
               " * Straight-line code of SampledController.step evaluated on CasADi symbols: one statement per",
               " * instruction, in CasADi's order (the floating-point operations of the verified controller).",
               " * State layout:", lay, " */", "#include <math.h>", "", f'#include "{name}.h"', "",
               f"int {name}_state_size(void)", "{", f"    return (int)sizeof({name}_state);", "}", "",
               f"void {name}_init(void *state, double q0)", "{",
               f"    double *x = (({name}_state *)state)->x;"]
        src += _c_body(self.init, [["q0"]], [[f"x[{i}]" for i in range(N)]])
        src += ["}", "", f"double {name}_step(void *state, double q_ref, double q_meas)", "{",
                f"    double *x = (({name}_state *)state)->x;", f"    double tau, next[{N}];", "    int i;"]
        body = _c_body(self.step, x_in, [["tau"], [f"next[{i}]" for i in range(N)]])
        src += [body[0]] + body[1:]
        src += [f"    for (i = 0; i < {N}; ++i) {{", "        x[i] = next[i];", "    }", "    return tau;", "}", ""]
        return "\n".join(head), "\n".join(src)


def generate(scheme: Scheme, sampling: Sampling, name: str = DEFAULT_NAME, notes: list[str] | None = None
             ) -> tuple[str, str]:
    """``(header, source)``: the C99 code of ``SampledController(scheme, sampling)``.

    Parameters
    ----------
    scheme : Scheme
        The scheme with its complete model (``scheme.for_plant(plant)``).
    sampling : Sampling
        The digital implementation.
    name : str
        Prefix of the file and function names (a C identifier).
    notes : list of str, optional
        Lines for the header's comment (design, verification).
    """
    return CController.build(scheme, sampling).c_code(name, notes)


# --------------------------------------------------------------------------- test vectors
def test_vectors(scheme: Scheme, sampling: Sampling, plants: list[Plant], targets, horizon: float) -> pd.DataFrame:
    """Readings and torques of the Python sampled controller along sampled closed-loop runs.

    Each run is a step from rest at ``q0 = 0`` to a target in ``targets`` on each plant,
    simulated by the verification's sampled simulator (:func:`frictune.simulation.simulate.simulate`,
    exact plant between samples, output on the samples); the positions at the samples go
    through a fresh :class:`SampledController`, which gives the encoder reading ``q_meas``
    and the torque ``tau``.

    Returns
    -------
    DataFrame
        Columns ``run, k, t, J, q_ref, q_meas, tau`` (one row per sample; ``init`` a run
        with its first ``q_meas``).
    """
    from ..simulation.simulate import simulate

    frames = []
    for p in plants:
        for qr in targets:
            res = simulate(scheme, p, qr=float(qr), horizon=horizon, dt_out=sampling.Ts, sampling=sampling)
            n = int(round(horizon / sampling.Ts))
            q = res.q[:n]
            ctrl = SampledController(scheme.for_plant(p), sampling, 0.0, float(qr))
            qm = np.asarray(sampling.measure(q), float)
            tau = np.array([float(ctrl.sample(x)) for x in q])
            frames.append(pd.DataFrame({"run": len(frames), "k": np.arange(n), "t": np.arange(n) * sampling.Ts,
                                        "J": float(p.J), "q_ref": float(qr), "q_meas": qm, "tau": tau}))
    return pd.concat(frames, ignore_index=True)


# --------------------------------------------------------------------------- from a gains file
@dataclass
class ExportResult:
    """A generated controller: its files (name -> text) and how it was made.

    ``write(dir)`` puts the files in place; ``str()`` summarises.
    """

    name: str
    files: dict
    scheme: Scheme
    sampling: Sampling
    vectors: pd.DataFrame = field(repr=False)
    notes: list = field(default_factory=list)

    def write(self, out_dir: str | Path, force: bool = False, inputs=()) -> Path:
        """Write every file into ``out_dir`` at once (a temporary folder moved into place),
        refusing an existing folder unless ``force`` (and one holding an input always)."""
        out = Path(out_dir)
        check_out_dir(out, force, inputs)
        tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(out), dir=out.parent))
        try:
            for fname, text in self.files.items():
                (tmp / fname).write_text(text)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700; an output folder is an ordinary folder
            if out.exists():
                shutil.rmtree(out)
            os.replace(tmp, out)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
        return out

    def __repr__(self) -> str:
        return (f"ExportResult({self.name!r}, {self.scheme.name}, Ts {1e3 * self.sampling.Ts:g} ms, "
                f"{len(self.files)} files, {len(self.vectors)} test-vector samples, {len(self.notes)} note(s))")

    def __str__(self) -> str:
        v = self.vectors
        lines = [f"exported {self.scheme} as C99 '{self.name}' ({self.sampling.describe()})",
                 f"files: {', '.join(self.files)}",
                 f"test vectors: {v.run.nunique()} runs, {len(v)} samples, |tau| up to {v.tau.abs().max():.4g} N m"]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


def standstill_from_doc(scheme: Scheme, width, doc: dict, resolution: float = 0.0) -> Scheme:
    """``scheme`` with a standstill band ``width`` (None: unchanged; ``"auto"``: the width
    rule for the error the tuning allowed, and the encoder ``resolution``). Call on a
    scheme with its model (``for_plant``).

    The allowed error is the tuner's (:attr:`frictune.tune.TuneProblem.standstill_error`):
    the smallest move's in-position window of the gains file's task, or its final-error
    spec when smaller; 1e-3 rad for a file without either."""
    if width is None:
        return scheme
    task = doc.get("task") if isinstance(doc.get("task"), dict) else {}
    spec = task.get("spec") if isinstance(task.get("spec"), dict) else {}
    allowed = []
    moves, floor = task.get("moves"), task.get("window_floor")
    if isinstance(moves, list) and moves and isinstance(floor, (int, float)):
        band = spec.get("band") if isinstance(spec.get("band"), (int, float)) else 0.02
        allowed.append(max(band * min(abs(float(m)) for m in moves), float(floor)))
    if isinstance(spec.get("final_error"), (int, float)):
        allowed.append(float(spec["final_error"]))
    return scheme.with_standstill(width, min(allowed) if allowed else 1e-3, resolution)


def check_c_name(name: str) -> None:
    """``--name``: a C identifier (ASCII letters, digits, _; not starting with a digit) short
    enough for the file names ``NAME.h`` and ``NAME.c``."""
    if not isinstance(name, str) or not _IDENT.fullmatch(name):
        raise InputError(f"--name {name!r} is not a C identifier (ASCII letters, digits, _; not starting with a "
                         "digit)")
    if len(name) > 200:  # within every file system's name limit, and C compilers' external names
        raise InputError(f"--name: {len(name)} characters is far longer than a C name needs (at most 200); choose "
                         "a shorter prefix")


def check_out_dir(out: Path, force: bool, inputs=()) -> None:
    """Refuse an output folder that exists (unless ``force``, and then only an earlier
    export: a folder holding nothing but ``.h``, ``.c``, ``test_vectors.csv`` and
    ``README.md`` files, none of them one of the command's ``inputs``), whose name is too
    long, or whose parent does not exist or cannot take a new folder."""
    from ..outputs import check_folder, check_name

    check_name(out, "--out")
    for item in inputs:
        if item is not None and Path(item).exists() and Path(item).resolve().parent == out.resolve():
            raise InputError(f"--out {out}: holds the input {item}, which the export would replace; an input is "
                             "never overwritten, choose another --out")
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder; choose another --out")
    if out.exists() and not force:
        raise InputError(f"{out}: exists; pass --force to replace it or choose another --out")
    if out.exists():
        other = [p.name for p in out.iterdir()
                 if not (p.is_file() and (p.suffix in (".h", ".c") or p.name in ("test_vectors.csv", "README.md")))]
        if other:
            raise InputError(f"{out}: holds {other[0]}, which no export writes; --force replaces only an earlier "
                             f"export, choose another --out")
    if out.parent.exists() and not out.parent.is_dir():
        raise InputError(f"--out {out}: {out.parent} is a file, not a folder; choose another path")
    if not out.parent.is_dir():
        raise InputError(f"--out {out}: folder {out.parent} does not exist")
    check_folder(out.parent, "--out", out)


def _sampling_from(doc: dict, where: str, sample_time, delay, observer, velocity_filter) -> tuple[Sampling, list]:
    task = doc.get("task") if isinstance(doc.get("task"), dict) else {}
    tuned = task.get("sampling") if isinstance(task.get("sampling"), dict) else None
    notes = []
    if sample_time is None and tuned is None:
        raise InputError(f"{where}: no sample time (the gains were tuned for continuous time); give --sample-time TS")
    base = {"Ts": None, "counts": None, "resolution": None, "delay": 0, "velocity_filter": None, "observer": "exact"}
    if tuned is not None:  # a key the file leaves out or sets to null keeps its default
        base.update({k: tuned[k] for k in base if tuned.get(k) is not None})
    over = {k: v for k, v in (("Ts", sample_time), ("delay", delay), ("observer", observer),
                              ("velocity_filter", velocity_filter)) if v is not None}
    changed = [k for k, v in over.items() if tuned is None or v != base[k]]
    base.update(over)
    if observer is not None and observer not in OBSERVERS:
        raise InputError(f"--observer must be one of {', '.join(OBSERVERS)}, got {observer}")
    option("--sample-time", sample_time, positive=True, what="seconds")
    option("--velocity-filter", velocity_filter, positive=True, what="cut-off in Hz")
    option("--delay", delay, lo=0, hi=MAX_DELAY, integer_=True, what="samples")
    src = f"{where}: task.sampling"
    check_velocity_filter(base["velocity_filter"], float(base["Ts"]),
                          "--velocity-filter" if velocity_filter is not None else f"{src}.velocity_filter",
                          "--sample-time" if sample_time is not None else f"{src}.Ts")
    s = Sampling(float(base["Ts"]), base["counts"], base["resolution"], int(base["delay"]), base["velocity_filter"],
                 base["observer"])
    if tuned is None:
        notes.append(f"{where} was tuned and verified in continuous time, not at Ts = {s.Ts:g} s: verify the "
                     f"sampled loop ('frictune tune ... --sample-time {s.Ts:g}')")
    elif changed:
        notes.append(f"{', '.join(changed)} differ from the verified implementation ({where}'s task.sampling): the "
                     f"verification does not cover this export")
    return s, notes


def export_gains(gains: "str | dict", sample_time: float | None = None, name: str = DEFAULT_NAME, *,
                 standstill: Any = None, friction: Any = None, delay: int | None = None, observer: str | None = None,
                 velocity_filter: float | None = None) -> ExportResult:
    """Generate the C controller of a GAINS.json (from ``frictune tune``).

    Parameters
    ----------
    gains : path or dict
        The gains document (:func:`frictune.model.schemes.load_gains`): scheme, gains, ``Jhat``,
        ``bhat``, ``r``, ``standstill``, and the ``task`` (its ``sampling``, inertias,
        step, verification horizon) and ``friction`` that tuning wrote.
    sample_time : float, optional
        Sample time [s]; default the file's ``task.sampling.Ts`` (required when absent).
    name : str
        Prefix of the C names and files (default ``frictune_ctrl``).
    standstill : float or "auto", optional
        Mallon: override the file's standstill band [rad/s] (``auto``: the width rule for
        the file's final-error spec and encoder).
    friction : Friction, str or dict, optional
        The model friction when the file has none (Mallon's compensation needs it).
    delay, observer, velocity_filter : optional
        Override the file's implementation (the export then is not the verified one; a
        note says so).

    Returns
    -------
    ExportResult
        Files ``{name}.h``, ``{name}.c``, ``test_vectors.csv``, ``README.md``.

    Raises
    ------
    InputError
        No sample time, gains not realisable at it (the check tune uses), a missing model.
    """
    where = str(gains) if not isinstance(gains, dict) else "gains"
    check_c_name(name)
    scheme, doc = load_gains(gains)
    check_scheme_options(scheme.name, velocity_filter=velocity_filter)
    task = doc.get("task") if isinstance(doc.get("task"), dict) else {}
    if friction is not None:
        fr = load_friction(friction)
    elif isinstance(doc.get("friction"), dict):
        try:
            fr = Friction.from_dict(doc["friction"])
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    else:
        raise InputError(f"{where}: no 'friction' model (the plant's for the test runs, Mallon's compensation); "
                         f"give --friction FILE|PRESET")
    sampling, notes = _sampling_from(doc, where, sample_time, delay, observer, velocity_filter)
    Jhat = doc.get("Jhat", task.get("Jhat"))
    inertias = [float(J) for J in task.get("inertias") or ([Jhat] if Jhat is not None else [])]
    if not inertias:
        raise InputError(f"{where}: no Jhat and no task inertias: the controller's model inertia is unknown")
    model_J = float(Jhat) if Jhat is not None else float(np.sqrt(inertias[0] * inertias[-1]))
    sch = scheme.for_plant(Plant(model_J, fr))
    sch = standstill_from_doc(sch, standstill, doc, sampling.step)
    plants = [Plant(J, fr) for J in inertias]
    for p in plants:
        msgs = realisability(sch, p, sampling)
        if msgs:
            raise InputError(f"{where}: not realisable at Ts = {sampling.Ts:g} s on J = {p.J:.4g}: {msgs[0]}")
    step = float(task.get("step", 1.0))
    targets = [float(d) * step for d in task.get("directions", (1.0, -1.0))]
    horizon = float(task.get("verify_horizon") or 2.0)
    ver = doc.get("verification") if isinstance(doc.get("verification"), dict) else None
    about = []
    if ver is not None:  # what the file says of its verification (told, not used)
        loop = ver.get("loop", "?")
        scen = ver.get("scenarios") if isinstance(ver.get("scenarios"), list) else []
        ts = ver["sampling"].get("Ts") if isinstance(ver.get("sampling"), dict) else None
        about.append(f"verification ({loop} loop): {'PASSED' if ver.get('passed') else 'FAILED'} on "
                     f"{len(scen)} scenarios" + (f", sampled at {ts:g} s" if isinstance(ts, (int, float)) else ""))
        if not ver.get("passed"):
            notes.append(f"{where}: these gains FAILED their verification; the export is what was verified, not a fix")
    if standstill is not None:
        notes.append(f"standstill band set to {float(getattr(sch, 'standstill', 0.0)):.4g} rad/s by --standstill: "
                     "verify the design with it ('frictune tune --standstill ...')")
    # the test vectors are a sampled run of that length per target and inertia: sized first
    check_simulation(horizon, sampling.Ts, sampling=sampling, horizon_option=f"{where}: task.verify_horizon",
                     dt_option="--sample-time")
    header, source = generate(sch, sampling, name, about)
    vec = test_vectors(sch, sampling, plants, targets, horizon)
    files = {f"{name}.h": header, f"{name}.c": source,
             "test_vectors.csv": vec.to_csv(index=False, float_format="%.17g"),
             "README.md": _readme(name, sch, sampling, vec, about + notes)}
    return ExportResult(name, files, sch, sampling, vec, notes)


def _readme(name: str, sch: Scheme, s: Sampling, vec: pd.DataFrame, about: list[str]) -> str:
    up = name.upper()
    enc = (f"`q_meas = count * {up}_RESOLUTION` with `{up}_RESOLUTION` = {s.step!r} rad/count (the encoder it "
           f"was verified with)" if s.step else "the position in rad (verified with an ideal encoder: no counts)")
    lines = [
        f"# {name}: the verified {sch.name} controller in C99", "",
        f"Generated by frictune {__version__} (`frictune export`) from the gains and the sampled implementation "
        "that verification simulated; do not edit, re-export.", "",
        f"- design: `{sch}`", f"- implementation: {s.describe()}",
        *[f"- {a}" for a in about], "",
        "## Files", "",
        f"- `{name}.h`, `{name}.c`: the controller. C99, only `<math.h>`, no globals, no allocation.",
        "- `test_vectors.csv`: the Python controller's readings and torques along sampled closed-loop runs "
        f"(`run, k, t, J, q_ref, q_meas, tau`; {vec.run.nunique()} runs, {len(vec)} samples, 17 significant digits).",
        "- `README.md`: this file.", "",
        "## Use", "",
        "```c",
        f'#include "{name}.h"',
        f"static {name}_state axis;                 /* one per axis */",
        f"{name}_init(&axis, q_meas_at_rest);       /* once, at rest */",
        f"/* every {s.Ts:g} s (the sample time is built in): */",
        f"tau = {name}_step(&axis, q_ref, q_meas);  /* apply tau, hold it until the next call */",
        "```", "",
        f"- `q_meas` is {enc}. Pass the reading as the drive has it; do not round or quantise it again "
        "(`floor((k res)/res)` gives `k - 1` for about 7 % of counts, so a second floor would change the "
        "input the controller was verified with).",
        f"- `init` takes the encoder reading at rest (velocity estimate 0, observer at rest). The test vectors "
        "start each run at rest at `q_meas` of its first row (verification starts at 0 rad).",
        "- The returned torque is for this sample: apply it at once and hold it (zero-order hold) until "
        + ("the next call." if not s.delay else
           f"the next call. The verified {s.delay}-sample computation delay is inside `step`: it returns the "
           "torque computed at the previous call (0 at the first)."),
        f"- State: `{name}_state` (or `{name}_state_size()` bytes aligned for `double`), "
        "one per axis; nothing else is kept between calls.", "",
        "## Check", "",
        f"Compile (`cc -std=c99 -Wall -Wextra -Werror -pedantic -O2 -c {name}.c` is warning-free), then for each "
        "`run` of `test_vectors.csv` call `init` with the first `q_meas` and `step` on every row: the torque "
        "matches `tau` to 1e-12 relative (the frictune test suite does this). The code does the Python "
        "controller's floating-point operations in the same order, so nearly every torque is bit-equal; `exp` "
        "(libm against numpy) and the identities CasADi simplifies may differ in the last bit. Keep IEEE double "
        "arithmetic without contraction (`-ffp-contract=off`, the default of `-std=c99`; no `-ffast-math`) to "
        "reproduce the vectors.", "",
    ]
    return "\n".join(lines)
