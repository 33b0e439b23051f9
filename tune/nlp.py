"""Multiple-shooting transcription of a :class:`~frictune.tune.problem.TuneProblem`.

One NLP over all scenarios; every scenario has its own trajectory of the closed loop
``x = (q, v, c)`` on ``N`` intervals of the tuning horizon, and all share the gains.

- **Gains** are decision variables in log space, ``theta = log(gains)``, inside the
  problem's bounds (so every gain stays positive and realisable on the drive).
- **Step function**: one interval is one step of the 2-stage Radau IIA method (order 3,
  L-stable, stiffly accurate), so the stiffness of the smoothed friction (velocity pole
  ``~ -(Fs/eps)/J``) costs no substeps; its inner stage is lifted into the NLP
  (``K1``) and the end of the step is the next node. The closed-loop right-hand side is
  the scheme's own :meth:`~frictune.schemes.Scheme.torque` /
  :meth:`~frictune.schemes.Scheme.controller_rhs` and the plant's
  :meth:`~frictune.schemes.Plant.acceleration` with smoothed friction, evaluated on
  CasADi symbols: the equations are not re-typed here. The step, written once in SX, is
  mapped over all ``S x N`` intervals (``Function.map``).
- **Constraints**: Radau collocation/continuity equations, ``|tau| <= backoff * tau_max``
  at every node and inner stage (``backoff`` is 1 unless verification asks for less, see
  :meth:`RobustNLP.tighten`),
  the design rules of DESIGN.md section 2 (Indri: frozen-coefficient Routh-Hurwitz at
  ``d = 0`` and at the steepest Stribeck slope of every scenario, with a margin; Mallon:
  ``L >= margin * L_rule`` as a bound), with a sampled implementation every linearised
  pole inside ``|s| <= POLE_LIMIT / Ts`` (Jury's test on the characteristic polynomial),
  the settling band on the nodes after the settling time (bounds on ``q``, with a
  margin), and the epigraph ``cost_s <= gamma`` for the worst-case objective.
- **Cost** per scenario: ISE or ITAE by the trapezoidal rule on the nodes, as
  :mod:`frictune.metrics` computes it on a simulated trajectory, plus
  ``effort * int (tau/tau_max)^2 dt``.
- **Homotopy** in the smoothing width ``eps`` (a parameter of the one NLP, so it is built
  once): solved for each ``eps`` in turn. Every stage starts from a forward simulation of
  every scenario with the same Radau step (so the continuity constraints hold at the
  start), never from zeros: the first at the starting gains, the later ones at the
  previous stage's gains, with its multipliers; the intermediate stages stop on IPOPT's
  central path (``MU_CENTER``) so that the next warm start is well centred.
- **Derivatives**: IPOPT's constraint Jacobian and Lagrangian Hessian are assembled from
  per-interval SX blocks (:mod:`frictune.tune.blocks`), the same matrices as CasADi's MX
  AD gives, 4-5x cheaper to evaluate and to build.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from ..sampling import char_poly3, disk_conditions, linear_matrix, own_pole
from ..schemes import Plant
from .blocks import assemble, interval_blocks
from .problem import TuneProblem

__all__ = ["RobustNLP", "NLPSolution"]

# 2-stage Radau IIA: c = (1/3, 1)
_A = ((5.0 / 12.0, -1.0 / 12.0), (3.0 / 4.0, 1.0 / 4.0))
_C1 = 1.0 / 3.0
#: smoothing of |e| in ITAE [rad] (ITAE only)
_ABS_DELTA = 1e-5
#: parameters of one interval: J, qr, friction scale, t_k, eps, h
_NP = 6
#: barrier parameter at which the intermediate eps stages stop (on the central path).
#: Measured on Table 1 (1-9 inertias, 40-60 intervals, starts with 1-3x the observer gain):
#: 1e-5 lets the middle stage wander (380 iterations, Mallon), 1e-4 and up lose the last
#: stage on some starts (the central path moves too far below it: full Newton steps off
#: the stiff eps = 0.01 trajectory, 380 iterations, not converged), 3e-5 converges on all.
MU_CENTER = 3e-5


def _grid(horizon: float, n: int) -> np.ndarray:
    """Node times: uniform, except the first uniform interval split geometrically.

    Right after the step the torque changes fastest (Mallon's compensation switches in on
    the observer's time scale, ``1/L``), and ``|tau| <= tau_max`` is only imposed on nodes;
    the first interval is therefore split into 8 intervals, from ``h/64`` up. ``n`` is the
    total number of intervals.
    """
    n_fine = 8
    h = horizon / (n - n_fine + 1)
    fine = h * np.geomspace(1.0 / 64.0, 1.0, n_fine)
    fine = fine / fine.sum() * h
    t = np.concatenate([[0.0], np.cumsum(fine), h + h * np.arange(1, n - n_fine + 1)])
    t[-1] = horizon
    return t


@dataclass
class NLPSolution:
    """What the NLP found and predicts.

    Attributes
    ----------
    gains : dict
        Optimal gains.
    start_gains : dict
        The starting gains (linear design).
    success : bool
        IPOPT's success flag at the final eps.
    status : str
        IPOPT's return status at the final eps.
    stages : list of dict
        Per homotopy stage: ``eps``, ``iterations``, ``status``, ``seconds``, ``objective``.
    t : ndarray (N+1,)
        Node times [s].
    q, v, tau : ndarray (S, N+1)
        Predicted trajectories at the nodes, per scenario.
    cost : ndarray (S,)
        Predicted cost (tracking + effort) per scenario.
    tracking : ndarray (S,)
        Predicted tracking cost (ISE or ITAE alone) per scenario.
    seconds : float
        Wall time of build + initial guess + all solves.
    build_seconds : float
        Wall time of the NLP construction.
    """

    gains: dict
    start_gains: dict
    success: bool
    status: str
    stages: list
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    cost: np.ndarray
    tracking: np.ndarray
    seconds: float
    build_seconds: float
    iterations: int = 0
    info: dict = field(default_factory=dict)

    @property
    def worst_cost(self) -> float:
        return float(np.max(self.cost))

    def to_dict(self) -> dict:
        return {
            "gains": self.gains, "start_gains": self.start_gains, "success": self.success,
            "status": self.status, "stages": self.stages, "iterations": self.iterations,
            "predicted_cost": self.cost.tolist(), "predicted_tracking": self.tracking.tolist(),
            "seconds": self.seconds, "build_seconds": self.build_seconds,
        }


class RobustNLP:
    """The multiple-shooting NLP of a tuning problem (built once, solved per eps).

    Parameters
    ----------
    problem : TuneProblem
        The task.
    hessian : {"exact", "limited-memory"}
        IPOPT's Hessian approximation.
    max_iter : int
        IPOPT iteration limit per homotopy stage.
    expand : bool
        Expand the MX graph to SX (measured: slower to build, ~25 s for 6 scenarios).
    jit : bool
        Compile the NLP functions with gcc (measured: iterations ~2x faster, but the
        compilation costs ~8 s per build, more than a whole solve).
    max_seconds : float
        Wall-time limit of one IPOPT call: a stage that wanders (seen in restoration on
        infeasible problems, with MUMPS growing its memory) ends as not converged instead
        of running on for many minutes.
    derivatives : {"blocks", "casadi"}
        How IPOPT's Jacobian and Hessian are formed: assembled from per-interval blocks
        (default; exact Hessian only) or CasADi's MX AD of the whole NLP (the reference
        the blocks are tested against).
    """

    def __init__(self, problem: TuneProblem, hessian: str = "exact", max_iter: int = 300, expand: bool = False,
                 jit: bool = False, max_seconds: float = 60.0, derivatives: str = "blocks"):
        self.max_seconds = max_seconds
        self.derivatives = derivatives
        self.expand = expand
        self.jit = jit
        t0 = time.perf_counter()
        self.problem = problem
        self.hessian = hessian
        self.max_iter = max_iter
        self.names = problem.make_scheme(problem.linear_design()).gain_names
        self.scen = problem.scenarios()
        self.S = len(self.scen)
        self.N = problem.intervals
        self.grid = _grid(problem.horizon, self.N)
        self._build_step()
        self._build_nlp()
        self.build_seconds = time.perf_counter() - t0

    # ------------------------------------------------------------------ step
    def _closed_loop(self, theta, p):
        """Symbolic scheme and plant of one scenario; ``p = (J, qr, scale, t, eps)``."""
        pr = self.problem
        gains = {k: ca.exp(theta[i]) for i, k in enumerate(self.names)}
        sch = pr.make_scheme(gains)
        fr = pr.friction.scaled(Fs=p[2], Fc=p[2])
        return sch, Plant(p[0], fr)

    @staticmethod
    def _lift_gain(sch):
        """NLP coordinate of the controller state: ``y = c + k * (q or v)``.

        Mallon's ``z`` and Indri's ``xi`` are large differences of large numbers (``z =
        vhat - L q``, ``xi = dhat - mu v``); the NLP uses the physical signal instead
        (``vhat``, ``dhat``), a constant linear change of coordinates that commutes with
        the Radau step and keeps the constraints well scaled.
        """
        return (sch.L, 0) if sch.name == "mallon" else (sch.mu, 1)

    def _to_c(self, sch, y):
        k, which = self._lift_gain(sch)
        return y[2] - k * y[which]

    def _rhs(self, sch, plant, y, qr, eps):
        q, v = y[0], y[1]
        c = (self._to_c(sch, y),)
        tau = sch.torque(q, v, c, qr, eps=eps)
        acc = plant.acceleration(v, tau, eps=eps)
        dc = sch.controller_rhs(q, v, c, qr, eps=eps)
        k, which = self._lift_gain(sch)
        return ca.vertcat(v, acc, dc[0] + k * (v if which == 0 else acc)), tau

    def _integrand(self, x, tau, t, qr):
        e = x[0] - qr
        track = e**2 if self.problem.cost == "ise" else t * ca.sqrt(e**2 + _ABS_DELTA**2)
        return track, (tau / self.problem.tau_max) ** 2

    def _build_step(self) -> None:
        nx = 3
        xk, K1, xn = ca.SX.sym("xk", nx), ca.SX.sym("K1", nx), ca.SX.sym("xn", nx)
        th = ca.SX.sym("theta", len(self.names))
        p = ca.SX.sym("p", _NP)
        sch, plant = self._closed_loop(th, p)
        qr, tk, eps, h = p[1], p[3], p[4], p[5]
        f0, tau0 = self._rhs(sch, plant, xk, qr, eps)
        f1, tau1 = self._rhs(sch, plant, K1, qr, eps)
        f2, tau2 = self._rhs(sch, plant, xn, qr, eps)
        res = ca.vertcat(
            K1 - xk - h * (_A[0][0] * f1 + _A[0][1] * f2),
            xn - xk - h * (_A[1][0] * f1 + _A[1][1] * f2),
        )
        a0, w0 = self._integrand(xk, tau0, tk, qr)
        a2, w2 = self._integrand(xn, tau2, tk + h, qr)
        dtrack = 0.5 * h * (a0 + a2)
        deff = 0.5 * h * (w0 + w2)
        self.step = ca.Function("radau_step", [xk, K1, xn, th, p], [res, tau0, tau1, tau2, dtrack, deff],
                                ["xk", "K1", "xn", "theta", "p"], ["res", "tau_k", "tau_1", "tau_n", "dtrack", "deff"])
        # the same step as an implicit function, for the forward simulation
        z = ca.vertcat(K1, xn)
        resf = ca.Function("res", [z, xk, th, p], [res])
        rf = ca.rootfinder("radau_solve", "newton", resf, {"abstol": 1e-12, "max_iter": 60, "error_on_fail": False})
        sol = rf(ca.vertcat(xk, xk), xk, th, p)
        self._fwd = ca.Function("fwd", [xk, th, p], [sol[nx:], sol[:nx]]).mapaccum(self.N)
        # initial state and the Indri design rule (functions of the gains)
        c0 = sch.initial_state(0.0, 0.0, qr)[0]
        x0 = ca.vertcat(0.0, 0.0, c0 + self._lift_gain(sch)[0] * 0.0)  # y = c + k (q0 or v0), q0 = v0 = 0
        self._x0 = ca.Function("x0", [th, p], [x0])

    # ------------------------------------------------------------------ NLP
    def _params(self, eps) -> np.ndarray:
        """Interval parameters, shape (_NP, S*N): scenario-major, interval-minor."""
        tk = self.grid[:-1]
        hk = np.diff(self.grid)
        cols = []
        for _, row in self.scen.iterrows():
            blk = np.vstack([np.full(self.N, row.J), np.full(self.N, row.qr), np.full(self.N, row.scale),
                             tk, np.full(self.N, 1.0), hk])
            cols.append(blk)
        P = np.hstack(cols)
        return P

    def _build_nlp(self) -> None:
        pr, S, N = self.problem, self.S, self.N
        M = S * N
        ng = len(self.names)
        theta = ca.MX.sym("theta", ng)
        gamma = ca.MX.sym("gamma")
        K = ca.MX.sym("K", 3, M)
        X = ca.MX.sym("X", 3, M)
        C = ca.MX.sym("C", 1, M)  # running cost at the end of each interval (lifted)
        eps = ca.MX.sym("eps")
        cref = ca.MX.sym("cref")  # cost scale (cost at the starting point)
        backoff = ca.MX.sym("backoff")  # the NLP's torque limit as a fraction of tau_max
        P0 = ca.DM(self._params(1.0))
        P = ca.vertcat(P0[:4, :], ca.repmat(eps, 1, M), P0[5:, :])
        x0s = [self._x0(theta, P0[:, s * N]) for s in range(S)]
        Xk = ca.horzcat(*[ca.horzcat(x0s[s], X[:, s * N: s * N + N - 1]) for s in range(S)])
        fmap = self.step.map(M)
        res, tau_k, tau_1, tau_n, dtrack, deff = fmap(Xk, K, X, theta, P)
        track = ca.sum1(ca.reshape(dtrack, N, S)).T
        # running cost as a lifted chain: keeps every constraint row local (sparse Jacobian)
        Ck = ca.horzcat(*[ca.horzcat(0, C[:, s * N: s * N + N - 1]) for s in range(S)])
        last = [s * N + N - 1 for s in range(S)]
        cost = C[:, last].T
        g = [ca.vec(res), (C - Ck - dtrack - pr.effort * deff).T]
        lbg = [np.zeros(6 * M), np.zeros(M)]
        ubg = [np.zeros(6 * M), np.zeros(M)]
        tm = pr.tau_max * backoff
        for tau in (tau_k, tau_1):
            g.append(ca.vec(tau) / tm)
            lbg.append(-np.ones(M))
            ubg.append(np.ones(M))
        g.append(ca.vec(tau_n[last]) / tm)
        lbg.append(-np.ones(S))
        ubg.append(np.ones(S))
        n_local = len(g)  # the groups of rows that belong to single intervals (see _block_derivatives)
        settle = []  # the settling spec on the nodes, |q - qr| <= margin * band for t >= settle: bounds on q
        if pr.settle_constraint:
            tn = self.grid[1:]
            band = pr.settle_constraint * pr.spec.band * pr.step
            settle = [(s * N + k, float(P0[1, s * N + k])) for s in range(S) for k in range(N)
                      if tn[k] >= pr.spec.settle - 1e-12]
        rules, rule_names = self._design_rules(theta)
        if rules:
            g.append(ca.vertcat(*rules))
            lbg.append(np.zeros(len(rules)))
            ubg.append(np.full(len(rules), np.inf))
        self.rule_names = rule_names
        if pr.objective == "worst":
            g.append(cost / cref - gamma)
            lbg.append(np.full(S, -np.inf))
            ubg.append(np.zeros(S))
            obj = gamma
        else:
            obj = ca.sum1(cost) / (S * cref)
        w = ca.vertcat(theta, gamma, ca.vec(K), ca.vec(X), ca.vec(C))
        self.nw = w.shape[0]
        self._lbg = np.concatenate(lbg)
        self._ubg = np.concatenate(ubg)
        nlp = {"x": w, "f": obj, "g": ca.vertcat(*g), "p": ca.vertcat(eps, cref, backoff)}
        opts = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": self.max_iter, "ipopt.max_wall_time": float(self.max_seconds), "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_iter": 5,
            "ipopt.mu_strategy": "adaptive",
            "ipopt.hessian_approximation": self.hessian, "expand": self.expand,
            # MUMPS ordering QAMD: with block derivatives the KKT solve is ~2/3 of an iteration;
            # measured (Table 1, 5 inertias, min of 2 runs): 0.82 -> 0.71 s Indri, 0.83 -> 0.69 s
            # Mallon, 9 inertias 1.80 -> 1.56 s and 1.89 -> 1.47 s; same iterations
            "ipopt.mumps_pivot_order": 6,
        }
        if self.jit:  # measured: ~2x faster iterations, but ~8 s of gcc per build (does not pay)
            opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}})
        if self.derivatives == "blocks" and self.hessian == "exact" and not ca.depends_on(x0s[0], theta):
            opts.update(self._block_derivatives(w, nlp, ca.vertcat(*g[n_local:]), Xk, K, X, C, Ck, theta, P, tm))
        self.solver = ca.nlpsol("robust_tuning", "ipopt", nlp, opts)
        # The eps homotopy with IPOPT (measured on Table 1, 1-9 inertias, 40-60 intervals):
        # warm starts from a fully converged stage (complementarity ~1e-9) need 10-60
        # iterations and sometimes hundreds; from a point held on the central path at
        # mu = MU_CENTER (``mu_target``) and restarted there, the middle stage takes 4-11.
        # So every stage but the last stops centred, and the last starts from that mu.
        # Each has a fallback for when it does not converge: the plain solver from the same
        # point (cold) or an adaptive barrier from mu = 1e-3 (warm).
        # All instances reuse the first one's derivative functions.
        shared = {k: self.solver.get_function(f"nlp_{k.replace('lag', 'l')}") for k in ("grad_f", "jac_g", "hess_lag")}
        warm = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": MU_CENTER, "ipopt.mu_strategy": "monotone",
                "ipopt.warm_start_bound_push": 1e-8, "ipopt.warm_start_mult_bound_push": 1e-8,
                "ipopt.warm_start_slack_bound_push": 1e-8, "ipopt.max_iter": min(self.max_iter, 80)}
        loose = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3, "ipopt.warm_start_bound_push": 1e-5,
                 "ipopt.warm_start_mult_bound_push": 1e-5, "ipopt.warm_start_slack_bound_push": 1e-5}

        def make(name, extra):
            return ca.nlpsol(f"robust_tuning_{name}", "ipopt", nlp, dict(opts, **shared, **extra))

        fallback = make("warm_fallback", loose)
        self._solvers = {
            ("cold", False): [make("centred", {"ipopt.mu_target": MU_CENTER, "ipopt.mu_strategy": "monotone",
                                               "ipopt.max_iter": min(self.max_iter, 150)}), self.solver],
            ("cold", True): [self.solver],
            ("warm", False): [make("warm_centred", dict(warm, **{"ipopt.mu_target": MU_CENTER})), fallback],
            ("warm", True): [make("warm", warm), fallback],
        }
        self._outputs = ca.Function("outputs", [w, eps], [cost, track, tau_k, tau_n[last], X])
        # running cost of a trajectory (to initialise the lifted chain)
        inc = ca.reshape(dtrack + pr.effort * deff, N, S)
        run = ca.vertcat(*[ca.cumsum(inc[:, s]) for s in range(S)])
        self._running = ca.Function("running", [w, eps], [run])
        lbw = np.full(self.nw, -np.inf)
        ubw = np.full(self.nw, np.inf)
        for i, k in enumerate(self.names):
            lo, hi = pr.bounds[k]
            if k == "L" and pr.r == 1.0:
                lo = max(lo, pr.rule_margin * pr.observer_rule())
            lbw[i], ubw[i] = np.log(lo), np.log(hi)
        for j, qr_j in settle:  # q at node j (X[0, j])
            i = len(self.names) + 1 + 3 * M + 3 * j
            lbw[i], ubw[i] = qr_j - band, qr_j + band
        self._lbw, self._ubw = lbw, ubw

    def _block_derivatives(self, w, nlp, rest, Xk, K, X, C, Ck, theta, P, tm):
        """``jac_g`` and ``hess_lag`` for IPOPT from per-interval blocks (:mod:`.blocks`);
        the same matrices as CasADi's, cheaper to evaluate."""
        ng = len(self.names)
        jac, hess = interval_blocks(self.step, ng, self.problem.effort)
        Z = ca.vertcat(Xk, K, X, ca.repmat(theta, 1, self.S * self.N), Ck, C)
        g, p = nlp["g"], nlp["p"]
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
        n_step = g.shape[0] - rest.shape[0]  # the per-interval rows come first
        J1, H1 = assemble(jac, hess, Z, P, 1 / tm, lam_g[:n_step], self.S, self.N, ng, self.nw)
        J = ca.vertcat(J1, ca.jacobian(rest, w))
        H = H1 + ca.triu(ca.hessian(lam_f * nlp["f"] + ca.dot(lam_g[n_step:], rest), w)[0])
        return {"jac_g": ca.Function("nlp_jac_g", [w, p], [g, J], ["x", "p"], ["g", "jac_g_x"]),
                "hess_lag": ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [H],
                                        ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])}

    def _design_rules(self, theta):
        """Constraints ``>= 0`` on the gains alone: DESIGN.md's rules and the sampled pole bound."""
        out, names = self._indri_rules(theta)
        if self.problem.sampling is not None:
            o, n = self._pole_bounds(theta)
            out += o
            names += n
        return out, names

    def _indri_rules(self, theta):
        """Indri: frozen Routh-Hurwitz (a2 > 0, a2 a1 >= margin a0) per scenario inertia."""
        pr = self.problem
        if pr.scheme != "indri":
            return [], []
        Kp, Kv, mu = (ca.exp(theta[i]) for i in range(3))
        out, names = [], []
        for J in pr.inertias:
            for s in pr.friction_scales:
                rho = pr.Jhat / J
                ds = [0.0]
                if pr.stribeck_rule:
                    f = pr.friction if s == 1.0 else pr.friction.scaled(Fs=s, Fc=s)
                    slope = max(float(f.positive.B) - f.positive.max_slope(),
                                float(f.negative.B) - f.negative.max_slope())
                    ds.append(min(slope, 0.0) / J)
                for d in ds:
                    a2 = rho * (Kv + mu) + d
                    a1 = rho * (Kp + mu * Kv)
                    a0 = rho * mu * Kp
                    scale = rho * (Kv + mu)
                    out.append(a2 / scale - 0.05)
                    out.append(a2 * a1 / a0 - pr.rule_margin)
                    names += [f"a2>0 (J={J:.4g}, d={d:.3g})", f"a2 a1 >= {pr.rule_margin:g} a0 (J={J:.4g}, d={d:.3g})"]
        return out, names

    def _pole_bounds(self, theta):
        """Sampled controller: every pole of the linearised loop of every tuning inertia, and
        the controller state's own pole, inside ``|s| <= POLE_LIMIT / Ts`` (Jury's test on the
        characteristic polynomial, smooth in the gains; :mod:`frictune.sampling`)."""
        pr = self.problem
        R = pr.pole_radius
        sch = pr.make_scheme({k: ca.exp(theta[i]) for i, k in enumerate(self.names)})
        out, names = [], []
        for J in pr.inertias:
            coeffs = char_poly3(linear_matrix(sch, Plant(float(J), pr.friction)))
            for i, c in enumerate(disk_conditions(coeffs, R)):
                out.append(c)
                names.append(f"closed-loop poles |s| <= {R:.4g} 1/s (J={J:.4g}, Jury {i + 1})")
        a = own_pole(sch)
        if isinstance(a, ca.MX) and ca.depends_on(a, theta):  # Indri's observer state is a pure integrator
            out.append(1.0 + a / R)
            names.append(f"observer's own pole |a| <= {R:.4g} 1/s")
        return out, names

    def _running_cost(self, w, eps) -> np.ndarray:
        return np.asarray(self._running(w, eps)).ravel()

    # ------------------------------------------------------------------ solve
    def forward(self, gains: dict, eps: float):
        """Forward simulation of every scenario with the Radau step (the initial guess).

        Returns
        -------
        K, X : ndarray (3, S*N)
            Inner stages and nodes, scenario-major.
        """
        th = np.log([gains[k] for k in self.names])
        P = self._params(1.0)
        P[4, :] = eps
        Ks, Xs = [], []
        for s in range(self.S):
            blk = P[:, s * self.N:(s + 1) * self.N]
            x0 = self._x0(th, blk[:, 0])
            Xn, K1 = self._fwd(x0, th, blk)
            Ks.append(np.asarray(K1))
            Xs.append(np.asarray(Xn))
        return np.hstack(Ks), np.hstack(Xs)

    def solve(self, start: dict | None = None, progress: Callable[[str], None] | None = None) -> NLPSolution:
        """Run the eps homotopy from ``start`` (default: the linear design).

        Parameters
        ----------
        start : dict, optional
            Starting gains.
        progress : callable, optional
            Called with a one-line message at each stage.
        """
        t0 = time.perf_counter()
        pr = self.problem
        say = progress or (lambda msg: None)
        start = dict(start or pr.linear_design())
        th0 = np.log([start[k] for k in self.names])
        th0 = np.clip(th0, self._lbw[: len(self.names)], self._ubw[: len(self.names)])
        start = {k: float(np.exp(v)) for k, v in zip(self.names, th0)}
        say(f"forward simulation of {self.S} scenarios at the starting gains "
            + ", ".join(f"{k}={v:.4g}" for k, v in start.items()))
        w0, cost0 = self._simulated_point(np.concatenate([th0, [1.0], np.zeros(self.nw - len(th0) - 1)]), pr.eps[0])
        if not np.all(np.isfinite(w0)):
            raise RuntimeError("the forward simulation at the starting gains diverged")
        cref = float(np.max(cost0)) if pr.objective == "worst" else float(np.mean(cost0))
        w0[len(self.names)] = float(np.max(cost0)) / cref
        self._state = {"w": w0, "w_eps": pr.eps[0], "lam_x": None, "lam_g": None, "cref": cref, "start": start, "stages": [],
                       "iterations": 0, "elapsed": time.perf_counter() - t0}
        for i, eps in enumerate(pr.eps):
            self._stage(eps, 1.0, f"eps={eps:g} ({i + 1}/{len(pr.eps)})", say)
        return self._solution()

    def tighten(self, backoff: float, progress: Callable[[str], None] | None = None) -> NLPSolution:
        """Re-solve with the torque limit ``backoff * tau_max`` (< 1), the eps homotopy
        again from the last solution's trajectory.

        For when verification shows a torque peak the NLP did not see (from the sampled
        controller, or between nodes): the NLP's limit is backed off by the measured excess.
        Measured on Table 1: a dual warm start at the final eps needs ~250 iterations after
        such a change, the homotopy from the old primal point ~70 in all.
        """
        if not getattr(self, "_state", None):
            raise RuntimeError("solve() first")
        say = progress or (lambda msg: None)
        self._state.update(lam_x=None, lam_g=None)
        for i, eps in enumerate(self.problem.eps):
            self._stage(eps, backoff, f"torque limit {backoff:.3g} tau_max, eps={eps:g} ({i + 1}/{len(self.problem.eps)})",
                        say)
        return self._solution()

    def _stage(self, eps: float, backoff: float, what: str, say) -> None:
        st_ = self._state
        ts = time.perf_counter()
        cref = st_["cref"]
        args = dict(x0=st_["w"], lbx=self._lbw, ubx=self._ubw, lbg=self._lbg, ubg=self._ubg, p=[eps, cref, backoff])
        warm = st_["lam_x"] is not None
        if warm:
            args.update(lam_x0=st_["lam_x"], lam_g0=st_["lam_g"])
        if st_["w_eps"] != eps:
            args["x0"] = self._resimulate(st_["w"], eps)
        n_it = 0
        final = eps == self.problem.eps[-1]
        for solver in self._solvers[("warm" if warm else "cold", final)]:
            sol = solver(**args)
            st = solver.stats()
            status, success = st["return_status"], bool(st["success"])
            n_it += int(st.get("iter_count", 0))
            if success:
                break
        w0 = np.asarray(sol["x"]).ravel()
        gains = {k: float(np.exp(w0[j])) for j, k in enumerate(self.names)}
        obj = float(sol["f"]) * cref
        secs = time.perf_counter() - ts
        st_.update(w=w0, w_eps=eps, lam_x=sol["lam_x"], lam_g=sol["lam_g"], status=status, success=success, eps=eps,
                   gains=gains, iterations=st_["iterations"] + n_it, elapsed=st_["elapsed"] + secs)
        st_["stages"].append({"eps": eps, "backoff": backoff, "iterations": n_it, "status": status,
                              "seconds": secs, "objective": obj, "gains": gains})
        say(f"{what}: {status}, {n_it} iterations, {secs:.2f} s, "
            f"{'worst' if self.problem.objective == 'worst' else 'mean'} cost {obj:.5g}, "
            + ", ".join(f"{k}={v:.4g}" for k, v in gains.items()))

    def _simulated_point(self, w: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
        """``w`` with its trajectories and running costs replaced by a forward simulation at
        its gains and ``eps``; and the cost per scenario of that point."""
        ng, M = len(self.names), self.S * self.N
        K, X = self.forward({k: float(np.exp(v)) for k, v in zip(self.names, w[:ng])}, eps)
        w1 = np.array(w, dtype=float)
        w1[ng + 1: ng + 1 + 3 * M] = K.ravel(order="F")
        w1[ng + 1 + 3 * M: ng + 1 + 6 * M] = X.ravel(order="F")
        w1[-M:] = self._running_cost(w1, eps)
        return w1, np.asarray(self._outputs(w1, eps)[0]).ravel()

    def _resimulate(self, w: np.ndarray, eps: float) -> np.ndarray:
        """The warm start of a stage at ``eps``: :meth:`_simulated_point` at ``w``'s gains,
        with the epigraph variable raised to the new worst cost.

        A stage's solution violates the next eps's collocation equations by 30-50 at 48-60
        intervals (measured, Indri, Table 1) where the smoothed friction changes near v = 0;
        the simulated trajectory satisfies them (where Newton converges on every step: at
        60 intervals, not on every stick transition of much longer ones), and only
        inequality constraints are a little off.
        """
        w1, cost = self._simulated_point(w, eps)
        w1[len(self.names)] = max(w1[len(self.names)], float(np.max(cost)) / self._state["cref"])
        return w1

    def _solution(self) -> NLPSolution:
        st_ = self._state
        w0, eps = st_["w"], st_["eps"]
        cost, track, tau_k, tau_last, Xs = (np.asarray(a) for a in self._outputs(w0, eps))
        S, N = self.S, self.N
        Xs = Xs.reshape(3, S, N)
        x0 = np.hstack([np.asarray(self._x0(w0[: len(self.names)], self._params(1.0)[:, s * N])) for s in range(S)])
        q = np.hstack([x0[0][:, None], Xs[0]])
        v = np.hstack([x0[1][:, None], Xs[1]])
        tau = np.hstack([tau_k.reshape(S, N), tau_last.reshape(S, 1)])
        return NLPSolution(
            gains=st_["gains"], start_gains=st_["start"], success=st_["success"], status=st_["status"],
            stages=list(st_["stages"]), t=self.grid.copy(), q=q, v=v, tau=tau, cost=cost.ravel(),
            tracking=track.ravel(), seconds=st_["elapsed"] + self.build_seconds,
            build_seconds=self.build_seconds, iterations=st_["iterations"],
        )
