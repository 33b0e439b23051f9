"""Multiple-shooting transcription of a :class:`~frictune.tune.problem.TuneProblem`.

One NLP over all scenarios; every scenario has its own trajectory of the closed loop
``x = (q, v, y)`` on ``N`` intervals of the tuning horizon, and all share the gains.
:class:`~frictune.tune.transcription.layout.Layout` says where every variable and row lives.

- **Design variables** shared by all intervals, ``theta``: the gains in log space (inside
  the problem's bounds, so every gain stays positive and realisable on the drive), the
  settling time ``T`` and the torque limit ``lambda tau_max``, both in log space. ``T`` and
  ``lambda`` are fixed (equal bounds) when gains are tuned for a requested spec; freeing one
  of them gives the frontier problems "smallest settling time at this torque limit" and
  "smallest torque limit for this settling time" with the same NLP (:class:`Targets`).
- **Time grid**: two phases, ``[0, T]`` (``N1 = N/2`` intervals, the first uniform interval split
  geometrically into 8, where the torque changes fastest) and ``[T, H]`` (uniform). Node
  times are affine in ``T`` (``t = a_t + b_t T``, ``h = a_h + b_h T``, parameters of each
  interval), so the settling band applies exactly from ``T`` on whatever ``T`` is.
- **Step function**: one interval is one step of the 2-stage Radau IIA method (order 3,
  L-stable, stiffly accurate), so the stiffness of the smoothed friction (velocity pole
  ``~ -(Fs/eps)/J``) costs no substeps; its inner stage is lifted into the NLP (``K1``)
  and the end of the step is the next node. The closed-loop right-hand side is the
  scheme's own :meth:`~frictune.model.schemes.Scheme.torque` /
  :meth:`~frictune.model.schemes.Scheme.controller_rhs` and the plant's
  :meth:`~frictune.model.schemes.Plant.acceleration` with smoothed friction, evaluated on
  CasADi symbols: the equations are not re-typed here. The step, written once in SX, is
  mapped over all ``S x N`` intervals (``Function.map``).
- **The torque limit**: a drive that clips (``saturation="clip"``, the default) applies
  ``sat(tau, lambda tau_max)``, a smooth saturation of width 0.1 times the limit
  (:func:`frictune.model.schemes.saturate`), and feeds it to the observer; with
  ``"avoid"`` the design itself keeps ``|tau| <= lambda tau_max`` at every node and inner
  stage (a constraint).
- **Constraints**: Radau collocation/continuity equations; the torque bound (``avoid``);
  the sensitivity peak ``|S(j w_i)| <= Ms`` of the linearised loop of every scenario
  inertia on a frequency grid (with the hold and the delay for a drive;
  :func:`frictune.model.frequency.sensitivity_constraints`); the design rules (Indri: frozen-coefficient Routh-Hurwitz at
  ``d = 0`` and at the steepest Stribeck slope of every scenario, with a margin; Mallon:
  ``L >= margin * L_rule`` as a bound); with a sampled implementation every linearised pole
  inside ``|s| <= POLE_LIMIT / Ts`` (Jury's test on the characteristic polynomial); the
  settling band ``|q - qr| <= (band + sigma) window`` on every node from ``T`` on (the band
  a fraction of each scenario's in-position window), tighter (``final_error``) on the last
  quarter of ``[T, H]``, with one elastic slack ``sigma >= 0``
  priced by an exact penalty: the start is always feasible, a feasible request ends with
  ``sigma = 0`` and an impossible one is detected in the time of an ordinary solve with
  ``sigma > 0`` (instead of IPOPT wandering in restoration); the epigraph ``cost_s <= gamma``
  for the worst-case objective.
- **Cost** per scenario: ISE or ITAE by the trapezoidal rule on the nodes, as
  :mod:`frictune.simulation.metrics` computes it on a simulated trajectory, divided by
  ``move^2`` (ITAE: ``|move|``) so that every move size counts, plus
  ``effort * int (tau/tau_max)^2 dt``. Objective: ``w_cost * (worst or mean cost) + w_T T /
  T_ref + w_lambda lambda + rho sigma`` with the weights parameters of the one NLP.
- **Scaling**: the NLP's states are each scenario's physical states divided by their
  largest magnitude on the forward simulation at the linear design (a 1 mrad move and a
  1 rad move in one NLP differ by 1000 in position; unscaled, IPOPT's steps were set by
  the large ones and wandered on the small), and each Radau residual row by the same scale.
- **Homotopy** in the smoothing width ``eps`` (a parameter, so the NLP is built once):
  solved for each ``eps`` in turn. Every stage starts from a forward simulation of every
  scenario with the same Radau step (the continuity constraints hold at the start), never
  from zeros: the first at the starting gains, the later ones at the previous stage's
  gains, with its multipliers; the first (cold) stage converges with IPOPT's adaptive
  barrier, the intermediate warm stages stop on the central path (``MU_CENTER``) so that
  the next warm start is well centred.
- **Derivatives**: IPOPT's constraint Jacobian and Lagrangian Hessian are assembled from
  per-interval SX blocks (:mod:`frictune.tune.transcription.derivatives`), the same matrices as CasADi's MX
  AD gives, several times cheaper to evaluate and to build.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import casadi as ca
import numpy as np
import pandas as pd

from ...model.frequency import sensitivity_constraints
from ...model.sampling import char_poly3, disk_conditions, linear_matrix, own_pole
from ...model.schemes import Plant, saturate
from ...shooting.homotopy import Stage, homotopy
from ...shooting.method import TuneMethod
from .derivatives import assemble, interval_blocks
from .layout import NX, Layout

__all__ = ["RobustNLP", "NLPSolution", "Targets", "phase_grid"]

# 2-stage Radau IIA: c = (1/3, 1)
_A = ((5.0 / 12.0, -1.0 / 12.0), (3.0 / 4.0, 1.0 / 4.0))
#: smoothing of |e| in ITAE [rad] (ITAE only)
_ABS_DELTA = 1e-5
#: rows of the interval parameters P: plant inertia, target, friction factors on Fs and Fc,
#: eps, the interval's start time and length as affine functions of T, the weight of the
#: tracking cost (1/move^2, ITAE 1/|move|) and the scenario's state scales
PARAMS = ("J", "qr", "fs", "fc", "eps", "at", "bt", "ah", "bh", "wc", "sq", "sv", "sy")
_SCALES = ("sq", "sv", "sy")
_P = {k: i for i, k in enumerate(PARAMS)}
#: barrier parameter at which the intermediate eps stages stop (on the central path);
#: how it was chosen: docs/performance.md
MU_CENTER = 3e-5
#: largest Hessian regularisation the first stage's solvers may add before they give up to
#: the next (far from the optimum the exact Hessian of the stiff loop is very indefinite and
#: IPOPT's inertia correction refactorises the KKT matrix up to delta_w ~ 1e8, at ~20x the
#: cost of an iteration: docs/performance.md)
_MAX_PERTURBATION = 1e3
#: intervals of the geometric split of the first uniform interval
_N_FINE = 8
#: the final-error band applies on this last fraction of [T, H]
_FINAL_FRACTION = 0.25
#: exact-penalty weight of the band slack (per band width, in units of the start's cost)
_RHO = 100.0
#: a band slack above this fraction of the band means the band is not met
_INFEASIBLE = 1e-3
#: a band slack above this fraction of the band at an intermediate eps ends the homotopy
_HOPELESS = 0.5
#: a forward-simulated interval whose Radau residual exceeds this is solved again from substeps
_FWD_TOL = 1e-8
#: the most substeps a forward-simulated interval's guess is built from
_FWD_MAX_SUB = 48
#: width of the smooth saturation, a fraction of the limit
_SAT_WIDTH = 0.1
#: frequencies of the sensitivity constraint (geometric, up to the Nyquist frequency)
_MS_POINTS = 48
#: the NLP's sensitivity bound as a fraction of the spec's (its grid can miss the peak by a
#: little; verification sweeps finely)
_MS_MARGIN = 0.98


def phase_grid(N: int, N1: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised node positions of the two phases.

    Returns ``s`` (``N1 + 1`` values in [0, 1]: phase 1 is ``t = T s``; its first uniform
    interval split geometrically into 8 from 1/64 up) and ``r`` (``N - N1 + 1`` uniform
    values in [0, 1]: phase 2 is ``t = T + (H - T) r``).
    """
    n_fine = min(_N_FINE, N1 - 1)
    h = 1.0 / (N1 - n_fine + 1)
    fine = h * np.geomspace(1.0 / 64.0, 1.0, n_fine)
    fine = fine / fine.sum() * h
    s = np.concatenate([[0.0], np.cumsum(fine), h + h * np.arange(1, N1 - n_fine + 1)])
    s[-1] = 1.0
    return s, np.linspace(0.0, 1.0, N - N1 + 1)


@dataclass(frozen=True)
class Targets:
    """What one solve asks of the NLP (changed between solves without a rebuild).

    Parameters
    ----------
    settle : float
        ``T`` [s]: the settling band holds from here on (the start value when
        ``objective="settle"``).
    torque : float
        ``lambda``: the NLP's torque limit as a fraction of ``tau_max`` (the start value when
        ``objective="torque"``).
    band : float
        ``|q - qr| <= band x window`` on every node from ``T`` on (a fraction of each
        scenario's in-position window).
    final_error : float or None
        ``|q - qr| <= final_error x window`` on the last quarter of ``[T, H]`` (None: the band).
    sensitivity : float or None
        The NLP's bound on the sensitivity peak (None: the spec's times ``_MS_MARGIN``).
    objective : {"cost", "settle", "torque"}
        Minimise the tracking cost (tuning), or ``T``, or ``lambda`` (the frontier); the
        cost stays in the last two with a small weight, so their gains are unique.
    elastic : bool
        Price band violations by the exact penalty (``sigma >= 0``) instead of forbidding
        them (``sigma = 0``; then the start should meet the band).
    """

    settle: float
    torque: float = 1.0
    band: float = 0.0
    final_error: float | None = None
    objective: str = "cost"
    elastic: bool = True
    sensitivity: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class NLPSolution:
    """What the NLP found and predicts.

    Attributes
    ----------
    gains : dict
        Optimal gains.
    start_gains : dict
        The starting gains.
    success : bool
        IPOPT's success flag at the final eps.
    status : str
        IPOPT's return status at the final eps.
    stages : list of dict
        Per homotopy stage: ``eps``, ``iterations``, ``status``, ``seconds``, ``objective``.
    t : ndarray (N+1,)
        Node times [s] (at the solution's ``T``).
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
    settle : float
        ``T`` at the solution [s].
    torque : float
        ``lambda`` at the solution (the torque limit is ``lambda tau_max``).
    slack : float
        Band slack ``sigma`` at the solution [fraction of the window]: 0 when the NLP met
        every band.
    targets : Targets
        What was asked.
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
    settle: float = math.nan
    torque: float = 1.0
    slack: float = 0.0
    targets: Targets | None = None
    scenarios: pd.DataFrame | None = field(default=None, repr=False)
    info: dict = field(default_factory=dict)

    @property
    def worst_cost(self) -> float:
        return float(np.max(self.cost))

    @property
    def met_band(self) -> bool:
        """Whether the NLP met every settling band (its slack below ``_INFEASIBLE`` of the band)."""
        return self.slack <= _INFEASIBLE * max(self.targets.band if self.targets else 1.0, 1e-12)

    def to_dict(self) -> dict:
        return {
            "gains": self.gains, "start_gains": self.start_gains, "success": self.success,
            "status": self.status, "stages": self.stages, "iterations": self.iterations,
            "predicted_cost": self.cost.tolist(), "predicted_tracking": self.tracking.tolist(),
            "settle": self.settle, "torque": self.torque, "slack": self.slack,
            "targets": None if self.targets is None else self.targets.to_dict(),
            "seconds": self.seconds, "build_seconds": self.build_seconds,
        }

    def __repr__(self) -> str:
        g = ", ".join(f"{k}={v:.4g}" for k, v in self.gains.items())
        return (f"NLPSolution({self.status}, {self.iterations} it, {self.seconds:.2f} s; {g}; "
                f"worst cost {self.worst_cost:.4g}, T={self.settle:.3g} s, lambda={self.torque:.3g}, "
                f"slack {self.slack:.2g} windows)")


class RobustNLP:
    """The multiple-shooting NLP of a tuning problem (built once, solved per eps and target).

    Parameters
    ----------
    problem : TuneProblem
        The task.
    method : TuneMethod, optional
        How it is transcribed (shooting intervals, the eps homotopy); default
        :class:`~frictune.shooting.method.TuneMethod`.
    scenarios : DataFrame, optional
        The scenarios (columns ``J``, ``scale``, ``qr`` and optionally ``fc_scale``, the
        factor on Fc when it differs from the one on Fs, ``move`` and ``window``, else the
        problem's window of ``|qr|``); default: the problem's.
    hessian : {"exact", "limited-memory"}
        IPOPT's Hessian approximation.
    max_iter : int
        IPOPT iteration limit per homotopy stage.
    max_seconds : float
        Wall-time limit of one homotopy stage (its IPOPT call; no fallback call follows one
        that reached it): a stage that wanders ends as not converged instead of running on
        for many minutes.
    derivatives : {"blocks", "casadi"}
        How IPOPT's Jacobian and Hessian are formed: assembled from per-interval blocks
        (default; exact Hessian only) or CasADi's MX AD of the whole NLP (the reference
        the blocks are tested against).
    """

    def __init__(self, problem, method: TuneMethod | None = None, scenarios: pd.DataFrame | None = None,
                 hessian: str = "exact", max_iter: int = 300, max_seconds: float = 60.0, derivatives: str = "blocks"):
        t0 = time.perf_counter()
        self.problem = pr = problem.resolve()
        self.method = method or TuneMethod()
        self.max_seconds = max_seconds
        self.derivatives = derivatives
        self.hessian = hessian
        self.max_iter = max_iter
        self.names = pr.make_scheme(pr.linear_design()).gain_names
        self.scen = pr.with_windows(pr.scenarios() if scenarios is None else scenarios).reset_index(drop=True)
        self.S = len(self.scen)
        self.N = self.method.intervals
        # half the intervals before the settling time, where a fast design's motion is
        # (the saturated approach and the braking want the resolution)
        self.N1 = int(np.clip(self.N // 2, 10, self.N - 10))
        self.lay = Layout(len(self.names), self.S, self.N)
        self._s, self._r = phase_grid(self.N, self.N1)
        self._scales = np.ones((NX, self.S))
        self._build_step()
        self._scales = self._state_scales()
        self._build_nlp()
        self.build_seconds = time.perf_counter() - t0

    def _state_scales(self) -> np.ndarray:
        """``(NX, S)``: each scenario's largest ``|q|, |v|, |y|`` on the forward simulation at
        the linear design (at the first eps), floored at the move, the move over the
        settling time and 1e-6 of the largest controller signal."""
        tg = self.default_targets()
        th = np.log([self.problem.linear_design()[k] for k in self.names] + [tg.settle, tg.torque])
        _, X = self.forward(th, self.method.widths[0])
        big = np.abs(X).reshape(NX, self.S, self.N).max(axis=2)
        move = self.scen.move.to_numpy(float)
        floor = np.vstack([move, move / self.problem.spec.settle, np.full(self.S, 1e-6 * max(big[2].max(), 1e-300))])
        out = np.maximum(big, floor)
        return np.where(np.isfinite(out) & (out > 0), out, 1.0)

    # ------------------------------------------------------------------ grid
    def node_times(self, T: float) -> np.ndarray:
        """Node times [s] for the settling time ``T``."""
        H = self.problem.horizon
        return np.concatenate([T * self._s, T + (H - T) * self._r[1:]])

    def _interval_affine(self) -> np.ndarray:
        """``(4, N)``: ``a_t, b_t, a_h, b_h`` of every interval of one scenario."""
        H, N1 = self.problem.horizon, self.N1
        s, r = self._s, self._r
        at = np.concatenate([np.zeros(N1), H * r[:-1]])
        bt = np.concatenate([s[:-1], 1.0 - r[:-1]])
        ah = np.concatenate([np.zeros(N1), H * np.diff(r)])
        bh = np.concatenate([np.diff(s), -np.diff(r)])
        return np.vstack([at, bt, ah, bh])

    # ------------------------------------------------------------------ step
    def _closed_loop(self, theta, p):
        """Symbolic scheme and plant of one interval's scenario."""
        pr = self.problem
        gains = {k: ca.exp(theta[i]) for i, k in enumerate(self.names)}
        sch = pr.make_scheme(gains)
        fr = pr.friction.scaled(Fs=p[_P["fs"]], Fc=p[_P["fc"]])
        return sch, Plant(p[_P["J"]], fr)

    @staticmethod
    def _to_c(sch, y):
        k, i = sch.state_signal()
        return y[2] - k * y[i]

    def _rhs(self, sch, plant, y, qr, eps, limit):
        """The closed loop's right-hand side and the torque: the one the plant receives
        (``sat(command, limit)``, the observer fed it) when the drive clips, else the
        command (bounded by constraints)."""
        q, v = y[0], y[1]
        c = (self._to_c(sch, y),)
        tau = sch.torque(q, v, c, qr, eps=eps)
        excess = 0.0
        if self.problem.saturation == "clip":
            applied = saturate(tau, limit, _SAT_WIDTH * limit)
            tau, excess = applied, applied - tau
        acc = plant.acceleration(v, tau, eps=eps)
        dc = sch.controller_rhs(q, v, c, qr, eps=eps, excess=excess)
        k, i = sch.state_signal()
        return ca.vertcat(v, acc, dc[0] + k * (v if i == 0 else acc)), tau

    def _integrand(self, x, tau, t, qr, wc):
        e = x[0] - qr
        track = e**2 if self.problem.cost == "ise" else t * ca.sqrt(e**2 + _ABS_DELTA**2)
        return wc * track, (tau / self.problem.tau_max) ** 2

    def _build_step(self) -> None:
        lay = self.lay
        xk, K1, xn = ca.SX.sym("xk", NX), ca.SX.sym("K1", NX), ca.SX.sym("xn", NX)  # scaled
        th = ca.SX.sym("theta", lay.nth)
        p = ca.SX.sym("p", len(PARAMS))
        sc = ca.vertcat(*[p[_P[k]] for k in _SCALES])
        Xk, X1, Xn = xk * sc, K1 * sc, xn * sc  # the physical states
        sch, plant = self._closed_loop(th, p)
        T = ca.exp(th[lay.i_T])
        qr, eps, wc = p[_P["qr"]], p[_P["eps"]], p[_P["wc"]]
        limit = self.problem.tau_max * ca.exp(th[lay.i_lam])  # the clip (saturation="clip")
        tk = p[_P["at"]] + p[_P["bt"]] * T
        h = p[_P["ah"]] + p[_P["bh"]] * T
        f0, tau0 = self._rhs(sch, plant, Xk, qr, eps, limit)
        f1, tau1 = self._rhs(sch, plant, X1, qr, eps, limit)
        f2, tau2 = self._rhs(sch, plant, Xn, qr, eps, limit)
        res = ca.vertcat(
            (X1 - Xk - h * (_A[0][0] * f1 + _A[0][1] * f2)) / sc,
            (Xn - Xk - h * (_A[1][0] * f1 + _A[1][1] * f2)) / sc,
        )
        a0, w0 = self._integrand(Xk, tau0, tk, qr, wc)
        a2, w2 = self._integrand(Xn, tau2, tk + h, qr, wc)
        dtrack = 0.5 * h * (a0 + a2)
        deff = 0.5 * h * (w0 + w2)
        self.step = ca.Function("radau_step", [xk, K1, xn, th, p], [res, tau0, tau1, tau2, dtrack, deff],
                                ["xk", "K1", "xn", "theta", "p"], ["res", "tau_k", "tau_1", "tau_n", "dtrack", "deff"])
        # the same step as an implicit function, for the forward simulation
        z = ca.vertcat(K1, xn)
        resf = ca.Function("res", [z, xk, th, p], [res])
        rf = ca.rootfinder("radau_solve", "newton", resf, {"abstol": 1e-12, "max_iter": 60, "error_on_fail": False})
        sol = rf(ca.vertcat(xk, xk), xk, th, p)
        self._fwd = ca.Function("fwd", [xk, th, p], [sol[NX:], sol[:NX]]).mapaccum(self.N)
        # one interval from a given guess, and the residual, for the intervals where Newton
        # from (xk, xk) does not converge (a fast swing through the saturation's corner)
        self._solve1 = rf
        self._res_one = ca.Function("res1", [z, xk, th, p], [ca.norm_inf(res)])
        self._res1 = self._res_one.map(self.N)
        # initial state: at rest at q0 = 0, the controller's own initial state, lifted
        k, i = sch.state_signal()
        c0 = sch.initial_state(0.0, 0.0, qr)[0]
        self._x0 = ca.Function("x0", [th, p], [ca.vertcat(0.0, 0.0, c0 + k * 0.0) / sc])

    # ------------------------------------------------------------------ NLP
    def _params(self) -> np.ndarray:
        """Interval parameters, shape (len(PARAMS), S*N): scenario-major, interval-minor."""
        aff = self._interval_affine()
        N = self.N
        cols = []
        power = 2.0 if self.problem.cost == "ise" else 1.0
        for s, row in enumerate(self.scen.itertuples()):
            fix = np.array([[row.J], [row.qr], [row.scale], [row.fc_scale], [1.0]]) * np.ones((1, N))
            wc = np.full((1, N), 1.0 / float(row.move) ** power)
            cols.append(np.vstack([fix, aff, wc, self._scales[:, s:s + 1] * np.ones((1, N))]))
        return np.hstack(cols)

    def _band_nodes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Nodes under the settling band: interval index ``j`` (node = its end), the target,
        the scenario's window, and whether the node is in the final-error part."""
        N, N1 = self.N, self.N1
        N2 = N - N1
        k = np.arange(N1 - 1, N)  # node at the end of interval N1-1 is t = T
        final = k >= N1 - 1 + math.ceil((1.0 - _FINAL_FRACTION) * N2)
        js, qrs, wins, fin = [], [], [], []
        for s in range(self.S):
            js.append(s * N + k)
            qrs.append(np.full(k.size, float(self.scen.qr.iloc[s])))
            wins.append(np.full(k.size, float(self.scen.window.iloc[s])))
            fin.append(final)
        return np.concatenate(js), np.concatenate(qrs), np.concatenate(wins), np.concatenate(fin)

    def _build_nlp(self) -> None:
        pr, S, N, lay = self.problem, self.S, self.N, self.lay
        M = lay.M
        theta = ca.MX.sym("theta", lay.nth)
        gamma = ca.MX.sym("gamma")
        sigma = ca.MX.sym("sigma")
        K = ca.MX.sym("K", NX, M)
        X = ca.MX.sym("X", NX, M)
        C = ca.MX.sym("C", 1, M)  # running cost at the end of each interval (lifted)
        eps = ca.MX.sym("eps")
        cref = ca.MX.sym("cref")  # cost scale (cost at the starting point)
        wts = ca.MX.sym("weights", 4)  # w_cost, w_T, w_lambda, rho
        ms = ca.MX.sym("ms")  # the sensitivity bound
        P0 = ca.DM(self._params())
        ie = _P["eps"]
        P = ca.vertcat(P0[:ie, :], ca.repmat(eps, 1, M), P0[ie + 1:, :])
        x0s = [self._x0(theta, P0[:, s * N]) for s in range(S)]
        Xk = ca.horzcat(*[ca.horzcat(x0s[s], X[:, s * N: s * N + N - 1]) for s in range(S)])
        res, tau_k, tau_1, tau_n, dtrack, deff = self.step.map(M)(Xk, K, X, theta, P)
        track = ca.sum1(ca.reshape(dtrack, N, S)).T
        # running cost as a lifted chain: keeps every constraint row local (sparse Jacobian)
        Ck = ca.horzcat(*[ca.horzcat(0, C[:, s * N: s * N + N - 1]) for s in range(S)])
        last = [s * N + N - 1 for s in range(S)]
        cost = C[:, last].T
        tmi = 1.0 / pr.tau_max
        scale = tmi * ca.exp(-theta[lay.i_lam])
        g = [ca.vec(res), (C - Ck - dtrack - pr.effort * deff).T, ca.vec(tau_k) * scale, ca.vec(tau_1) * scale,
             ca.vec(tau_n[last]) * scale]
        lim = 1.0 if pr.saturation == "avoid" else np.inf  # a drive that clips needs no torque bound
        lbg = [np.zeros(2 * NX * M), np.zeros(M), np.full(2 * M, -lim), np.full(S, -lim)]
        ubg = [np.zeros(2 * NX * M), np.zeros(M), np.full(2 * M, lim), np.full(S, lim)]
        n_local = lay.n_local
        rest = []
        # the design rules, pole bounds and the sensitivity peak (gains only)
        rules, self.rule_names = self._design_rules(theta, ms)
        if rules:
            rest.append(ca.vertcat(*rules))
            lbg.append(np.zeros(len(rules)))
            ubg.append(np.full(len(rules), np.inf))
        # the settling band with its elastic slack, in units of each scenario's window
        j, qr_b, win_b, self._band_final = self._band_nodes()
        sq_b = self._scales[0][j // N]  # the band nodes' position scales
        e = (X[0, j.tolist()].T * ca.DM(sq_b) - ca.DM(qr_b)) / ca.DM(win_b)
        self._row_band = sum(len(a) for a in lbg)
        rest += [e - sigma, e + sigma]
        nb = len(j)
        lbg += [np.full(nb, -np.inf), np.zeros(nb)]  # filled per solve
        ubg += [np.zeros(nb), np.full(nb, np.inf)]
        self._nb = nb
        if pr.objective == "worst":
            rest.append(cost / cref - gamma)
            lbg.append(np.full(S, -np.inf))
            ubg.append(np.zeros(S))
            obj_cost = gamma
        else:
            obj_cost = ca.sum1(cost) / (S * cref)
        obj = (wts[0] * obj_cost + wts[1] * ca.exp(theta[lay.i_T]) / pr.spec.settle
               + wts[2] * ca.exp(theta[lay.i_lam]) + wts[3] * sigma)
        w = ca.vertcat(theta, gamma, sigma, ca.vec(K), ca.vec(X), ca.vec(C))
        assert w.shape[0] == lay.nw
        self.nw = lay.nw
        self._lbg = np.concatenate(lbg)
        self._ubg = np.concatenate(ubg)
        gall = ca.vertcat(*g, *rest)
        nlp = {"x": w, "f": obj, "g": gall, "p": ca.vertcat(eps, cref, wts, ms)}
        opts = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": self.max_iter, "ipopt.max_wall_time": float(self.max_seconds), "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_iter": 5,
            "ipopt.mu_strategy": "adaptive",
            "ipopt.hessian_approximation": self.hessian,
            # QAMD ordering: the KKT solve is most of an iteration (docs/performance.md)
            "ipopt.mumps_pivot_order": 6,
        }
        if self.derivatives == "blocks" and self.hessian == "exact" and not ca.depends_on(x0s[0], theta):
            opts.update(self._block_derivatives(w, nlp, ca.vertcat(*rest), Xk, K, X, C, Ck, theta, P, tmi))
        self.solver = ca.nlpsol("robust_tuning", "ipopt", nlp, opts)
        # The eps homotopy with IPOPT: every warm stage but the last stops centred on the
        # central path (mu_target = MU_CENTER) and the last starts from that mu; each has a fallback
        # when it does not converge: the plain solver from the same point (cold) or an
        # adaptive barrier from mu = 1e-3 (warm), and the final stage the cold adaptive
        # barrier last. All instances reuse the first one's derivative functions. (Why:
        # docs/performance.md.)
        shared = {k: self.solver.get_function(f"nlp_{k.replace('lag', 'l')}") for k in ("grad_f", "jac_g", "hess_lag")}
        warm = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": MU_CENTER, "ipopt.mu_strategy": "monotone",
                "ipopt.warm_start_bound_push": 1e-8, "ipopt.warm_start_mult_bound_push": 1e-8,
                "ipopt.warm_start_slack_bound_push": 1e-8, "ipopt.max_iter": min(self.max_iter, 80)}
        # the fallback of a warm stage has the warm call's iteration budget: it starts near its
        # answer too (5-18 iterations where it converged), and 300 iterations there were a
        # 47 s wander (docs/performance.md, fifth session)
        loose = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3, "ipopt.warm_start_bound_push": 1e-5,
                 "ipopt.warm_start_mult_bound_push": 1e-5, "ipopt.warm_start_slack_bound_push": 1e-5,
                 "ipopt.max_iter": min(self.max_iter, 80)}

        def make(name, extra):  # every instance but the plain one caps the Hessian regularisation
            return ca.nlpsol(f"robust_tuning_{name}", "ipopt", nlp,
                             dict(opts, **shared, **{"ipopt.max_hessian_perturbation": _MAX_PERTURBATION}, **extra))

        fallback = make("warm_fallback", loose)
        adaptive = make("adaptive", {"ipopt.max_iter": min(self.max_iter, 150)})
        self._solvers = {
            # the first stage cold with the adaptive barrier, converged, and a monotone barrier
            # aimed at MU_CENTER as its fallback: each fails where the other does not (the
            # monotone one blew up on a friction-spread task: dual infeasibility 1e10, MUMPS
            # reallocating its memory every iteration, 290 s; the adaptive one wandered from
            # a start 12x too slow in the observer gain; docs/performance.md)
            ("cold", False): [make("centred", {"ipopt.mu_target": MU_CENTER, "ipopt.mu_strategy": "monotone",
                                               "ipopt.max_iter": min(self.max_iter, 150)}),
                              adaptive, self.solver],
            ("cold", True): [self.solver],
            ("warm", False): [make("warm_centred", dict(warm, **{"ipopt.mu_target": MU_CENTER})), fallback],
            # the final stage's last resort, the cold adaptive barrier from the same point: where
            # both warm calls failed on Mallon's resonance re-solve it converged in 11
            # iterations (docs/performance.md, fifth session)
            ("warm", True): [make("warm", warm), fallback, adaptive],
        }
        self._outputs = ca.Function("outputs", [w, eps], [cost, track, tau_k, tau_n[last], X])
        # running cost and band violation of a trajectory (to initialise the chain and sigma)
        inc = ca.reshape(dtrack + pr.effort * deff, N, S)
        run = ca.vertcat(*[ca.cumsum(inc[:, s]) for s in range(S)])
        self._running = ca.Function("running", [w, eps], [run])
        self._band_e = ca.Function("band_e", [w], [e])
        lbw = np.full(self.nw, -np.inf)
        ubw = np.full(self.nw, np.inf)
        rules = pr.rule_bounds()
        for i, k in enumerate(self.names):
            lo, hi = pr.bounds[k]
            if k in rules:  # a design rule as a bound (Mallon's observer rule)
                lo = max(lo, pr.rule_margin * rules[k][0])
            lbw[i], ubw[i] = np.log(lo), np.log(hi)
        lbw[lay.i_sigma] = 0.0
        self._lbw, self._ubw = lbw, ubw

    def _block_derivatives(self, w, nlp, rest, Xk, K, X, C, Ck, theta, P, tmi):
        """``jac_g`` and ``hess_lag`` for IPOPT from per-interval blocks (:mod:`.blocks`);
        the same matrices as CasADi's, cheaper to evaluate."""
        lay = self.lay
        jac, hess = interval_blocks(self.step, lay, self.problem.effort)
        Z = ca.vertcat(Xk, K, X, ca.repmat(theta, 1, lay.M), Ck, C)
        g, p = nlp["g"], nlp["p"]
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
        n_local = lay.n_local
        J1, H1 = assemble(jac, hess, Z, P, tmi, lam_g[:n_local], lay)
        Jg = ca.vertcat(J1, ca.jacobian(rest, w))
        H = H1 + ca.triu(ca.hessian(lam_f * nlp["f"] + ca.dot(lam_g[n_local:], rest), w)[0])
        return {"jac_g": ca.Function("nlp_jac_g", [w, p], [g, Jg], ["x", "p"], ["g", "jac_g_x"]),
                "hess_lag": ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [H],
                                        ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])}

    def _design_rules(self, theta, ms):
        """Constraints ``>= 0`` on the gains alone: the design rules, the sampled pole bound
        and the sensitivity peak, as one call of an SX function of ``(theta, ms)`` (built
        as MX, the hundreds of complex-arithmetic scalars of the sensitivity peak made an
        IPOPT iteration ten times dearer: docs/performance.md)."""
        th, m = ca.SX.sym("theta", theta.shape[0]), ca.SX.sym("ms")
        out, names = self._frozen_rules(th)
        if self.problem.sampling is not None:
            o, n = self._pole_bounds(th)
            out += o
            names += n
        o, n = self._sensitivity_bounds(th, m)
        out += o
        if not out:
            return [], []
        f = ca.Function("gain_rules", [th, m], [ca.vertcat(*out)])
        return ca.vertsplit(f(theta, ms)), names + n

    def sensitivity_grid(self) -> np.ndarray:
        """The frequencies [rad/s] of the sensitivity constraint: geometric from 1 rad/s to
        0.98 of the Nyquist frequency (a drive) or to the drive rate (continuous), and
        densely around an axis resonance."""
        pr = self.problem
        top = 0.98 * math.pi / pr.sampling.Ts if pr.sampling is not None else 2 * math.pi * pr.drive_rate
        w = np.geomspace(1.0, top, _MS_POINTS)
        if pr.resonance is not None:  # its peak is a few per cent wide: 2 % steps from w_a / 1.4 to 1.4 w_r
            lo = min(pr.resonance.antiresonance(float(j)) for j in pr.inertias) / 1.4
            hi = 1.4 * pr.resonance.frequency
            w = np.union1d(w, np.geomspace(lo, hi, int(math.ceil(math.log(hi / lo) / math.log(1.02))) + 1))
            w = w[w <= top]
        return w

    def _sensitivity_bounds(self, theta, ms):
        """``|S(j w)| <= ms`` of the linearised loop at every scenario inertia on
        :meth:`sensitivity_grid` (:func:`frictune.model.frequency.sensitivity_constraints`)."""
        pr = self.problem
        if pr.spec.max_sensitivity is None:
            return [], []
        sch = pr.make_scheme({k: ca.exp(theta[i]) for i, k in enumerate(self.names)})
        B = 0.5 * (float(pr.friction.positive.B) + float(pr.friction.negative.B))
        out, names = [], []
        w = self.sensitivity_grid()
        for J in dict.fromkeys(float(j) for j in self.scen.J):
            out += sensitivity_constraints(sch, J, B, pr.sampling, ms, w, pr.resonance)
            names += [f"|S(j {wi:.4g})| <= Ms (J={J:.4g})" for wi in w]
        return out, names

    def _levels(self):
        """Distinct (J, Fs factor, Fc factor) of the scenarios."""
        return list(dict.fromkeys((float(r.J), float(r.scale), float(r.fc_scale)) for r in self.scen.itertuples()))

    def _frozen_rules(self, theta):
        """Schemes with a frozen-coefficient polynomial (Indri): Routh-Hurwitz (a2 > 0,
        a2 a1 >= margin a0) per scenario inertia and friction level, at d = 0 and on the
        steepest Stribeck slope."""
        pr = self.problem
        sch = pr.make_scheme({k: ca.exp(theta[i]) for i, k in enumerate(self.names)})
        if not hasattr(sch, "frozen_polynomial"):
            return [], []
        out, names = [], []
        for J, fs, fc in self._levels():
            ds = [0.0]
            if pr.stribeck_rule:
                f = pr.friction.scaled(Fs=fs, Fc=fc)
                slope = max(float(f.positive.B) - f.positive.max_slope(), float(f.negative.B) - f.negative.max_slope())
                ds.append(min(slope, 0.0) / J)
            a2_nominal = sch.frozen_polynomial(J, 0.0)[1]
            for d in dict.fromkeys(ds):
                _, a2, a1, a0 = sch.frozen_polynomial(J, d)
                out.append(a2 / a2_nominal - 0.05)
                out.append(a2 * a1 / a0 - pr.rule_margin)
                names += [f"a2>0 (J={J:.4g}, d={d:.3g})", f"a2 a1 >= {pr.rule_margin:g} a0 (J={J:.4g}, d={d:.3g})"]
        return out, names

    def _pole_bounds(self, theta):
        """Sampled controller: every pole of the linearised loop of every scenario inertia, and
        the controller state's own pole, inside ``|s| <= pole_radius`` (Jury's test on the
        characteristic polynomial, smooth in the gains; :mod:`frictune.model.sampling`)."""
        pr = self.problem
        R = pr.pole_radius
        sch = pr.make_scheme({k: ca.exp(theta[i]) for i, k in enumerate(self.names)})
        out, names = [], []
        for J in dict.fromkeys(float(j) for j in self.scen.J):
            coeffs = char_poly3(linear_matrix(sch, Plant(J, pr.friction)))
            for i, c in enumerate(disk_conditions(coeffs, R)):
                out.append(c)
                names.append(f"closed-loop poles |s| <= {R:.4g} 1/s (J={J:.4g}, Jury {i + 1})")
        a = own_pole(sch)
        if isinstance(a, (ca.MX, ca.SX)) and ca.depends_on(a, theta):  # Indri's observer state is a pure integrator
            out.append(1.0 + a / R)
            names.append(f"observer's own pole |a| <= {R:.4g} 1/s")
        return out, names

    # ------------------------------------------------------------------ solve
    def default_targets(self) -> Targets:
        """The problem's own request: band from the spec's settling time, torque at tau_max."""
        pr = self.problem
        return Targets(settle=pr.spec.settle, torque=1.0, band=pr.settle_constraint)

    def sensitivity_bound(self, tg: Targets) -> float:
        """The NLP's bound on the sensitivity peak for ``tg`` (0 without one: no such rows)."""
        ms = self.problem.spec.max_sensitivity
        if ms is None:
            return 0.0
        return float(tg.sensitivity) if tg.sensitivity is not None else _MS_MARGIN * float(ms)

    def forward(self, theta: np.ndarray, eps: float):
        """Forward simulation of every scenario with the Radau step at ``theta`` (gains, T,
        lambda in log space).

        Returns
        -------
        K, X : ndarray (3, S*N)
            Inner stages and nodes, scenario-major, in the NLP's scaled coordinates (each
            scenario's states divided by its scales).
        """
        P = self._params()
        P[_P["eps"], :] = eps
        Ks, Xs = [], []
        for s in range(self.S):
            blk = P[:, s * self.N:(s + 1) * self.N]
            x0 = self._x0(theta, blk[:, 0])
            Xn, K1 = (np.asarray(a) for a in self._fwd(x0, theta, blk))
            Xk = np.hstack([np.asarray(x0), Xn[:, :-1]])
            err = np.asarray(self._res1(np.vstack([K1, Xn]), Xk, theta, blk)).ravel()
            bad = np.flatnonzero(~(err <= _FWD_TOL))
            if bad.size:
                K1, Xn = self._forward_from(int(bad[0]), K1, Xn, np.asarray(x0).ravel(), theta, blk)
            Ks.append(K1)
            Xs.append(Xn)
        return np.hstack(Ks), np.hstack(Xs)

    def _forward_from(self, k0: int, K1: np.ndarray, Xn: np.ndarray, x0: np.ndarray, theta, blk):
        """Re-simulate one scenario from interval ``k0`` on, each interval whose Newton
        iteration from ``(xk, xk)`` fails started instead from ``m`` substeps of the same
        Radau step (``m = 3, 6, 12, ...``: the one at a third of the interval is ``K1``'s
        guess); the last resort keeps Newton's best point."""
        K1, Xn = K1.copy(), Xn.copy()
        x = x0 if k0 == 0 else Xn[:, k0 - 1]
        for k in range(k0, self.N):
            p = blk[:, k]
            z = np.asarray(self._solve1(np.r_[x, x], x, theta, p)).ravel()
            m = 3
            while not self._converged(z, x, theta, p) and m <= _FWD_MAX_SUB:
                guess = self._substeps(x, theta, p, m)
                z = np.asarray(self._solve1(guess, x, theta, p)).ravel()
                m *= 2
            K1[:, k], Xn[:, k] = z[:NX], z[NX:]
            x = z[NX:]
        return K1, Xn

    def _converged(self, z, x, theta, p) -> bool:
        return bool(float(self._res_one(z, x, theta, p)) <= _FWD_TOL)

    def _substeps(self, x: np.ndarray, theta, p: np.ndarray, m: int) -> np.ndarray:
        """A guess ``(K1, x_{k+1})`` from ``m`` Radau substeps of ``h / m`` (m a multiple of 3)."""
        q = p.copy()
        q[_P["ah"]] /= m
        q[_P["bh"]] /= m
        y, at_third = x, x
        for j in range(m):
            y = np.asarray(self._solve1(np.r_[y, y], y, theta, q)).ravel()[NX:]
            if j + 1 == m // 3:
                at_third = y
        return np.r_[at_third, y]

    def _theta(self, gains: dict, targets: Targets) -> np.ndarray:
        th = np.log([gains[k] for k in self.names] + [targets.settle, targets.torque])
        lo, hi = self._lbw[: len(self.names)], self._ubw[: len(self.names)]
        th[: len(self.names)] = np.clip(th[: len(self.names)], lo, hi)
        return th

    def solve(self, start: dict | None = None, targets: Targets | None = None,
              progress: Callable[[str], None] | None = None) -> NLPSolution:
        """Run the eps homotopy from ``start`` (default: the linear design).

        Parameters
        ----------
        start : dict, optional
            Starting gains.
        targets : Targets, optional
            What to ask (default :meth:`default_targets`).
        progress : callable, optional
            Called with a one-line message at each stage.
        """
        t0 = time.perf_counter()
        pr = self.problem
        say = progress or (lambda msg: None)
        tg = targets or self.default_targets()
        start = dict(start or pr.linear_design())
        th0 = self._theta(start, tg)
        start = {k: float(np.exp(v)) for k, v in zip(self.names, th0)}
        say(f"forward simulation of {self.S} scenarios at the starting gains "
            + ", ".join(f"{k}={v:.4g}" for k, v in start.items()))
        w = np.zeros(self.nw)
        w[: self.lay.nth] = th0
        w0, cost0 = self._simulated_point(w, self.method.widths[0], tg)
        if not np.all(np.isfinite(w0)):
            raise RuntimeError("the forward simulation at the starting gains diverged")
        cref = float(np.max(cost0)) if pr.objective == "worst" else float(np.mean(cost0))
        w0[self.lay.i_gamma] = float(np.max(cost0)) / cref
        self._state = {"w": w0, "w_eps": self.method.widths[0], "lam_x": None, "lam_g": None, "cref": cref, "start": start,
                       "stages": [], "iterations": 0, "elapsed": time.perf_counter() - t0, "targets": tg}
        self._homotopy(tg, "", say)
        return self._solution()

    def _homotopy(self, tg: Targets, what: str, say) -> None:
        """The eps stages (:func:`frictune.shooting.homotopy.homotopy`); stopped early when an
        intermediate stage misses the band by more than half of it (``_HOPELESS``): a smaller
        eps sticks more, so a band missed that widely is not met at the final eps either, and
        that request is known in one stage's time. (A small miss at an intermediate eps is not
        conclusive: the smoothing changes the compensation too, and the final stage can meet a
        band an earlier one missed.)"""
        widths = self.method.widths

        def stage(eps: float, i: int) -> dict:
            self._stage(eps, tg, f"{what}eps={eps:g} ({i + 1}/{len(widths)})", say)
            return self._state["stages"][-1]

        def stop(at: Stage) -> str | None:
            if not tg.elastic or at.last or at.result["slack"] <= _HOPELESS * max(tg.band, 1e-12):
                return None
            say(f"{what}the band is not met at eps={at.width:g} (slack {at.result['slack']:.3g} windows): "
                "stopping the homotopy")
            return f"band not met at eps={at.width:g} ({at.result['status']})"

        _, why = homotopy(widths, stage, stop)
        if why:
            self._state["status"] = why
            self._state["success"] = bool(self._state["success"])

    def resolve(self, targets: Targets, progress: Callable[[str], None] | None = None) -> NLPSolution:
        """Re-solve for other targets from the last solution: the eps homotopy again from its
        primal point (a dual warm start at the final eps after such a change takes several
        times more iterations: docs/performance.md)."""
        if not getattr(self, "_state", None):
            raise RuntimeError("solve() first")
        say = progress or (lambda msg: None)
        st = self._state
        # fixed design variables are set by their bounds (the start is clipped into them)
        st.update(lam_x=None, lam_g=None, targets=targets, w_eps=None)
        self._homotopy(targets, f"{targets.objective} (T={targets.settle:.3g} s, lambda={targets.torque:.3g}), ", say)
        return self._solution()

    def _bounds(self, tg: Targets) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list]:
        lay = self.lay
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        H = self.problem.horizon
        if tg.objective == "settle":
            lbw[lay.i_T], ubw[lay.i_T] = math.log(0.02 * H), math.log(0.9 * H)
        else:
            lbw[lay.i_T] = ubw[lay.i_T] = math.log(tg.settle)
        if tg.objective == "torque":
            lbw[lay.i_lam], ubw[lay.i_lam] = math.log(0.05), math.log(20.0)
        else:
            lbw[lay.i_lam] = ubw[lay.i_lam] = math.log(tg.torque)
        if not tg.elastic:
            ubw[lay.i_sigma] = 0.0
        b = np.full(self._nb, tg.band)
        if tg.final_error is not None:
            b[self._band_final] = np.minimum(b[self._band_final], tg.final_error)
        lbg, ubg = self._lbg.copy(), self._ubg.copy()
        r0, nb = self._row_band, self._nb
        ubg[r0:r0 + nb] = b
        lbg[r0 + nb:r0 + 2 * nb] = -b
        small = 1e-3
        wts = {"cost": [1.0, 0.0, 0.0], "settle": [small, 1.0, 0.0], "torque": [small, 0.0, 1.0]}[tg.objective]
        rho = _RHO / max(tg.band, 1e-12)  # per band width
        return lbw, ubw, lbg, ubg, wts + [rho]

    def _stage(self, eps: float, tg: Targets, what: str, say) -> None:
        st_ = self._state
        ts = time.perf_counter()
        cref = st_["cref"]
        lbw, ubw, lbg, ubg, wts = self._bounds(tg)
        x0 = np.clip(st_["w"], lbw, ubw)
        args = dict(x0=x0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg, p=[eps, cref, *wts, self.sensitivity_bound(tg)])
        warm = st_["lam_x"] is not None
        if warm:
            args.update(lam_x0=st_["lam_x"], lam_g0=st_["lam_g"])
        if st_["w_eps"] != eps:
            args["x0"] = self._resimulate(x0, eps, tg)
        n_it = 0
        final = eps == self.method.final
        for solver in self._solvers[("warm" if warm else "cold", final)]:
            sol = solver(**args)
            st = solver.stats()
            status, success = st["return_status"], bool(st["success"])
            n_it += int(st.get("iter_count", 0))
            if success or status == "Maximum_WallTime_Exceeded":
                # a call that used the wall time is not followed by a fallback: the limit is
                # the stage's, not each call's (docs/performance.md)
                break
        w0 = np.asarray(sol["x"]).ravel()
        gains = {k: float(np.exp(w0[j])) for j, k in enumerate(self.names)}
        obj = float(sol["f"])
        secs = time.perf_counter() - ts
        st_.update(w=w0, w_eps=eps, lam_x=sol["lam_x"], lam_g=sol["lam_g"], status=status, success=success, eps=eps,
                   gains=gains, iterations=st_["iterations"] + n_it, elapsed=st_["elapsed"] + secs)
        T, lam, sig = (float(np.exp(w0[self.lay.i_T])), float(np.exp(w0[self.lay.i_lam])),
                       float(w0[self.lay.i_sigma]))
        st_["stages"].append({"eps": eps, "objective": tg.objective, "settle": T, "torque": lam, "slack": sig,
                              "iterations": n_it, "status": status, "seconds": secs, "value": obj, "gains": gains})
        say(f"{what}: {status}, {n_it} iterations, {secs:.2f} s, "
            + ", ".join(f"{k}={v:.4g}" for k, v in gains.items())
            + (f", T={T:.3g} s" if tg.objective == "settle" else "")
            + (f", tau limit {lam:.3g} tau_max" if tg.objective == "torque" else "")
            + (f", band slack {sig:.2g} windows" if sig > 1e-9 else ""))

    def _simulated_point(self, w: np.ndarray, eps: float, tg: Targets, offset: float = 0.05
                         ) -> tuple[np.ndarray, np.ndarray]:
        """``w`` with its trajectories and running costs replaced by a forward simulation at
        its ``theta`` and ``eps``, the slack raised to cover the band violation of that
        trajectory (and ``offset`` windows more); and the cost per scenario of that point."""
        lay = self.lay
        K, X = self.forward(w[: lay.nth], eps)
        w1 = np.array(w, dtype=float)
        w1[lay.K()] = K.ravel(order="F")
        w1[lay.X()] = X.ravel(order="F")
        w1[lay.C()] = np.asarray(self._running(w1, eps)).ravel()
        e = np.abs(np.asarray(self._band_e(w1)).ravel())
        _, _, _, ubg, _ = self._bounds(tg)
        b = ubg[self._row_band:self._row_band + self._nb]
        # the slack starts just outside the start's violation (5 % and 0.05 band widths: IPOPT
        # takes ~50 iterations from there, ~85 from a slack at the violation itself; measured
        # over six tasks, docs/performance.md)
        v = max(float(w1[lay.i_sigma]), float(np.max(e - b, initial=0.0)))
        w1[lay.i_sigma] = 1.05 * v + offset if tg.elastic else 0.0
        return w1, np.asarray(self._outputs(w1, eps)[0]).ravel()

    def _resimulate(self, w: np.ndarray, eps: float, tg: Targets) -> np.ndarray:
        """The warm start of a stage at ``eps``: :meth:`_simulated_point` at ``w``'s design
        variables, with the epigraph variable raised to the new worst cost.

        A stage's solution violates the next eps's collocation equations where the smoothed
        friction changes near v = 0; the simulated trajectory satisfies them (where Newton
        converges on every step), and only inequality constraints are a little off. The
        slack starts just above that violation: the cold start's offset of 0.05 windows
        costs a warm stage its first iterations (a penalty of 6 on a cost of 1, and steps
        that leave the previous optimum)."""
        w1, cost = self._simulated_point(w, eps, tg, offset=1e-3)
        i = self.lay.i_gamma
        w1[i] = max(w1[i], float(np.max(cost)) / self._state["cref"])
        return w1

    def _solution(self) -> NLPSolution:
        st_ = self._state
        w0, eps, lay = st_["w"], st_["eps"], self.lay
        cost, track, tau_k, tau_last, Xs = (np.asarray(a) for a in self._outputs(w0, eps))
        S, N = self.S, self.N
        Xs = Xs.reshape(NX, S, N) * self._scales[:, :, None]
        P0 = self._params()
        x0 = np.hstack([np.asarray(self._x0(w0[: lay.nth], P0[:, s * N])) for s in range(S)]) * self._scales
        q = np.hstack([x0[0][:, None], Xs[0]])
        v = np.hstack([x0[1][:, None], Xs[1]])
        tau = np.hstack([tau_k.reshape(S, N), tau_last.reshape(S, 1)])
        T = float(np.exp(w0[lay.i_T]))
        return NLPSolution(
            gains=st_["gains"], start_gains=st_["start"], success=st_["success"], status=st_["status"],
            stages=list(st_["stages"]), t=self.node_times(T), q=q, v=v, tau=tau, cost=cost.ravel(),
            tracking=track.ravel(), seconds=st_["elapsed"] + self.build_seconds,
            build_seconds=self.build_seconds, iterations=st_["iterations"], settle=T,
            torque=float(np.exp(w0[lay.i_lam])), slack=float(w0[lay.i_sigma]),
            targets=st_["targets"], scenarios=self.scen.copy(),
        )
