"""How a dynamic fit is solved numerically: the multiple-shooting NLP (CasADi + IPOPT).

Transcription of a :class:`~.dynamic_problem.DynamicProblem` (the pattern of CasADi's
``docs/examples/python/sysid.py``):

* the torque is held at its measured value over each sampling step (zero-order hold);
* one sampling step is the problem's step (:func:`~.dynamic_model.step_function`: the
  exact law's implicit Euler, or RK4 of the smoothed law), chained over the ``interval``
  samples of a shooting interval with ``mapaccum`` and mapped over all intervals with
  ``map``; the smoothing width ``s`` is a parameter of the NLP, so a homotopy re-solves
  the one NLP it builds;
* decision variables: the parameters, scaled by their initial values (so all are ~1),
  and the state ``(q, v)`` at every shooting node, initialised from the measurements
  (position as measured, velocity by a Savitzky-Golay derivative, or the measured
  velocity when there is one): a start far off in the parameters still starts on the
  data;
* continuity constraints ``x_end(interval i) = x_node(i + 1)``;
* residuals: the predicted position (and velocity, when measured) at *every* sample,
  each channel divided by its noise level (the residual of a Savitzky-Golay smoothing),
  so the cost is a sum of squares of standardised errors; in closed loop the force;
* IPOPT with CasADi's exact Hessian of the Lagrangian, or the Gauss-Newton Hessian
  ``J_r^T J_r`` given through ``hess_lag`` (constraint curvature dropped).

With the continuity constraints met the optimum does not depend on ``interval``: the same
model and residuals as a single-shooting output-error fit (``interval=None``), far better
conditioned on the way there.

Standard errors (:meth:`Transcription.covariance`): Gauss-Newton covariance of the
equality-constrained least-squares problem. With ``H = J_r^T J_r`` and ``G`` the
continuity Jacobian, the covariance of all decision variables is ``s^2 [K^-1]_ww`` with
``K = [[H, G^T], [G, 0]]`` (``s^2 Z (Z^T H Z)^-1 Z^T`` for a null-space basis ``Z`` of
``G``: the covariance of the reduced, single-shooting problem), ``s^2 = SSR / (n_residuals
- n_free)``; parameters on a bound are held fixed (standard error NaN). The intervals
assume white residuals.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from frictune.errors import InputError, VerificationError

from .dynamic_model import closed_loop_step, loop_inputs, noise_level, savgol, step_function
from .dynamic_problem import DynamicProblem
from .protocol import initial_velocity
from .timeseries import TimeSeries

__all__ = ["Transcription", "IPOPT_QUIET"]

IPOPT_QUIET = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}


class Transcription:
    """The multiple-shooting NLP of a :class:`DynamicProblem`."""

    def __init__(self, prob: DynamicProblem, interval: int | None, hessian: str, threads: int = 1, jit: bool = True):
        self.prob = prob
        self.step = step_function(prob.model, prob.law, prob.substeps, jit)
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
        self.s = ca.MX.sym("s")  # smoothing width: the homotopy's parameter
        self.nz = nz
        w = [z]
        w0 = [P0[free] / self.scale[free]]
        res, gaps = [], []
        self.layout = []
        self.start = {}  # index in w of a fixed initial state -> its value
        offset = nz
        for rec in prob.records:
            n = len(rec)
            k = n - 1 if interval is None else max(1, min(int(interval), n - 1))
            m = (n - 1) // k  # shooting intervals; trailing samples beyond m*k are dropped
            used = m * k + 1
            cl = prob.closed_loop
            X = ca.MX.sym("X", 4 if cl else 2, m + 1)
            w.append(ca.vec(X))
            vel = rec.v if rec.v is not None else savgol(rec.q, rec.dt, prob.window, 1)
            nodes = np.arange(m + 1) * k
            init = [rec.q[nodes], vel[nodes]]
            if prob.start == "measured" and not cl:  # the start a simulation of the record uses
                init[1] = init[1].copy()
                init[1][0] = initial_velocity(rec)
                self.start.update({offset: rec.q[0], offset + 1: init[1][0]})
            offset += (4 if cl else 2) * (m + 1)
            if cl:  # controller memory: the two previous sampled positions
                init += [rec.q[np.maximum(nodes - 1, 0)], rec.q[np.maximum(nodes - 2, 0)]]
            w0.append(np.vstack(init).ravel(order="F"))
            interval_f = self._interval(k, rec.loop if cl else None)
            F = interval_f.map(m, "thread", threads) if threads > 1 else interval_f.map(m)
            outs = F(X[:, :-1], _interval_inputs(rec, m, k, cl), ca.repmat(P, 1, m), rec.dt, self.s)
            Xend, Xin = outs[0], outs[1]
            gaps.append(ca.vec(Xend - X[:, 1:]))
            sq = noise_level(rec.q, rec.dt, prob.window)
            sv = noise_level(rec.v, rec.dt, prob.window) if rec.v is not None else None
            # predictions in sample order: node sample, then the k-1 inner samples
            idx = (nodes[:-1][None, :] + np.arange(k)[:, None]).ravel(order="F")  # samples, in order
            if cl:
                st = noise_level(rec.tau, rec.dt, prob.window)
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
        """``interval(x0, U, P, dt, s) -> (x_end, inner[, tau])``: ``k`` chained sample steps.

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
        s = ca.MX.sym("s")
        if k == 1:
            return ca.Function("interval", [x0, U, P, dt, s], [self.step(x0, U, P, dt, s), ca.MX(0, 1)])
        Xs = self.step.mapaccum("acc", k)(x0, U.T, ca.repmat(P, 1, k), ca.repmat(dt, 1, k), ca.repmat(s, 1, k))
        inner = ca.vertcat(Xs[0, : k - 1].T, Xs[1, : k - 1].T)
        return ca.Function("interval", [x0, U, P, dt, s], [Xs[:, -1], inner])

    def _cl_interval(self, k: int, loop) -> ca.Function:
        x0 = ca.MX.sym("x0", 4)
        U = ca.MX.sym("U", k, 2)
        P = ca.MX.sym("P", self.step.size1_in(2))
        dt = ca.MX.sym("dt")
        s = ca.MX.sym("s")
        S, T = closed_loop_step(self.step, loop).mapaccum("cl_acc", k)(x0, U.T, ca.repmat(P, 1, k), ca.repmat(dt, 1, k),
                                                                       ca.repmat(s, 1, k))
        inner = ca.vertcat(S[0, : k - 1].T, S[1, : k - 1].T) if k > 1 else ca.MX(0, 1)
        return ca.Function("cl_interval", [x0, U, P, dt, s], [S[:, -1], inner, T.T])

    def solver(self, max_iter: int, tol: float) -> ca.Function:
        nlp = {"x": self.w, "f": 0.5 * ca.sumsqr(self.r), "g": self.g, "p": self.s}
        opts = dict(IPOPT_QUIET)
        opts.update({"ipopt.max_iter": max_iter, "ipopt.tol": tol})
        if self.hessian == "gauss-newton":
            Jr = ca.jacobian(self.r, self.w)
            lf = ca.MX.sym("lam_f")
            lg = ca.MX.sym("lam_g", self.g.numel())
            H = ca.triu(lf * ca.mtimes(Jr.T, Jr))
            opts["hess_lag"] = ca.Function("nlp_hess_l", [self.w, self.s, lf, lg], [H],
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
        for i, val in self.start.items():
            lbw[i] = ubw[i] = val
        return lbw, ubw

    def covariance(self, w: np.ndarray, at_bound: np.ndarray, s: float) -> tuple[np.ndarray, float, float, int]:
        """Gauss-Newton covariance of the free (scaled) parameters via the KKT system (width ``s``)."""
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu

        f = ca.Function("rjg", [self.w, self.s], [self.r, ca.jacobian(self.r, self.w), ca.jacobian(self.g, self.w)])
        r, Jr, G = f(w, s)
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


def _interval_inputs(rec: TimeSeries, m: int, k: int, closed_loop: bool) -> np.ndarray:
    """Inputs of the ``m`` intervals side by side: ``k x m`` torques or ``k x 2m`` loop inputs."""
    if not closed_loop:
        return rec.tau[: m * k].reshape(m, k).T  # column i = torques of interval i
    r = loop_inputs(rec)[: m * k].reshape(m, k, 2)
    return r.transpose(1, 0, 2).reshape(k, 2 * m)


def trajectories(prob: DynamicProblem, P: np.ndarray, w: np.ndarray, tr: Transcription, s: float):
    """Node-wise (multiple-shooting) predictions at every used sample of each record."""
    out, eq, ev = [], [], []
    off = tr.nz
    for rec, lay in zip(prob.records, tr.layout):
        k, m, used = lay["k"], lay["m"], lay["used"]
        nx = 4 if prob.closed_loop else 2
        X = w[off: off + nx * (m + 1)].reshape(nx, m + 1, order="F")
        off += nx * (m + 1)
        F = tr._interval(k, rec.loop if prob.closed_loop else None).map(m)
        outs = F(X[:, :-1], _interval_inputs(rec, m, k, prob.closed_loop), np.tile(P.reshape(-1, 1), (1, m)), rec.dt, s)
        Xin = np.array(outs[1]).reshape(2 * (k - 1), m) if k > 1 else np.zeros((0, m))
        q = np.vstack([X[0, :-1], Xin[: k - 1]]).ravel(order="F")
        v = np.vstack([X[1, :-1], Xin[k - 1:]]).ravel(order="F")
        q, v = np.r_[q, X[0, -1]], np.r_[v, X[1, -1]]
        v_ref = rec.v[:used] if rec.v is not None else savgol(rec.q, rec.dt, prob.window, 1)[:used]
        tr_ = {"name": rec.name, "t": rec.t[:used], "q": rec.q[:used], "q_sim": q, "v_sim": v, "v_ref": v_ref}
        if prob.closed_loop:
            tr_.update(tau=rec.tau[: used - 1], tau_sim=np.array(outs[2]).ravel(order="F"))
        out.append(tr_)
        eq.append(q - rec.q[:used])
        ev.append(v - v_ref)
    return out, float(np.sqrt(np.mean(np.concatenate(eq) ** 2))), float(np.sqrt(np.mean(np.concatenate(ev) ** 2)))
