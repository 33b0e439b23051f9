"""Inertia and friction from time series by multiple shooting (CasADi + IPOPT).

Model (DESIGN.md section 1), states ``x = (q, v)``::

    q' = v,     J v' = tau - F_f(v) - offset,     F_f smoothed: sgn(v) -> tanh(v / eps)

Problem and transcription are separate: :class:`DynamicProblem` is *what* is fitted
(records, friction model, free/fixed parameters, smoothing, integrator);
:class:`_Transcription` is *how* (the multiple-shooting NLP). :func:`fit_dynamic` runs
both and returns a :class:`DynamicFit`.

Transcription (the pattern of CasADi's ``docs/examples/python/sysid.py``):

* the torque is held at its measured value over each sampling step (zero-order hold);
* one sampling step is ``substeps`` explicit RK4 steps of the smoothed ODE (an SX
  function, expanded), chained over the ``interval`` samples of a shooting interval with
  ``mapaccum`` and mapped over all intervals with ``map``;
* decision variables: the parameters, scaled by their initial values (so all are ~1),
  and the state ``(q, v)`` at every shooting node, initialised from the measurements
  (position as measured, velocity by a Savitzky-Golay derivative, or the measured
  velocity when there is one);
* continuity constraints ``x_end(interval i) = x_node(i + 1)``;
* residuals: the predicted position (and velocity, when measured) at *every* sample,
  each channel divided by its noise level (estimated from the data as the residual of a
  Savitzky-Golay smoothing), so the cost is a sum of squares of standardised errors;
* IPOPT with CasADi's exact Hessian of the Lagrangian (default), or the Gauss-Newton
  Hessian ``J_r^T J_r`` given through ``hess_lag`` (constraint curvature dropped).
  Measured on EMPS: an open-loop output-error fit of an integrating plant is a *large*-
  residual problem (the simulated position drifts by millimetres over 25 s), where
  Gauss-Newton needs more than 200 iterations and the exact Hessian 8; Gauss-Newton
  is the better choice for small-residual problems (short records, good models);
* the RK4 step and its derivatives are JIT-compiled with the system C compiler
  (``jit=True``; the compile takes ~3 s and makes each IPOPT iteration ~4x cheaper).

Closed loop (``closed_loop=True``, records with a known PD loop such as EMPS): each
interval simulates plant + sampled PD controller from the reference (state ``q, v`` and
the controller's two previous sampled positions), and the residual is the *force* at
every sample (divided by its noise level): the input-error / closed-loop output-error
criterion of Gautier, Janot, Vandanjon (IEEE TCST 2013) that the EMPS description
recommends, because in closed loop the simulated position is insensitive to the
parameters. Measured on DATA_EMPS it reproduces the published IDIM-LS estimates to
< 1 %, where the open-loop output-error optimum differs from them by 6-7 % in Fc, Fv.

With the continuity constraints met, the optimum does not depend on ``interval``: the
same model and residuals as a single-shooting output-error fit (``interval=None`` is
exactly that: one shooting interval), but far better conditioned on the way there.

Smoothing and stiffness: ``eps = eps_rel * v_scale`` with ``v_scale`` the 95th
percentile of ``|v|`` in the data (``eps_rel = 0.01`` by default: 1 % of the typical
speed). Near ``v = 0`` the velocity pole is ``-(Fs / eps + B) / J``; the number of RK4
substeps per sample is chosen so that ``h |pole| <= 0.5`` (RK4 is stable up to 2.8)
for the initial guess, and re-checked for the final estimate (the fit is repeated with
more substeps if the estimate needs them).

Standard errors: Gauss-Newton covariance of the equality-constrained least-squares
problem. With ``H = J_r^T J_r`` and ``G`` the continuity Jacobian, the covariance of
all decision variables is ``s^2 [K^-1]_ww`` with ``K = [[H, G^T], [G, 0]]`` (this is
``s^2 Z (Z^T H Z)^-1 Z^T`` for a null-space basis ``Z`` of ``G``: the covariance of the
reduced, single-shooting problem), ``s^2 = SSR / (n_residuals - n_free)``; only the
parameter columns are solved for (sparse LU). Parameters on a bound are held fixed
(standard error reported as NaN). The intervals assume white residuals; closed-loop data
with model error give correlated residuals and optimistic intervals.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import casadi as ca
import numpy as np
from scipy.signal import savgol_filter

from frictune.errors import InputError, VerificationError
from frictune.friction import Friction, load_friction

from .models import ModelSpec
from .timeseries import TimeSeries, check_record

__all__ = ["DynamicProblem", "DynamicFit", "fit_dynamic", "initial_guess", "simulate", "relative_error"]

IPOPT_QUIET = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
#: Just-in-time compilation of the RK4 step (and the derivatives CasADi makes from it)
#: with the system C compiler; falls back to CasADi's virtual machine if that fails.
JIT = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}}


def relative_error(measured: np.ndarray, estimate: np.ndarray) -> float:
    """``100 ||y - y_hat|| / ||y||`` [%], eq. (11) of the EMPS description."""
    y = np.asarray(measured, dtype=float)
    return float(100.0 * np.linalg.norm(y - np.asarray(estimate, dtype=float)) / np.linalg.norm(y))


def _savgol(x: np.ndarray, dt: float, window: int, deriv: int = 0) -> np.ndarray:
    w = min(window, len(x) - (1 - len(x) % 2))
    w = max(w if w % 2 else w - 1, 5)
    return savgol_filter(x, w, 3, deriv=deriv, delta=dt)


def _noise_level(x: np.ndarray, dt: float, window: int) -> float:
    """Noise standard deviation: the residual of a Savitzky-Golay smoothing (floored)."""
    r = float(np.std(x - _savgol(x, dt, window)))
    return max(r, 1e-9 * float(np.ptp(x)), 1e-300)


# --------------------------------------------------------------------------- model
def _parameter_names(model: ModelSpec) -> list[str]:
    return ["J"] + model.names()


def _split(model: ModelSpec, P: Sequence[Any]) -> tuple[Any, Friction]:
    """Inertia and friction model of a full parameter vector ``[J, theta]``."""
    return P[0], model.friction([P[1 + i] for i in range(model.size)])


def _ode_rhs(model: ModelSpec, eps: float, x, u, P):
    J, fr = _split(model, P)
    return ca.vertcat(x[1], (u - fr.smooth(x[1], eps) - fr.offset) / J)


def _step_function(model: ModelSpec, eps: float, substeps: int) -> ca.Function:
    """``step(x, tau, P, dt) -> x(t + dt)``: ``substeps`` RK4 steps, torque held."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("tau")
    P = ca.SX.sym("P", 1 + model.size)
    dt = ca.SX.sym("dt")
    h = dt / substeps
    f = lambda z: _ode_rhs(model, eps, z, u, P)  # noqa: E731
    z = x
    for _ in range(substeps):
        k1 = f(z)
        k2 = f(z + h / 2 * k1)
        k3 = f(z + h / 2 * k2)
        k4 = f(z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("step", [x, u, P, dt], [z], ["x", "tau", "P", "dt"], ["xf"])


def _compiled_step(model: ModelSpec, eps: float, substeps: int, jit: bool) -> ca.Function:
    """The step as an SX function, JIT-compiled when asked and possible."""
    step = _step_function(model, eps, substeps).expand()
    if not jit:
        return step
    try:
        opts = dict(JIT, der_options=dict(JIT, der_options=dict(JIT)))  # derivatives compiled too
        return ca.Function("step_jit", step.sx_in(), step.call(step.sx_in()), step.name_in(), step.name_out(), opts)
    except RuntimeError:  # no working C compiler: stay with the virtual machine
        return step


def _pole(model: ModelSpec, P: np.ndarray, eps: float) -> float:
    """``|d v'/d v|`` at ``v = 0`` for the smoothed model: ``(Fs/eps + B)/J`` (worst side)."""
    J, fr = _split(model, P)
    fs = max(fr.positive.Fs, fr.negative.Fs)
    b = max(fr.positive.B, fr.negative.B)
    return (fs / eps + b) / J


def _substeps_for(model: ModelSpec, P: np.ndarray, eps: float, dt: float, limit: float = 0.5) -> int:
    return max(1, math.ceil(dt * _pole(model, P, eps) / limit))


def simulate(
    J: float,
    friction: Friction,
    rec: TimeSeries,
    eps: float,
    substeps: int = 1,
    x0: Sequence[float] | None = None,
    closed_loop: bool = False,
) -> dict[str, np.ndarray]:
    """Simulate the smoothed model on a record's time grid (RK4, torque held per step).

    Parameters
    ----------
    J : float
        Inertia (or mass).
    friction : Friction
        Friction model (its smooth form with width ``eps`` is simulated).
    rec : TimeSeries
        Supplies the time grid and either the torque (open loop) or, with
        ``closed_loop=True``, its :class:`~frictune.identify.timeseries.PDLoop`.
    eps : float
        Smoothing width of ``sgn(v) ~ tanh(v / eps)``.
    substeps : int
        RK4 steps per sample.
    x0 : (q0, v0) or None
        Initial state; default: measured position and zero velocity (closed loop) or the
        filtered velocity (open loop).
    closed_loop : bool
        Run the record's PD loop (EMPS eq. 6) instead of applying the measured torque:
        ``nu_k = clip(kp kv (qr_k - q_k) - kv (q_k - q_{k-2}) / (2 dt) + extra_k)``,
        ``tau = gain * nu`` held over the step (the discrete controller of the EMPS).

    Returns
    -------
    dict
        ``t``, ``q``, ``v``, ``tau`` (the applied torque) at the samples.
    """
    model = _EXACT_SPEC
    P = np.r_[J, model.theta(friction)]
    step = _step_function(model, eps, substeps)
    n = len(rec)
    dt = rec.dt
    if x0 is None:
        x0 = (rec.q[0], 0.0 if closed_loop else _savgol(rec.q, dt, 21, 1)[0])
    if not closed_loop:
        sim = step.mapaccum("sim", n - 1)
        X = np.array(sim(ca.DM(x0), rec.tau[:-1].reshape(1, -1), P, dt))
        X = np.c_[np.asarray(x0, float).reshape(2, 1), X]
        return {"t": rec.t, "q": X[0], "v": X[1], "tau": rec.tau}
    if rec.loop is None:
        raise InputError(f"{rec.name}: no feedback loop known for a closed-loop simulation")
    cl = _closed_loop_step(step, rec.loop)
    sim = cl.mapaccum("cl_sim", n)
    S, T = sim(ca.DM([x0[0], x0[1], x0[0], x0[0]]), _loop_inputs(rec).T, P, dt)
    S = np.array(S)
    q = np.r_[x0[0], S[0, :-1]]
    v = np.r_[x0[1], S[1, :-1]]
    return {"t": rec.t, "q": q, "v": v, "tau": np.array(T).ravel()}


def _loop_inputs(rec: TimeSeries) -> np.ndarray:
    """``(n, 2)``: reference and extra controller input at each sample."""
    L = rec.loop
    extra = np.zeros(len(rec)) if L.extra is None else L.extra
    return np.column_stack([L.qr, extra])


def _closed_loop_step(step: ca.Function, L) -> ca.Function:
    """One sample of the PD loop: ``(s, r, P, dt) -> (s_next, tau)``.

    State ``s = (q_k, v_k, q_{k-1}, q_{k-2})``, input ``r = (qr_k, extra_k)``; the
    controller of :class:`~frictune.identify.timeseries.PDLoop` computes ``tau`` from the
    sampled position and the plant step holds it over the sample.
    """
    s = ca.SX.sym("s", 4)
    r = ca.SX.sym("r", 2)
    P = ca.SX.sym("P", step.size1_in(2))
    dt = ca.SX.sym("dt")
    qd_f = (s[0] - s[3]) / (2 * dt)
    nu = L.kp * L.kv * (r[0] - s[0]) - L.kv * qd_f + r[1]
    nu = ca.fmin(ca.fmax(nu, -L.limit), L.limit) if np.isfinite(L.limit) else nu
    tau = L.gain * nu
    xn = step(s[:2], tau, P, dt)
    return ca.Function("cl_step", [s, r, P, dt], [ca.vertcat(xn, s[0], s[2]), tau])


#: A ModelSpec that reproduces any numeric friction model exactly (for simulation).
_EXACT_SPEC = ModelSpec(kind="stribeck", beta=None, offset=True, symmetric=False)


# --------------------------------------------------------------------------- problem
def initial_guess(records: Sequence[TimeSeries], model: ModelSpec, window: int = 21) -> tuple[float, Friction]:
    """Inertia and friction from the data by inverse-model linear least squares.

    ``tau = J a + Fc sgn(v) + B v [+ offset]`` (per direction unless symmetric), with
    ``v`` and ``a`` Savitzky-Golay derivatives of the measured position. Stribeck terms
    start at ``Fs = 1.2 Fc`` and ``vs = 0.1 v_scale``. Values are clipped to the physical
    bounds (``J > 0``, magnitudes ``>= 0``).
    """
    rows, ys = [], []
    for rec in records:
        v = rec.v if rec.v is not None else _savgol(rec.q, rec.dt, window, 1)
        a = _savgol(rec.q, rec.dt, window, 2)
        sg = np.sign(v)
        if model.symmetric:
            cols = [a, sg, v]
        else:
            pos = (v > 0).astype(float)
            cols = [a, sg * pos, v * pos, -sg * (1 - pos), v * (1 - pos)]
        if model.offset:
            cols.append(np.ones_like(v))
        rows.append(np.column_stack(cols))
        ys.append(rec.tau)
    A, y = np.vstack(rows), np.concatenate(ys)
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    vscale = _velocity_scale(records, window)
    J = float(coef[0]) if coef[0] > 0 else float(np.std(y) / max(np.std(A[:, 0]), 1e-300))
    sides = [(coef[1], coef[2])] if model.symmetric else [(coef[1], coef[2]), (coef[3], coef[4])]
    sides = [(max(float(fc), 0.0), max(float(b), 0.0)) for fc, b in sides]
    if model.symmetric:
        sides.append(sides[0])
    out = []
    for fc, b in sides:
        fs = fc if model.kind == "coulomb-viscous" else 1.2 * fc
        out.append({"Fs": fs, "Fc": fc, "vs": 0.1 * vscale, "beta": model.beta or 1.0, "B": b})
    offset = float(coef[-1]) if model.offset else 0.0
    return J, Friction(out[0], out[1], offset)


def _velocity_scale(records: Sequence[TimeSeries], window: int) -> float:
    speeds = [np.abs(r.v if r.v is not None else _savgol(r.q, r.dt, window, 1)) for r in records]
    vs = float(np.percentile(np.concatenate(speeds), 95))
    if not vs > 0:
        raise InputError(f"{records[0].name}: the axis does not move (velocity ~ 0); no dynamics to identify")
    return vs


@dataclass
class DynamicProblem:
    """What a dynamic fit identifies, independent of how it is transcribed.

    Parameters
    ----------
    records : list of TimeSeries
        One or more experiments; all share the parameters, each has its own states.
    model : ModelSpec
        Friction model (kind, symmetric, offset, fixed beta).
    J0 : float
        Initial inertia.
    init : Friction
        Initial friction parameters.
    fixed : dict
        Parameters held at a value, by name (``"J"``, ``"symmetric.Fc"``, ``"offset"``, ...).
    eps : float
        Smoothing width of the friction's sign [velocity units].
    substeps : int
        RK4 steps per sample.
    window : int
        Savitzky-Golay window [samples] for the velocity initialisation and noise levels.
    closed_loop : bool
        Simulate each record in its PD loop (reference in) and fit the *force*
        (input-error / closed-loop output-error criterion) instead of applying the
        measured force and fitting the position.
    """

    records: list[TimeSeries]
    model: ModelSpec
    J0: float
    init: Friction
    fixed: dict[str, float] = field(default_factory=dict)
    eps: float = 1e-3
    substeps: int = 1
    window: int = 21
    closed_loop: bool = False

    @property
    def names(self) -> list[str]:
        return _parameter_names(self.model)

    @property
    def P0(self) -> np.ndarray:
        P = np.r_[self.J0, self.model.theta(self.init)]
        for k, v in self.fixed.items():
            P[self.names.index(k)] = v
        return P

    @property
    def free(self) -> np.ndarray:
        return np.array([n not in self.fixed for n in self.names])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lb = np.r_[1e-6 * abs(self.J0), self.model.lower_bounds()]
        ub = np.r_[np.inf, self.model.upper_bounds()]
        return lb, ub

    def scale(self) -> np.ndarray:
        """Scale of each parameter: its initial magnitude, or a sensible fallback when ~0."""
        P = np.abs(self.P0)
        names = self.names
        force = max([abs(P[i]) for i, n in enumerate(names) if n.endswith(".Fc")] + [1e-12])
        out = P.copy()
        for i, n in enumerate(names):
            if out[i] < 1e-8 * max(force, 1.0):
                out[i] = {"offset": 0.1 * force, "dF": 0.2 * force}.get(n.split(".")[-1], 1.0)
                if n.endswith(".B"):
                    out[i] = force / _velocity_scale(self.records, self.window)
        return out


# --------------------------------------------------------------------------- transcription
class _Transcription:
    """The multiple-shooting NLP of a :class:`DynamicProblem`."""

    def __init__(self, prob: DynamicProblem, interval: int | None, hessian: str, threads: int = 1, jit: bool = True):
        self.prob = prob
        self.step = _compiled_step(prob.model, prob.eps, prob.substeps, jit)
        self.scale = prob.scale()
        free = prob.free
        nz = int(free.sum())
        z = ca.MX.sym("z", nz)
        P0 = prob.P0
        elems, j = [], 0
        for i in range(len(P0)):
            if free[i]:
                elems.append(z[j] * self.scale[i])
                j += 1
            else:
                elems.append(ca.MX(P0[i]))
        P = ca.vertcat(*elems)
        self.nz = nz
        w = [z]
        w0 = [P0[free] / self.scale[free]]
        res, gaps = [], []
        self.layout = []
        for rec in prob.records:
            n = len(rec)
            k = n - 1 if interval is None else max(1, min(int(interval), n - 1))
            m = (n - 1) // k  # shooting intervals; trailing samples beyond m*k are dropped
            used = m * k + 1
            cl = prob.closed_loop
            X = ca.MX.sym("X", 4 if cl else 2, m + 1)
            w.append(ca.vec(X))
            vel = rec.v if rec.v is not None else _savgol(rec.q, rec.dt, prob.window, 1)
            nodes = np.arange(m + 1) * k
            init = [rec.q[nodes], vel[nodes]]
            if cl:  # controller memory: the two previous sampled positions
                init += [rec.q[np.maximum(nodes - 1, 0)], rec.q[np.maximum(nodes - 2, 0)]]
            w0.append(np.vstack(init).ravel(order="F"))
            interval_f = self._interval(k, rec.loop if cl else None)
            F = interval_f.map(m, "thread", threads) if threads > 1 else interval_f.map(m)
            outs = F(X[:, :-1], _interval_inputs(rec, m, k, cl), ca.repmat(P, 1, m), rec.dt)
            Xend, Xin = outs[0], outs[1]
            gaps.append(ca.vec(Xend - X[:, 1:]))
            sq = _noise_level(rec.q, rec.dt, prob.window)
            sv = _noise_level(rec.v, rec.dt, prob.window) if rec.v is not None else None
            # predictions in sample order: node sample, then the k-1 inner samples
            idx = (nodes[:-1][None, :] + np.arange(k)[:, None]).ravel(order="F")  # samples, in order
            if cl:
                st = _noise_level(rec.tau, rec.dt, prob.window)
                res.append((ca.vec(outs[2]) - rec.tau[idx]) / st)
                self.layout.append({"k": k, "m": m, "used": used, "sigma_tau": st})
                continue
            qpred = ca.vertcat(X[0, :-1], Xin[0 : k - 1, :])
            res.append((ca.vec(qpred) - rec.q[idx]) / sq)
            res.append((X[0, -1] - rec.q[nodes[-1]]) / sq)
            if sv is not None:
                vpred = ca.vertcat(X[1, :-1], Xin[k - 1 :, :])
                res.append((ca.vec(vpred) - rec.v[idx]) / sv)
                res.append((X[1, -1] - rec.v[nodes[-1]]) / sv)
            self.layout.append({"k": k, "m": m, "used": used, "sigma_q": sq, "sigma_v": sv})
        self.w = ca.vertcat(*w)
        self.w0 = np.concatenate(w0)
        self.r = ca.vertcat(*res)
        self.g = ca.vertcat(*gaps)
        self.P = P
        self.hessian = hessian

    def _interval(self, k: int, loop=None) -> ca.Function:
        """``interval(x0, U, P, dt) -> (x_end, inner[, tau])``: ``k`` chained sample steps.

        ``inner`` stacks the positions (rows ``0..k-2``) then velocities (rows
        ``k-1..2k-3``) at the ``k - 1`` inner samples. Open loop, ``U`` is the ``k``
        held torques; in the record's PD ``loop`` it is ``k x 2`` (reference, extra
        controller input), the state has the controller memory too and the torque at
        each of the ``k`` samples is a third output.
        """
        if loop is not None:
            return self._cl_interval(k, loop)
        x0 = ca.MX.sym("x0", 2)
        U = ca.MX.sym("U", k)
        P = ca.MX.sym("P", self.step.size1_in(2))
        dt = ca.MX.sym("dt")
        if k == 1:
            return ca.Function("interval", [x0, U, P, dt], [self.step(x0, U, P, dt), ca.MX(0, 1)])
        Xs = self.step.mapaccum("acc", k)(x0, U.T, ca.repmat(P, 1, k), ca.repmat(dt, 1, k))
        inner = ca.vertcat(Xs[0, : k - 1].T, Xs[1, : k - 1].T)
        return ca.Function("interval", [x0, U, P, dt], [Xs[:, -1], inner])

    def _cl_interval(self, k: int, loop) -> ca.Function:
        x0 = ca.MX.sym("x0", 4)
        U = ca.MX.sym("U", k, 2)
        P = ca.MX.sym("P", self.step.size1_in(2))
        dt = ca.MX.sym("dt")
        S, T = _closed_loop_step(self.step, loop).mapaccum("cl_acc", k)(x0, U.T, ca.repmat(P, 1, k), ca.repmat(dt, 1, k))
        inner = ca.vertcat(S[0, : k - 1].T, S[1, : k - 1].T) if k > 1 else ca.MX(0, 1)
        return ca.Function("cl_interval", [x0, U, P, dt], [S[:, -1], inner, T.T])

    def solver(self, max_iter: int, tol: float) -> ca.Function:
        nlp = {"x": self.w, "f": 0.5 * ca.sumsqr(self.r), "g": self.g}
        opts = dict(IPOPT_QUIET)
        opts.update({"ipopt.max_iter": max_iter, "ipopt.tol": tol})
        if self.hessian == "gauss-newton":
            Jr = ca.jacobian(self.r, self.w)
            lf = ca.MX.sym("lam_f")
            lg = ca.MX.sym("lam_g", self.g.numel())
            p = ca.MX.sym("p", 0)
            H = ca.triu(lf * ca.mtimes(Jr.T, Jr))
            opts["hess_lag"] = ca.Function("nlp_hess_l", [self.w, p, lf, lg], [H],
                                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        elif self.hessian != "exact":
            raise InputError(f"--hessian must be 'gauss-newton' or 'exact', got '{self.hessian}'")
        return ca.nlpsol("dynamic_fit", "ipopt", nlp, opts)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lb, ub = self.prob.bounds()
        free = self.prob.free
        n_states = self.w.numel() - self.nz
        lbw = np.r_[lb[free] / self.scale[free], -np.inf * np.ones(n_states)]
        ubw = np.r_[ub[free] / self.scale[free], np.inf * np.ones(n_states)]
        return lbw, ubw

    def covariance(self, w: np.ndarray, at_bound: np.ndarray) -> tuple[np.ndarray, float, float, int]:
        """Gauss-Newton covariance of the free (scaled) parameters via the KKT system."""
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu

        f = ca.Function("rjg", [self.w], [self.r, ca.jacobian(self.r, self.w), ca.jacobian(self.g, self.w)])
        r, Jr, G = f(w)
        r = np.array(r).ravel()
        Jr, G = sp.csc_matrix(Jr.sparse()), sp.csc_matrix(G.sparse())
        nw = Jr.shape[1]
        fixed_rows = [sp.csr_matrix(([1.0], ([0], [i])), shape=(1, nw)) for i in np.flatnonzero(at_bound)]
        if fixed_rows:
            G = sp.vstack([G, *fixed_rows]).tocsc()
        n_free = nw - G.shape[0]
        dof = len(r) - n_free
        ssr = float(r @ r)
        s2 = ssr / max(dof, 1)
        H = (Jr.T @ Jr).tocsc()
        K = sp.bmat([[H, G.T], [G, None]], format="csc")
        try:
            lu = splu(K)
        except RuntimeError:
            raise VerificationError("the fit's Gauss-Newton KKT matrix is singular: parameters not identifiable "
                                    "from this record (fix some, or use a richer excitation)") from None
        E = np.zeros((K.shape[0], self.nz))
        E[np.arange(self.nz), np.arange(self.nz)] = 1.0
        C = lu.solve(E)[: self.nz, :]
        return s2 * (C + C.T) / 2, ssr, s2, dof


# --------------------------------------------------------------------------- result
@dataclass
class DynamicFit:
    """Result of :func:`fit_dynamic`.

    Attributes
    ----------
    J : float
        Identified inertia (or mass).
    friction : Friction
        Identified friction; ``meta`` holds ``J``, ``stderr`` and fit statistics, so
        ``friction.to_json()`` is the contract's JSON.
    names, values, stderr : list, ndarray, ndarray
        Parameter table (``J`` and the model's parameters); ``stderr`` NaN for fixed
        parameters and parameters on a bound.
    covariance : ndarray
        Covariance of the free parameters (physical units), in ``free_names`` order.
    stats : dict
        ``cost`` (0.5 sum of squared standardised residuals), ``sigma2`` (residual
        variance factor), ``dof``, ``iterations``, ``status``, ``solve_time`` [s] (IPOPT),
        ``setup_time`` [s] (transcription, derivatives, JIT compilation),
        ``rms_position`` and ``rms_velocity`` (physical units), ``relerr_position``,
        ``relerr_velocity`` [%] per eq. (11) of the EMPS description, ``eps``,
        ``substeps``, ``interval``.
    trajectories : list of dict
        Per record: ``t``, measured ``q``, simulated ``q_sim``, ``v_sim``, velocity
        reference ``v_ref`` (measured or filtered derivative).
    """

    problem: DynamicProblem
    J: float
    friction: Friction
    names: list[str]
    values: np.ndarray
    stderr: np.ndarray
    free_names: list[str]
    covariance: np.ndarray
    stats: dict
    trajectories: list[dict]

    def interval95(self) -> np.ndarray:
        """95 % confidence intervals ``(lo, hi)`` per parameter (normal approximation)."""
        return np.column_stack([self.values - 1.96 * self.stderr, self.values + 1.96 * self.stderr])

    def table(self) -> list[dict]:
        """Rows ``name, value, stderr, lo95, hi95, fixed``."""
        iv = self.interval95()
        return [
            {"name": n, "value": float(v), "stderr": float(s), "lo95": float(lo), "hi95": float(hi),
             "fixed": n in self.problem.fixed}
            for n, v, s, (lo, hi) in zip(self.names, self.values, self.stderr, iv)
        ]

    def to_pandas(self):
        """The parameter table (:meth:`table`) as a DataFrame indexed by name."""
        import pandas as pd

        return pd.DataFrame(self.table()).set_index("name")

    def fit_report(self) -> str:
        """The parameter table and fit statistics as text."""
        lines = [f"{'parameter':16}{'value':>14}{'stderr':>12}{'95 % interval':>30}"]
        for row in self.table():
            if row["fixed"]:
                lines.append(f"{row['name']:16}{row['value']:14.6g}{'(fixed)':>12}")
                continue
            se = row["stderr"]
            iv = f"[{row['lo95']:.6g}, {row['hi95']:.6g}]" if np.isfinite(se) else "(on a bound)"
            lines.append(f"{row['name']:16}{row['value']:14.6g}{se:12.3g}{iv:>30}")
        s = self.stats
        lines.append(
            f"cost {s['cost']:.6g}, sigma^2 {s['sigma2']:.4g}, dof {s['dof']}, {s['iterations']} iterations, "
            f"{s['solve_time']:.2f} s ({s['status']})"
        )
        force = f", force {s['relerr_force']:.4g} %" if s["closed_loop"] else ""
        lines.append(
            f"{'closed-loop (force fitted)' if s['closed_loop'] else 'open-loop (position fitted)'}; relative error "
            f"(EMPS eq. 11): position {s['relerr_position']:.4g} %, velocity {s['relerr_velocity']:.4g} %{force}; "
            f"eps {s['eps']:.3g}, {s['substeps']} RK4 substep(s)/sample, interval {s['interval']} sample(s)"
        )
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The friction JSON of the contract plus ``J``, ``stderr`` and ``fit``."""
        return self.friction.to_dict()

    def validate(self, record: TimeSeries, closed_loop: bool | None = None) -> dict:
        """Simulate the identified model on another record; relative errors per EMPS eq. (11).

        Parameters
        ----------
        record : TimeSeries
            The validation record.
        closed_loop : bool or None
            Simulate in the record's PD loop (as the EMPS authors do: reference in, force,
            position, velocity out); ``None``: when the record has one.

        Returns
        -------
        dict
            ``position``, ``velocity``, ``force`` relative errors [%], ``closed_loop``,
            ``inverse_force`` (the force of the inverse model ``J a + F_f(v) + offset``
            on the filtered measurement, the EMPS cross-test validation), and the
            simulated ``trajectory``. Velocity is compared with the measured velocity or
            a Savitzky-Golay derivative of the measured position.
        """
        check_record(record)
        cl = record.loop is not None if closed_loop is None else closed_loop
        p = self.problem
        sim = simulate(self.J, self.friction, record, p.eps, p.substeps, closed_loop=cl)
        v_ref = record.v if record.v is not None else _savgol(record.q, record.dt, p.window, 1)
        a_ref = _savgol(record.q, record.dt, p.window, 2)
        inv = self.J * a_ref + self.friction.sliding(v_ref) + self.friction.offset
        return {
            "record": record.name,
            "closed_loop": cl,
            "position": relative_error(record.q, sim["q"]),
            "velocity": relative_error(v_ref, sim["v"]),
            "force": relative_error(record.tau, sim["tau"]) if cl else float("nan"),
            "inverse_force": relative_error(record.tau, inv),
            "trajectory": sim,
        }

    def plot(self, path=None, validation: dict | None = None):
        """Measured vs simulated position and velocity, and the identified friction curve.

        Parameters
        ----------
        path : str or Path or None
            Save the figure there (format from the suffix); otherwise return it.
        validation : dict or None
            A :meth:`validate` result to draw as well.
        """
        from frictune.plotting import finish, subplots

        fig, ax = subplots(3, 1, path=path, figsize=(9, 9), constrained_layout=True)
        for tr in self.trajectories:
            ax[0].plot(tr["t"], tr["q"], "k-", lw=1.2, label=f"measured ({tr['name']})")
            ax[0].plot(tr["t"], tr["q_sim"], "r--", lw=1, label="multiple-shooting fit")
            ax[1].plot(tr["t"], tr["v_ref"], "k-", lw=1.2, label="measured / filtered")
            ax[1].plot(tr["t"], tr["v_sim"], "r--", lw=1, label="fit")
        if validation is not None:
            tr = validation["trajectory"]
            ax[0].plot(tr["t"], tr["q"], "b:", lw=1, label=f"validation sim ({validation['record']})")
            ax[1].plot(tr["t"], tr["v"], "b:", lw=1, label="validation sim")
        ax[0].set_ylabel("position")
        ax[1].set_ylabel("velocity")
        ax[1].set_xlabel("time [s]")
        vmax = max(float(np.max(np.abs(tr["v_ref"]))) for tr in self.trajectories)
        v = np.linspace(-1.1 * vmax, 1.1 * vmax, 801)
        v = v[v != 0]
        ax[2].plot(v, self.friction.sliding(v) + self.friction.offset, "r-", label="identified F_f(v) + offset")
        ax[2].plot(v, self.friction.smooth(v, self.problem.eps) + self.friction.offset, "r:", lw=0.8,
                   label=f"smoothed (eps = {self.problem.eps:.2g})")
        ax[2].set_xlabel("velocity")
        ax[2].set_ylabel("friction")
        for a in ax:
            a.grid(True, alpha=0.3)
            a.legend(loc="best", fontsize=8)
        ax[0].set_title(f"J = {self.J:.5g}")
        finish(fig, path, dpi=None)
        return None if path is not None else fig


# --------------------------------------------------------------------------- entry point
def _as_records(data) -> list[TimeSeries]:
    if isinstance(data, TimeSeries):
        return [data]
    recs = list(data)
    if not recs or not all(isinstance(r, TimeSeries) for r in recs):
        raise InputError("fit_dynamic needs a TimeSeries or a list of them")
    return recs


def fit_dynamic(
    data: TimeSeries | Sequence[TimeSeries],
    model: ModelSpec | None = None,
    *,
    J0: float | None = None,
    init: Friction | str | dict | None = None,
    fixed: dict[str, float] | None = None,
    segment: tuple[float | None, float | None] | None = None,
    decimate: int = 1,
    interval: int | None = 50,
    eps: float | None = None,
    eps_rel: float = 0.01,
    substeps: int | None = None,
    hessian: str = "auto",
    max_iter: int = 200,
    tol: float = 1e-8,
    window: int = 21,
    threads: int = 1,
    jit: bool = True,
    closed_loop: bool = False,
) -> DynamicFit:
    """Identify inertia and friction from one or more time series by multiple shooting.

    Parameters
    ----------
    data : TimeSeries or list of TimeSeries
        The experiments (see :func:`~frictune.identify.timeseries.read_timeseries`);
        several are fitted together with shared parameters.
    model : ModelSpec, optional
        Friction model; default symmetric Coulomb + viscous with offset (the EMPS
        description's model). Asymmetric models cannot have an offset (not identifiable).
    J0 : float, optional
        Initial inertia; default from the data (inverse-model least squares).
    init : Friction, JSON path, preset or dict, optional
        Initial friction (e.g. a static fit's JSON); default from the data. A ``J`` in
        its ``meta`` is used as ``J0`` when ``J0`` is not given.
    fixed : dict, optional
        Parameters held fixed, by name: ``J`` or a model name such as ``symmetric.Fc``,
        ``positive.B``, ``offset`` (see ``ModelSpec.names()``).
    segment : (start, stop), optional
        Time window [s] of each record to use.
    decimate : int
        Keep every ``decimate``-th sample (torque averaged over each block).
    interval : int or None
        Samples per shooting interval; ``None`` is single shooting (one interval per
        record). The optimum does not depend on it; speed and robustness do.
    eps : float, optional
        Smoothing width of ``sgn(v)``; default ``eps_rel`` times the 95th percentile of
        the measured speed.
    substeps : int, optional
        RK4 steps per sample; default from the stiffness (see the module docstring).
    hessian : {"auto", "exact", "gauss-newton"}
        Hessian given to IPOPT. ``auto``: exact for the open-loop fit (an output-error
        fit of an integrating plant is a *large*-residual problem, the simulated position
        drifts, where Gauss-Newton converges slowly), Gauss-Newton for the closed-loop
        fit (small residuals; measured on EMPS: 14 iterations against 22).
    max_iter, tol : int, float
        IPOPT iteration limit and tolerance.
    window : int
        Savitzky-Golay window [samples] (velocity initialisation, noise levels).
    threads : int
        Threads for the mapped interval evaluations.
    jit : bool
        Compile the integrator step with the system C compiler (much faster
        derivatives); without a compiler CasADi's virtual machine is used.
    closed_loop : bool
        Fit in the records' known PD loops (EMPS): simulate from the reference and fit
        the force, the input-error criterion the EMPS authors recommend for closed-loop
        data (Gautier et al. 2013). Needs records with a
        :class:`~frictune.identify.timeseries.PDLoop` (the EMPS files have one).

    Returns
    -------
    DynamicFit

    Raises
    ------
    InputError
        Bad records or options (see :func:`~frictune.identify.timeseries.check_record`).
    VerificationError
        IPOPT did not converge, or the parameters are not identifiable from the data.
    """
    model = model or ModelSpec(kind="coulomb-viscous", offset=True, symmetric=True)
    if model.offset and not model.symmetric:
        raise InputError(
            "an asymmetric friction model with an offset is not identifiable (the offset trades against the "
            "Coulomb levels of both directions); drop the offset or use the symmetric model"
        )
    fixed = dict(fixed or {})
    names = _parameter_names(model)
    unknown = [k for k in fixed if k not in names]
    if unknown:
        raise InputError(f"cannot fix unknown parameter(s) {', '.join(unknown)}: the model has {', '.join(names)}")
    n_free = len(names) - len(fixed)
    if n_free == 0:
        raise InputError("all parameters are fixed: nothing to identify")
    recs = []
    for r in _as_records(data):
        if segment is not None:
            r = r.segment(*segment)
        r = r.decimate(decimate)
        recs.append(check_record(r, n_free))
    window = max(5, int(window) | 1)
    J_data, fr_data = initial_guess(recs, model, window)
    if init is not None:
        fr0 = load_friction(init)
        J0 = J0 if J0 is not None else fr0.meta.get("J")
        fr0 = Friction(fr0.positive, fr0.negative, fr0.offset)
        if model.kind == "coulomb-viscous":  # a Stribeck guess projects onto Fc, B
            fr0 = Friction(*(replace(s, Fs=s.Fc) for s in (fr0.positive, fr0.negative)), fr0.offset)
    else:
        fr0 = fr_data
    J0 = float(J0) if J0 is not None else J_data
    if not J0 > 0:
        raise InputError(f"initial inertia J0={J0} must be > 0")
    if eps is None:
        eps = eps_rel * _velocity_scale(recs, window)
    if not eps > 0:
        raise InputError(f"--eps must be > 0, got {eps}")
    if closed_loop and any(r.loop is None for r in recs):
        raise InputError("--closed-loop needs records with a known PD loop (reference and gains: the EMPS .mat files)")
    prob = DynamicProblem(recs, model, J0, fr0, fixed, float(eps), 1, window, bool(closed_loop))
    dt = max(r.dt for r in recs)
    prob.substeps = int(substeps) if substeps else _substeps_for(model, prob.P0, eps, dt)
    if hessian == "auto":
        hessian = "gauss-newton" if closed_loop else "exact"
    fit = _solve(prob, interval, hessian, max_iter, tol, threads, jit)
    if not substeps:
        need = _substeps_for(model, fit.values, eps, dt)
        if need > prob.substeps:  # the estimate is stiffer than the guess: refit, warm-started
            J1, fr1 = _split(model, fit.values)
            prob2 = replace(prob, J0=float(J1), init=Friction(fr1.positive, fr1.negative, fr1.offset), substeps=need)
            fit = _solve(prob2, interval, hessian, max_iter, tol, threads, jit)
    return fit


#: IPOPT statuses accepted besides success when the continuity gaps are closed: a
#: zero-residual (noise-free) problem ends with a search direction below machine precision.
_CONVERGED_ENOUGH = ("Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small")


def _solve(prob: DynamicProblem, interval, hessian, max_iter, tol, threads, jit) -> DynamicFit:
    t_setup = time.perf_counter()
    tr = _Transcription(prob, interval, hessian, threads, jit)
    solver = tr.solver(max_iter, tol)
    t_setup = time.perf_counter() - t_setup
    lbw, ubw = tr.bounds()
    w0 = np.clip(tr.w0, lbw, ubw)
    t0 = time.perf_counter()
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0, ubg=0)
    elapsed = time.perf_counter() - t0
    st = solver.stats()
    gap = float(np.max(np.abs(np.array(sol["g"])))) if tr.g.numel() else 0.0
    stalled_at_optimum = st["return_status"] in _CONVERGED_ENOUGH and gap < 1e-8 * max(
        1.0, float(np.ptp(np.concatenate([r.q for r in prob.records]))))
    if not (st["success"] or stalled_at_optimum):
        raise VerificationError(
            f"dynamic fit did not converge ({st['return_status']} after {st['iter_count']} iterations); "
            "try a better initial guess (--init), a smaller --interval, more --max-iter or fix parameters"
        )
    w = np.array(sol["x"]).ravel()
    z = w[: tr.nz]
    free = prob.free
    P = prob.P0.copy()
    P[free] = z * tr.scale[free]
    P = np.clip(P, *prob.bounds())  # IPOPT may sit a hair outside a bound (bound_relax_factor)
    near = 1e-7 * np.maximum(np.abs(z), 1.0)
    at_bound = np.zeros(len(w), bool)
    at_bound[: tr.nz] = (np.abs(z - lbw[: tr.nz]) < near) | (np.abs(z - ubw[: tr.nz]) < near)
    cov_z, ssr, s2, dof = tr.covariance(w, at_bound)
    S = np.diag(tr.scale[free])
    cov = S @ cov_z @ S
    se = np.full(len(P), np.nan)
    se_free = np.sqrt(np.clip(np.diag(cov), 0, None))
    se_free[at_bound[: tr.nz]] = np.nan
    se[free] = se_free
    names = prob.names
    trajs, rq, rv = _trajectories(prob, P, w, tr)
    stats = {
        "cost": 0.5 * ssr,
        "sigma2": s2,
        "dof": int(dof),
        "iterations": int(st["iter_count"]),
        "status": st["return_status"],
        "solve_time": elapsed,
        "setup_time": t_setup,
        "rms_position": rq,
        "rms_velocity": rv,
        "relerr_position": relative_error(np.concatenate([t["q"] for t in trajs]), np.concatenate([t["q_sim"] for t in trajs])),
        "relerr_velocity": relative_error(np.concatenate([t["v_ref"] for t in trajs]), np.concatenate([t["v_sim"] for t in trajs])),
        "relerr_force": (relative_error(np.concatenate([t["tau"] for t in trajs]),
                                        np.concatenate([t["tau_sim"] for t in trajs])) if prob.closed_loop else None),
        "closed_loop": prob.closed_loop,
        "eps": prob.eps,
        "substeps": prob.substeps,
        "interval": tr.layout[0]["k"] if len(tr.layout) == 1 else [lay["k"] for lay in tr.layout],
        "samples": int(sum(lay["used"] for lay in tr.layout)),
        "records": [r.name for r in prob.records],
    }
    J, fr = _split(prob.model, P)
    meta = {
        "J": float(J),
        "stderr": {n: (float(s) if np.isfinite(s) else None) for n, s in zip(names, se)},
        "fit": {k: stats[k] for k in ("cost", "sigma2", "dof", "iterations", "relerr_position", "relerr_velocity",
                                       "relerr_force", "closed_loop", "eps", "substeps", "samples", "records")},
        "model": {"kind": prob.model.kind, "symmetric": prob.model.symmetric, "offset": prob.model.offset,
                  "beta": prob.model.beta},
        "source": "frictune identify dynamic (multiple shooting)",
    }
    fr = Friction(fr.positive, fr.negative, float(fr.offset), meta)
    return DynamicFit(prob, float(J), fr, names, P, se, [n for n, f in zip(names, free) if f], cov, stats, trajs)


def _interval_inputs(rec: TimeSeries, m: int, k: int, closed_loop: bool) -> np.ndarray:
    """Inputs of the ``m`` intervals side by side: ``k x m`` torques or ``k x 2m`` loop inputs."""
    if not closed_loop:
        return rec.tau[: m * k].reshape(m, k).T  # column i = torques of interval i
    r = _loop_inputs(rec)[: m * k].reshape(m, k, 2)
    return r.transpose(1, 0, 2).reshape(k, 2 * m)


def _trajectories(prob: DynamicProblem, P: np.ndarray, w: np.ndarray, tr: _Transcription):
    """Node-wise (multiple-shooting) predictions at every used sample of each record."""
    out, eq, ev = [], [], []
    off = tr.nz
    for rec, lay in zip(prob.records, tr.layout):
        k, m, used = lay["k"], lay["m"], lay["used"]
        nx = 4 if prob.closed_loop else 2
        X = w[off: off + nx * (m + 1)].reshape(nx, m + 1, order="F")
        off += nx * (m + 1)
        F = tr._interval(k, rec.loop if prob.closed_loop else None).map(m)
        outs = F(X[:, :-1], _interval_inputs(rec, m, k, prob.closed_loop), np.tile(P.reshape(-1, 1), (1, m)), rec.dt)
        Xin = np.array(outs[1]).reshape(2 * (k - 1), m) if k > 1 else np.zeros((0, m))
        q = np.vstack([X[0, :-1], Xin[: k - 1]]).ravel(order="F")
        v = np.vstack([X[1, :-1], Xin[k - 1:]]).ravel(order="F")
        q, v = np.r_[q, X[0, -1]], np.r_[v, X[1, -1]]
        v_ref = rec.v[:used] if rec.v is not None else _savgol(rec.q, rec.dt, prob.window, 1)[:used]
        tr_ = {"name": rec.name, "t": rec.t[:used], "q": rec.q[:used], "q_sim": q, "v_sim": v, "v_ref": v_ref}
        if prob.closed_loop:
            tr_.update(tau=rec.tau[: used - 1], tau_sim=np.array(outs[2]).ravel(order="F"))
        out.append(tr_)
        eq.append(q - rec.q[:used])
        ev.append(v - v_ref)
    return out, float(np.sqrt(np.mean(np.concatenate(eq) ** 2))), float(np.sqrt(np.mean(np.concatenate(ev) ** 2)))
