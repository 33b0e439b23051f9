"""How a dynamic fit is solved numerically: the multiple-shooting NLP (CasADi + IPOPT).

Transcription of a :class:`~.problem.DynamicProblem` (the pattern of CasADi's
``docs/examples/python/sysid.py``):

* the torque is held at its measured value over each sampling step (zero-order hold);
* one sampling step is the problem's step (:func:`~.model.step_function`: the
  exact law's time stepping, or RK4 of the smoothed law); a shooting interval chains
  ``interval`` of them into one function, expanded to scalar operations (SX) unless it
  has more than ``EXPAND_STEPS`` steps (single shooting keeps CasADi's ``mapaccum``
  graph), and mapped over all intervals; the smoothing width ``s`` is a parameter of the
  NLP, so a homotopy re-solves the one NLP it builds;
* decision variables: the parameters, scaled by their initial values (so all are ~1),
  and the state ``(q, v)`` at every shooting node (in closed loop also the controller's
  two previous positions), initialised from the measurements (position as measured,
  velocity by a Savitzky-Golay derivative, or the measured velocity when there is one):
  a start far off in the parameters still starts on the data;
* continuity constraints ``x_end(interval i) = x_node(i + 1)``;
* residuals: the predicted position (and velocity, when measured) at *every* sample,
  each channel divided by its noise level (the residual of a Savitzky-Golay smoothing),
  so the cost is a sum of squares of standardised errors; in closed loop the force.

**Derivatives from per-interval blocks.** An interval's continuity gap and residuals
depend only on its node ``x_i``, the next node ``x_{i+1}`` and the parameters ``z``. So
the constraint Jacobian and the Hessian of the Lagrangian are built from one interval's
Jacobian and Hessian triangle (SX functions of ``(z, x_i, x_{i+1})``), mapped over the
intervals and scattered into the global sparse matrices with constant index arrays (the
entries of ``z``, shared by all intervals, summed by a constant sparse matrix). The
Hessian is exact (of ``0.5 |r_i|^2 + lambda_i^T gap_i``) or Gauss-Newton
(``J_r_i^T J_r_i``, the constraints' curvature dropped). They are the matrices CasADi
derives from the mapped graph (tests/test_identify_dynamic.py), several times cheaper to
evaluate (docs/performance.md).

With the continuity constraints met the optimum does not depend on ``interval``: the same
model and residuals as a single-shooting output-error fit (``interval=None``), far better
conditioned on the way there.

Standard errors (:meth:`Transcription.covariance`): Gauss-Newton covariance of the
equality-constrained least-squares problem. With ``H = J_r^T J_r`` and ``G`` the
continuity Jacobian, the covariance of all decision variables is ``s^2 [K^-1]_ww`` with
``K = [[H, G^T], [G, 0]]``, that is ``s^2 Z (Z^T H Z)^-1 Z^T`` for the null-space basis
``Z = dw/dp`` of ``G`` (``p``: the parameters and each record's first node): the
covariance of the reduced, single-shooting problem, which is what is computed, from the
interval blocks; ``s^2 = SSR / (n_residuals - n_free)``; parameters on a bound are held
fixed (standard error NaN). The intervals assume white residuals.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from frictune.shooting.blocks import interval_derivatives, scatter
from frictune.errors import InputError, VerificationError
from frictune.shooting.method import FitMethod

from ..readers.timeseries import TimeSeries
from .model import JIT, closed_loop_step, loop_inputs, noise_level, savgol, step_function
from .problem import DynamicProblem
from .protocol import initial_velocity

__all__ = ["Transcription", "IPOPT_QUIET", "EXPAND_STEPS", "WARM"]

IPOPT_QUIET = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
#: IPOPT options of a homotopy stage started from the previous stage's solution: a small
#: initial barrier (the parameters are far inside their bounds; the default 0.1 spends
#: half of a warm stage's iterations walking the barrier down: docs/performance.md).
WARM = {"ipopt.mu_init": 1e-6}
#: Intervals of at most this many plant steps (samples x substeps) are expanded to SX.
EXPAND_STEPS = 1000


@dataclass
class _Record:
    """One record's part of the NLP: where its variables and gaps live, its blocks' data."""

    k: int  # samples per interval
    m: int  # intervals
    nx: int  # states per node
    offset: int  # index of its first node state in w
    goff: int  # index of its first gap in g
    inputs: np.ndarray  # interval inputs, side by side
    Y: np.ndarray  # measured values of the residual rows, one column per interval
    interval: ca.Function  # (x0, U, P, dt, s) -> (x_end, outputs at the k samples)
    blocks: dict  # SX/MX functions of one interval (value, jac, hess, gn, grad)


class Transcription:
    """The multiple-shooting NLP of a :class:`DynamicProblem`.

    Parameters
    ----------
    prob : DynamicProblem
    method : FitMethod
        Samples per shooting interval (``None``: one interval per record), substeps per
        sample (the homotopy's widths are the solve's, :func:`~.solve.fit_dynamic`).
    hessian : {"exact", "gauss-newton"}
        The Hessian of the Lagrangian given to IPOPT.
    threads : int
        Threads for the mapped interval evaluations.
    jit : bool
        Compile the per-interval functions with the system C compiler.
    """

    def __init__(self, prob: DynamicProblem, method: FitMethod, hessian: str, threads: int = 1, jit: bool = False):
        if hessian not in ("gauss-newton", "exact"):
            raise InputError(f"--hessian must be 'gauss-newton' or 'exact', got '{hessian}'")
        self.prob, self.method, self.hessian, self.threads, self.jit = prob, method, hessian, int(threads), bool(jit)
        interval = method.interval
        self.step = step_function(prob.model, prob.law, method.substeps)
        self.scale = prob.scale()
        free = prob.free
        self.nz = nz = int(free.sum())
        z = ca.MX.sym("z", nz)
        self.s = ca.MX.sym("s")  # smoothing width: the homotopy's parameter
        w, w0 = [z], [prob.P0[free] / self.scale[free]]
        res, gaps, last = [], [], []
        self.layout, self.records = [], []
        self.start = {}  # index in w of a fixed initial state -> its value
        offset, goff = nz, 0
        cl = prob.closed_loop
        nx = 4 if cl else 2
        for rec in prob.records:
            n = len(rec)
            k = n - 1 if interval is None else max(1, min(int(interval), n - 1))
            m = (n - 1) // k  # shooting intervals; trailing samples beyond m*k are dropped
            used = m * k + 1
            X = ca.MX.sym("X", nx, m + 1)
            w.append(ca.vec(X))
            vel = rec.v if rec.v is not None else savgol(rec.q, rec.dt, prob.window, 1)
            nodes = np.arange(m + 1) * k
            init = [rec.q[nodes], vel[nodes]]
            if prob.start == "measured" and not cl:  # the start a simulation of the record uses
                init[1] = init[1].copy()
                init[1][0] = initial_velocity(rec)
                self.start.update({offset: rec.q[0], offset + 1: init[1][0]})
            if cl:  # controller memory: the two previous sampled positions
                init += [rec.q[np.maximum(nodes - 1, 0)], rec.q[np.maximum(nodes - 2, 0)]]
            w0.append(np.vstack(init).ravel(order="F"))
            # the residual rows of an interval's outputs (q, v[, tau] at its k samples), their
            # noise levels and measured values
            idx = nodes[:-1][None, :] + np.arange(k)[:, None]  # (k, m): the samples of each interval
            sq = noise_level(rec.q, rec.dt, prob.window)
            lay = {"k": k, "m": m, "used": used}
            if cl:
                st = noise_level(rec.tau, rec.dt, prob.window)
                rows, sig, Y = np.arange(2 * k, 3 * k), np.full(k, st), rec.tau[idx]
                lay["sigma_tau"] = st
            else:
                sv = noise_level(rec.v, rec.dt, prob.window) if rec.v is not None else None
                rows, sig, Y = np.arange(k), np.full(k, sq), rec.q[idx]
                if sv is not None:
                    rows, sig, Y = np.r_[rows, k + np.arange(k)], np.r_[sig, np.full(k, sv)], np.vstack([Y, rec.v[idx]])
                last.append((X[0, -1] - rec.q[nodes[-1]]) / sq)
                if sv is not None:
                    last.append((X[1, -1] - rec.v[nodes[-1]]) / sv)
                lay.update(sigma_q=sq, sigma_v=sv)
            f_int = self._interval(k, rec.loop if cl else None)
            part = _Record(k, m, nx, offset, goff, _interval_inputs(rec, m, k, cl), Y, f_int,
                           self._blocks(f_int, rows, sig, rec.dt))
            xend, R = self._map(part.blocks["value"], m)(X[:, :-1], part.inputs, part.Y, z, self.s)
            gaps.append(ca.vec(xend - X[:, 1:]))
            res.append(ca.vec(R))
            self.records.append(part)
            self.layout.append(lay)
            offset += nx * (m + 1)
            goff += nx * m
        self.w = ca.vertcat(*w)
        self.w0 = np.concatenate(w0)
        self.r = ca.vertcat(*res, *last)
        self.g = ca.vertcat(*gaps)
        self._last = ca.vertcat(*last) if last else ca.MX(0, 1)
        self._derivatives = None

    # ------------------------------------------------------------------ the pieces
    def params(self, z):
        """The full parameter vector ``[J, theta]`` of the scaled free ones (any symbolic type)."""
        P0, free, out, j = self.prob.P0, self.prob.free, [], 0
        for i in range(len(P0)):
            if free[i]:
                out.append(z[j] * self.scale[i])
                j += 1
            else:
                out.append(type(z)(P0[i]))
        return ca.vertcat(*out)

    def _map(self, f: ca.Function, m: int) -> ca.Function:
        return f.map(m, "thread", self.threads) if self.threads > 1 else f.map(m)

    def _interval(self, k: int, loop=None) -> ca.Function:
        """``interval(x0, U, P, dt, s) -> (x_end, Y)``: ``k`` chained sample steps.

        ``Y`` stacks the position, the velocity and, in the record's PD ``loop``, the
        torque at each of the ``k`` samples (the node first). Open loop, ``U`` is the
        ``k`` held torques; in the loop it is ``k x 2`` (reference, extra controller input)
        and the state has the controller memory too.
        """
        nx = 2 if loop is None else 4
        x0 = ca.MX.sym("x0", nx)
        U = ca.MX.sym("U", k, 1 if loop is None else 2)
        P = ca.MX.sym("P", self.step.size1_in(2))
        dt = ca.MX.sym("dt")
        s = ca.MX.sym("s")
        rep = [ca.repmat(a, 1, k) for a in (P, dt, s)]
        if loop is None:
            Xs, tau = self.step.mapaccum("acc", k)(x0, U.T, *rep), []
        else:
            Xs, T = closed_loop_step(self.step, loop).mapaccum("cl_acc", k)(x0, U.T, *rep)
            tau = [T.T]
        S = ca.horzcat(x0, Xs[:, : k - 1])  # the state at each of the k samples
        f = ca.Function("interval", [x0, U, P, dt, s], [Xs[:, -1], ca.vertcat(S[0, :].T, S[1, :].T, *tau)])
        return f.expand() if k * self.method.substeps <= EXPAND_STEPS else f

    def _blocks(self, f_int: ca.Function, rows: np.ndarray, sig: np.ndarray, dt: float) -> dict:
        """One interval's value, constraint Jacobian and Hessian triangles, of ``v = (z, x_i, x_{i+1})``.

        ``z`` first, then the nodes: the order of ``w``, so a local upper triangle is a
        global one.
        """
        sym = ca.SX if f_int.is_a("SXFunction") else ca.MX
        nz, nx = self.nz, f_int.size1_in(0)
        k = f_int.size1_in(1)
        v = sym.sym("v", nz + 2 * nx)
        z, x0, x1 = v[:nz], v[nz: nz + nx], v[nz + nx:]
        U = sym.sym("U", k, f_int.size2_in(1))
        Y = sym.sym("Y", len(rows))
        s = sym.sym("s")
        xend, out = f_int(x0, U, self.params(z), dt, s)
        d = interval_derivatives(v, xend - x1, residuals=(out[rows.tolist()] - Y) / sig)
        lam_f, lam = d["lam_f"], d["lam"]
        opts = dict(JIT, der_options=dict(JIT)) if self.jit else {}
        zs, x0s = sym.sym("z", nz), sym.sym("x0", nx)
        xe, o = f_int(x0s, U, self.params(zs), dt, s)
        return {
            "value": ca.Function("interval_value", [x0s, U, Y, zs, s], [xe, (o[rows.tolist()] - Y) / sig], opts),
            "jac": ca.Function("interval_jac", [v, U, s], [d["jac"]], opts),
            "hess": ca.Function("interval_hess", [v, U, Y, s, lam_f, lam], [d["hess"]], opts),
            "gn": ca.Function("interval_gn", [v, U, s], [d["gn"]], opts),
            "grad": ca.Function("interval_grad", [v, U, Y, s], [d["grad"]], opts),
        }

    def _local(self, part: _Record) -> tuple[np.ndarray, np.ndarray]:
        """Global columns of every interval's ``v = (z, x_i, x_{i+1})`` and rows of its gap, ``(m, .)``."""
        nz, nx, m = self.nz, part.nx, part.m
        i = np.arange(m)[:, None]
        node = part.offset + i * nx + np.arange(nx)[None, :]
        cols = np.hstack([np.tile(np.arange(nz), (m, 1)), node, node + nx])
        rows = part.goff + i * nx + np.arange(nx)[None, :]
        return cols, rows

    def derivatives(self) -> dict[str, ca.Function]:
        """``grad_f``, ``jac_g`` and ``hess_lag`` for IPOPT from the per-interval blocks, and
        the ``residual(w, s)``."""
        if self._derivatives is not None:
            return self._derivatives
        w, s = self.w, self.s
        nw, ng = self.w.numel(), self.g.numel()
        z = w[: self.nz]
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
        Jl = ca.jacobian(self._last, w)  # the open-loop end-node residuals: linear in w
        H_last = ca.triu(ca.mtimes(Jl.T, Jl))
        Jg, H = ca.MX(ng, nw), lam_f * H_last
        grad = ca.gradient(0.5 * ca.sumsqr(self._last), w)
        for part in self.records:
            b, m, nx = part.blocks, part.m, part.nx
            cols, rows = self._local(part)
            Xn = ca.reshape(w[part.offset: part.offset + nx * (m + 1)], nx, m + 1)
            V = ca.vertcat(ca.repmat(z, 1, m), Xn[:, :-1], Xn[:, 1:])
            lam = ca.reshape(lam_g[part.goff: part.goff + nx * m], nx, m)
            Jg += scatter(b["jac"].sparsity_out(0), self._map(b["jac"], m)(V, part.inputs, s), rows, cols, (ng, nw))
            grad += scatter(b["grad"].sparsity_out(0), self._map(b["grad"], m)(V, part.inputs, part.Y, s), cols,
                             np.zeros((m, 1), np.int64), (nw, 1))
            if self.hessian == "exact":
                hv = self._map(b["hess"], m)(V, part.inputs, part.Y, s, lam_f, lam)
                H += scatter(b["hess"].sparsity_out(0), hv, cols, cols, (nw, nw))
            else:
                gn = self._map(b["gn"], m)(V, part.inputs, s)
                H += lam_f * scatter(b["gn"].sparsity_out(0), gn, cols, cols, (nw, nw))
        f = 0.5 * ca.sumsqr(self.r)
        self._derivatives = {
            "grad_f": ca.Function("nlp_grad_f", [w, s], [f, grad], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("nlp_jac_g", [w, s], [self.g, Jg], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [w, s, lam_f, lam_g], [H],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
            "residual": ca.Function("residual", [w, s], [self.r]),
        }
        return self._derivatives

    def solver(self, max_iter: int, tol: float, warm: bool = False) -> ca.Function:
        """IPOPT on the NLP (``warm``: the options of a stage started from a solution)."""
        nlp = {"x": self.w, "f": 0.5 * ca.sumsqr(self.r), "g": self.g, "p": self.s}
        d = self.derivatives()
        opts = dict(IPOPT_QUIET, **{"ipopt.max_iter": max_iter, "ipopt.tol": tol}, **(WARM if warm else {}))
        opts.update({k: d[k] for k in ("grad_f", "jac_g", "hess_lag")})
        return ca.nlpsol("dynamic_fit", "ipopt", nlp, opts)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lb, ub = self.prob.bounds()
        free = self.prob.free
        n_states = self.w.numel() - self.nz
        lbw = np.r_[lb[free] / self.scale[free], -np.inf * np.ones(n_states)]
        ubw = np.r_[ub[free] / self.scale[free], np.inf * np.ones(n_states)]
        for i, val in self.start.items():
            lbw[i] = ubw[i] = val
        return lbw, ubw

    def covariance(self, w: np.ndarray, at_bound: np.ndarray, s: float) -> tuple[np.ndarray, float, float, int]:
        """Gauss-Newton covariance of the free (scaled) parameters at width ``s``.

        With the continuity constraints every node is a function of its record's first
        node and the parameters, ``x_{i+1} = x_end(x_i, z)``, so the nodes' sensitivities to
        ``p = (z, first nodes)`` follow from the interval Jacobians and the reduced problem's
        Gauss-Newton matrix is ``N = sum_i T_i^T (J_r_i^T J_r_i) T_i`` (``T_i = d(z, x_i)/dp``);
        held variables (on a bound, a measured start) are dropped from ``p``. ``N = Z^T H Z``:
        the covariance ``s^2 N^-1`` is the KKT form of the module docstring without
        factorising the KKT matrix, the covariance's main cost otherwise (docs/performance.md,
        "dynamic identification: time, far starts").
        """
        nz = self.nz
        z = w[:nz]
        r = np.array(self.derivatives()["residual"](w, s)).ravel()
        n_p = nz + sum(part.nx for part in self.records)
        N = np.zeros((n_p, n_p))
        held = list(np.flatnonzero(at_bound[:nz]))
        col = nz
        for part, lay in zip(self.records, self.layout):
            nx, m, off = part.nx, part.m, part.offset
            X = w[off: off + nx * (m + 1)].reshape(nx, m + 1, order="F")
            V = np.vstack([np.tile(z[:, None], (1, m)), X[:, :-1], X[:, 1:]])
            A = _blocks_at(part.blocks["jac"], m, V, part.inputs, s)[:, :, : nz + nx]  # d x_end / d(z, x_i)
            M = _blocks_at(part.blocks["gn"], m, V, part.inputs, s)[:, : nz + nx, : nz + nx]
            M = M + np.transpose(M, (0, 2, 1)) * (1 - np.eye(nz + nx))  # the triangle, symmetrised
            T = np.zeros((nz + nx, n_p))
            T[:nz, :nz] = np.eye(nz)
            T[nz:, col: col + nx] = np.eye(nx)  # the first node: d x_0 / dp
            for i in range(m):
                N += T.T @ M[i] @ T
                T[nz:] = A[i] @ T
            if not self.prob.closed_loop:  # the end node's residuals
                sv = lay["sigma_v"]
                D = np.diag([lay["sigma_q"] ** -2, 0.0 if sv is None else sv ** -2])
                N += T[nz:].T @ D @ T[nz:]
            held += [col + j for j in range(nx) if at_bound[off + j]]
            col += nx
        free = np.setdiff1d(np.arange(n_p), held)
        dof = len(r) - len(free)
        ssr = float(r @ r)
        s2 = ssr / max(dof, 1)
        Nf = N[np.ix_(free, free)]
        d = 1.0 / np.sqrt(np.maximum(np.diag(Nf), 1e-300))  # equilibrated: node and parameter scales differ by 1e5
        try:
            Ci = d[:, None] * np.linalg.inv(d[:, None] * Nf * d[None, :]) * d[None, :]
        except np.linalg.LinAlgError:
            raise VerificationError("the fit's Gauss-Newton matrix is singular: parameters not identifiable "
                                    "from this record (fix some, or use a richer excitation)") from None
        C = np.zeros((nz, nz))
        fz = free[free < nz]
        C[np.ix_(fz, fz)] = Ci[: len(fz), : len(fz)]
        return s2 * (C + C.T) / 2, ssr, s2, dof


def _blocks_at(f: ca.Function, m: int, *args) -> np.ndarray:
    """The mapped block ``f`` evaluated: ``(m, rows, columns)``, dense."""
    out = np.array(f.map(m)(*args).full())
    return out.reshape(out.shape[0], m, -1).transpose(1, 0, 2)


def _interval_inputs(rec: TimeSeries, m: int, k: int, closed_loop: bool) -> np.ndarray:
    """Inputs of the ``m`` intervals side by side: ``k x m`` torques or ``k x 2m`` loop inputs."""
    if not closed_loop:
        return rec.tau[: m * k].reshape(m, k).T  # column i = torques of interval i
    r = loop_inputs(rec)[: m * k].reshape(m, k, 2)
    return r.transpose(1, 0, 2).reshape(k, 2 * m)


def trajectories(prob: DynamicProblem, P: np.ndarray, w: np.ndarray, tr: Transcription, s: float):
    """Node-wise (multiple-shooting) predictions at every used sample of each record."""
    out, eq, ev = [], [], []
    for rec, part in zip(prob.records, tr.records):
        k, m, nx = part.k, part.m, part.nx
        used = m * k + 1
        X = w[part.offset: part.offset + nx * (m + 1)].reshape(nx, m + 1, order="F")
        Y = np.array(part.interval.map(m)(X[:, :-1], part.inputs, P, rec.dt, s)[1])
        q = np.r_[Y[:k].ravel(order="F"), X[0, -1]]
        v = np.r_[Y[k: 2 * k].ravel(order="F"), X[1, -1]]
        v_ref = rec.v[:used] if rec.v is not None else savgol(rec.q, rec.dt, prob.window, 1)[:used]
        tr_ = {"name": rec.name, "t": rec.t[:used], "q": rec.q[:used], "q_sim": q, "v_sim": v, "v_ref": v_ref}
        if prob.closed_loop:
            tr_.update(tau=rec.tau[: used - 1], tau_sim=Y[2 * k:].ravel(order="F"))
        out.append(tr_)
        eq.append(q - rec.q[:used])
        ev.append(v - v_ref)
    return out, float(np.sqrt(np.mean(np.concatenate(eq) ** 2))), float(np.sqrt(np.mean(np.concatenate(ev) ** 2)))
