"""The solver of the static fit: bounded Newton/LM with a box QP, data-derived starts, covariance.

Decision variables are scaled by the data (torque scale ``T``, speed scale ``V``), and
the residuals by the RMS residual of the best start, so the objective is O(1).

The solver is a bounded Newton iteration on CasADi's exact Hessian with
Levenberg-Marquardt damping and, when a bound is in the way, a small box QP (DAQP via
CasADi) for the step (:func:`_newton`): for a handful of parameters IPOPT's fixed cost per
call and iteration dominates a fit. The exact Hessian matters: Gauss-Newton ``J^T J`` is
slow on large residuals and stopped at a worse optimum on the real screw-drive data
(measurements: docs/performance.md). If the iteration does not converge,
IPOPT (exact Hessian) solves the same NLP from the same start and the lower optimum is
kept. Bounds: magnitudes >= 0, ``vs`` between 1e-4 and 10 times the largest measured
speed, beta in [0.2, 5].

Starting values come from the data. For fixed vs and beta the model is linear in
(Fc, dF, B) >= 0, so a bounded linear least-squares fit per grid point gives the cost
profile over a log grid of vs (and beta in {0.5, 0.7, 1, 1.5, 2, 3} when it is free). The
problem is multimodal in vs (a flat valley with Fs = Fc and a Stribeck minimum), so the
lowest local minima of that profile are all used as starts and the best optimum is kept.
Without an offset the two directions are independent and the best start is chosen per
direction. Coulomb + viscous starts from a line through the upper half of the speeds.

Uncertainty: Gauss-Newton covariance ``sigma^2 (J^T J)^-1`` at the optimum (J the
residual Jacobian); without an offset each direction has its own ``sigma^2 = SSR/(n-p)``
(the same as two separate fits, like the seed's Table 1), with an offset a pooled one.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..models import ModelSpec
from .model import _graph, _ipopt, _problem, residual_model

#: solver endings that are a converged optimum (the last: steps below machine precision)
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small")


@functools.lru_cache(maxsize=8)
def _box_qp(k: int):
    """DAQP for ``min g.s + 1/2 s.H s`` on a box, H dense k x k (the Newton step).

    A dual active-set method for small dense QPs; not qrqp, which corrupted the heap after
    failing on near-zero steps (CasADi 3.8.2; docs/performance.md).
    """
    return ca.conic("box_qp", "daqp", {"h": ca.Sparsity.dense(k, k), "a": ca.Sparsity(0, k)}, {"error_on_fail": False})


def _clear_caches() -> None:
    """Forget the built CasADi functions (for cold-start benchmarks)."""
    for cached in (_graph, _problem, _ipopt, _box_qp):
        cached.cache_clear()


def _newton(fgh, cost, x0: np.ndarray, p, lb: np.ndarray, ub: np.ndarray,
            tol: float = 1e-10, max_iter: int = 200) -> tuple[np.ndarray, str]:
    """Bounded Newton iteration with Levenberg-Marquardt damping on the exact Hessian.

    Parameters
    ----------
    fgh, cost : casadi.Function
        ``(x, p) -> (f, grad f, hess f)`` and ``(x, p) -> f``.
    x0, lb, ub : ndarray
        Start and box bounds of x.
    p : casadi.DM
        Parameters (a DM: converting a long numpy vector costs more than an evaluation).
    tol : float
        Converged when the projected gradient is below ``tol * max(1, f)``.
    max_iter : int
        Iterations (accepted or rejected steps) at most.

    Returns
    -------
    x : ndarray
    status : str
        ``"Solve_Succeeded"``, ``"Search_Direction_Becomes_Too_Small"`` (no step lowers f
        measurably any more: an optimum to machine precision), ``"Maximum_Iterations_Exceeded"``
        or ``"Invalid_Number_Detected"`` (IPOPT's names).

    Notes
    -----
    IPOPT's fixed cost per call and per iteration (mostly its sparse linear solver)
    dominated a 1000-point fit (docs/performance.md), and a box is all there is to handle.
    Each step minimizes ``g.s + 1/2 s.(|H| + lam I) s`` on the box (``|H|`` has the
    eigenvalues of H made positive, so negative curvature is followed downhill): the
    damped Newton step when it stays inside, else DAQP. lam follows the gain
    ratio (Nielsen's rule), so near the optimum this is Newton's method with quadratic
    convergence, unlike Gauss-Newton on large residuals.
    """
    def evaluate(x):
        f, g, H = fgh(x, p)
        return float(f), g.full().ravel(), H.full()

    x = np.clip(x0, lb, ub)
    f, g, H = evaluate(x)
    lam, nu = 0.0, 2.0
    for _ in range(max_iter):
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(H))):
            return x, "Invalid_Number_Detected"
        pg = np.where(((x <= lb) & (g > 0)) | ((x >= ub) & (g < 0)), 0.0, g)  # projected gradient
        if np.max(np.abs(pg)) <= tol * max(1.0, f):
            return x, "Solve_Succeeded"
        w, V = np.linalg.eigh(H)
        w = np.maximum(np.abs(w), 1e-12 * max(np.max(np.abs(w)), 1e-300))
        s = -V @ ((V.T @ g) / (w + lam))
        if np.any(x + s < lb) or np.any(x + s > ub):  # a bound in the way: the box QP
            s = np.array(_box_qp(x.size)(h=(V * (w + lam)) @ V.T, g=g, lbx=lb - x, ubx=ub - x)["x"]).ravel()
            s = np.clip(x + s, lb, ub) - x
        pred = -(g @ s + 0.5 * s @ H @ s)
        f_new = float(cost(x + s, p))
        if pred > 0 and np.isfinite(f_new) and f - f_new > 1e-4 * pred:
            rho = (f - f_new) / pred
            x = x + s
            f, g, H = evaluate(x)
            lam, nu = lam * max(1 / 3, 1 - (2 * rho - 1) ** 3), 2.0
        else:  # rejected; converged when the step or its predicted gain is lost in round-off
            tiny = np.max(np.abs(s)) <= 1e-15 * max(np.max(np.abs(x)), 1.0)
            if np.isfinite(pred) and (pred <= 1e-15 * f or tiny):
                return x, "Search_Direction_Becomes_Too_Small"
            lam = max(lam * nu, 1e-10 * np.max(w))
            nu *= 2
    return x, "Maximum_Iterations_Exceeded"


# --------------------------------------------------------------------------- starts
def _line(s: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``y = a + b s`` through the upper half of the speeds (b >= 0, a >= 0)."""
    if s.size == 0:
        return 0.0, 0.0
    upper = s >= np.median(s)
    if upper.sum() >= 2 and np.ptp(s[upper]) > 0:
        b, a = np.polyfit(s[upper], y[upper], 1)
    else:
        a, b = float(np.mean(y)), 0.0
    if b < 0:
        a, b = float(np.mean(y[upper])), 0.0
    return max(float(a), 0.0), float(b)


def _nonneg_lsq(G: np.ndarray, b: np.ndarray, yy: float) -> tuple[np.ndarray, np.ndarray]:
    """min ||A c - y||^2, c >= 0, for a batch of small problems given G = A^T A, b = A^T y.

    Enumerates the active sets (fine for the 3 unknowns Fc, dF, B). Returns (c, ssr).
    """
    m, k = b.shape
    best_c, best_r = np.zeros((m, k)), np.full(m, yy)
    for mask in range(1, 2 ** k):
        idx = [i for i in range(k) if mask >> i & 1]
        Gs = G[:, idx][:, :, idx] + 1e-14 * np.eye(len(idx)) * np.trace(G, axis1=1, axis2=2)[:, None, None]
        cs = np.linalg.solve(Gs, b[:, idx][:, :, None])[:, :, 0]
        c = np.zeros((m, k))
        c[:, idx] = cs
        ssr = yy - 2 * np.einsum("mk,mk->m", c, b) + np.einsum("mi,mij,mj->m", c, G, c)
        ok = np.all(cs >= 0, axis=1) & (ssr < best_r)
        best_c[ok], best_r[ok] = c[ok], ssr[ok]
    return best_c, best_r


def _profile(s: np.ndarray, y: np.ndarray, betas: list[float], n_best: int) -> list[dict[str, float]]:
    """Starts for one side from the profile of the cost over (vs, beta).

    For fixed vs and beta the model ``y = Fc + dF exp(-(s/vs)^beta) + B s`` is linear in
    (Fc, dF, B) >= 0, so its best fit is a small bounded linear least-squares problem. The
    profile over a log grid of vs (from a third of the lowest to three times the highest
    speed) is searched for its local minima; the ``n_best`` lowest become starts.
    """
    grid = np.geomspace(np.min(s) / 3, np.max(s) * 3, 48)
    cands = []
    for beta in betas:
        phi = np.exp(-(s[:, None] / grid[None, :]) ** beta)  # n x m
        one = np.ones_like(s)
        G = np.empty((grid.size, 3, 3))
        G[:, 0, 0], G[:, 0, 1], G[:, 0, 2] = s.size, phi.sum(0), s.sum()
        G[:, 1, 1], G[:, 1, 2], G[:, 2, 2] = (phi ** 2).sum(0), (phi * s[:, None]).sum(0), (s ** 2).sum()
        G[:, 1, 0], G[:, 2, 0], G[:, 2, 1] = G[:, 0, 1], G[:, 0, 2], G[:, 1, 2]
        b = np.stack([np.full(grid.size, y @ one), y @ phi, np.full(grid.size, y @ s)], axis=1)
        c, ssr = _nonneg_lsq(G, b, float(y @ y))
        loc = [i for i in range(grid.size) if (i == 0 or ssr[i] <= ssr[i - 1]) and (i == grid.size - 1 or ssr[i] <= ssr[i + 1])]
        for i in loc:
            dF = max(c[i, 1], 1e-3 * max(c[i, 0], 1e-300))  # off the bound, so vs can move
            cands.append((ssr[i], {"Fc": c[i, 0], "dF": dF, "vs": grid[i], "beta": beta, "B": c[i, 2]}))
    cands.sort(key=lambda t: t[0])
    return [d for _, d in cands[:n_best]]


def _starts(spec: ModelSpec, v: np.ndarray, tau: np.ndarray, n_vs: int = 3) -> list[np.ndarray]:
    """Data-derived starting points (see the module docstring); ``n_vs`` starts per beta set."""
    pos, neg = v > 0, v < 0
    off0 = 0.0
    if spec.offset and pos.any() and neg.any():
        ap, _ = _line(v[pos], tau[pos])
        # negative side: tau = -(Fc + B s) + off with s = -v; fit +y = off - tau in the same way
        an, _ = _line(-v[neg], -tau[neg])
        off0 = (ap - an) / 2
    s_all = {"positive": np.abs(v[pos]), "negative": np.abs(v[neg]), "symmetric": np.abs(v[v != 0])}
    y_all = {"positive": tau[pos] - off0, "negative": -(tau[neg] - off0),
             "symmetric": np.sign(v[v != 0]) * (tau[v != 0] - off0)}
    if spec.kind == "coulomb-viscous":
        per_side = {side: [dict(zip(("Fc", "B"), _line(s_all[side], y_all[side])))] for side in spec.sides()}
    else:
        betas = [spec.beta] if spec.beta is not None else [0.5, 0.7, 1.0, 1.5, 2.0, 3.0]
        per_side = {side: _profile(s_all[side], y_all[side], betas, n_vs) for side in spec.sides()}
    out = []
    for k in range(max(len(c) for c in per_side.values())):
        theta = []
        for side in spec.sides():
            d = per_side[side][min(k, len(per_side[side]) - 1)]
            theta += [d[n] for n in spec.side_names()]
        out.append(np.array(theta + ([off0] if spec.offset else [])))
    return out


@dataclass
class _Solution:
    spec: ModelSpec
    theta: np.ndarray
    cov: np.ndarray
    dof: int
    cost: float
    residuals: np.ndarray  # in data order
    status: str
    at_bound: list[str]
    n_starts: int
    held: list[str] = field(default_factory=list)  # held at a bound in the covariance


# --------------------------------------------------------------------------- fitting
def _solve(spec: ModelSpec, v: np.ndarray, tau: np.ndarray, starts: list[np.ndarray]) -> _Solution:
    pos, neg = v > 0, v < 0
    vp, tp, vn, tn = v[pos], tau[pos], v[neg], tau[neg]
    n_pos, n_neg = int(pos.sum()), int(neg.sum())
    fgh, cost, res, jac_fn = _problem(spec, n_pos, n_neg)
    tscale = max(float(np.max(np.abs(tau))), 1e-300)
    vscale = float(np.max(np.abs(v)))
    unit = {"Fc": tscale, "dF": tscale, "vs": vscale, "beta": 1.0, "B": tscale / vscale, "offset": tscale}
    names = spec.names()
    scale = np.array([unit[n.split(".")[-1]] for n in names])
    lb, ub = spec.lower_bounds(), spec.upper_bounds()
    cap = {"Fc": 100 * tscale, "dF": 100 * tscale, "vs": 10 * vscale, "beta": 5.0, "B": 100 * tscale / vscale, "offset": 100 * tscale}
    ub = np.minimum(ub, [cap[n.split(".")[-1]] for n in names])
    lb = np.maximum(lb, [-cap["offset"] if n == "offset" else lb[i] for i, n in enumerate(names)])
    lb = np.where([n.endswith(".vs") for n in names], np.maximum(lb, 1e-4 * vscale), lb)
    # residual scale: the RMS residual of the best start, so that the objective is O(1) (and
    # IPOPT's barrier, mu_init 0.1, in the fallback does not drag a good start off its valley)
    rms0 = min(_rms(spec, th, vp, tp, vn, tn) for th in starts)
    rscale = min(max(rms0, 1e-9 * tscale), tscale)
    p = ca.DM(np.concatenate([scale, [1.0 / rscale], vp, tp, vn, tn]))
    side_idx = {s: [i for i, n in enumerate(names) if n.startswith(s + ".")] for s in ("positive", "negative")}
    xl, xu = lb / scale, ub / scale

    def minimize(x0):
        x, status = _newton(fgh, cost, x0, p, xl, xu)
        if status not in CONVERGED:  # IPOPT as the safety net; keep the lower of the two
            solver = _ipopt(spec, n_pos, n_neg)
            xi = np.clip(np.array(solver(x0=x0, p=p, lbx=xl, ubx=xu)["x"]).ravel(), xl, xu)
            if float(cost(xi, p)) <= float(cost(x, p)):
                x, status = xi, solver.stats()["return_status"]
        return x, res(x, p).full().ravel() * rscale, status

    sols = [minimize(np.clip(th0 / scale, xl, xu)) for th0 in starts]

    def side_cost(r, which):
        return float(np.sum(r[:n_pos] ** 2)) if which == "positive" else float(np.sum(r[n_pos:] ** 2))

    best = min(sols, key=lambda s: float(np.sum(s[1] ** 2)))
    if not spec.symmetric and len(sols) > 1:
        x = best[0].copy()
        for side in ("positive", "negative"):
            bs = min(sols, key=lambda s: side_cost(s[1], side))
            x[side_idx[side]] = bs[0][side_idx[side]]
        if spec.offset:  # sides coupled by the offset: polish the combination
            x, r, status = minimize(x)
        else:
            r, status = res(x, p).full().ravel() * rscale, best[2]
        if np.sum(r ** 2) <= np.sum(best[1] ** 2):
            best = (x, r, status)
    x, r, status = best
    jac = jac_fn(x, p).full() * rscale / scale  # d r_phys / d theta_phys
    theta = x * scale
    resid = np.empty_like(tau)
    resid[pos], resid[neg] = r[:n_pos], r[n_pos:]
    at_bound = [n for i, n in enumerate(names)
                if (n.endswith(".vs") and theta[i] <= lb[i] * (1 + 1e-6))
                or (not n.endswith(".vs") and np.isfinite(lb[i]) and theta[i] - lb[i] <= 1e-6 * scale[i])
                or theta[i] >= ub[i] * (1 - 1e-6)]
    # parameters on an active bound are held there for the covariance (as in lmfit); with
    # Fs = Fc the Stribeck velocity and exponent of that side have no meaning either
    held = set(at_bound)
    for n in at_bound:
        if n.endswith(".dF"):
            held |= {n[:-2] + "vs", n[:-2] + "beta"}
    free = [i for i, n in enumerate(names) if n not in held]
    cov = np.zeros((len(names), len(names)))
    sub, dof = _covariance(spec, jac[:, free], r, n_pos, [names[i] for i in free])
    cov[np.ix_(free, free)] = sub
    inactive = [n for n in names if n in held]
    return _Solution(spec, theta, cov, dof, 0.5 * float(r @ r), resid, status, at_bound, len(starts), inactive)


def _rms(spec: ModelSpec, theta, vp, tp, vn, tn) -> float:
    hp, hn = residual_model(spec, theta, vp, vn)
    r = np.concatenate([tp - hp, tn - hn])
    return float(np.sqrt(np.mean(r ** 2)))


def _covariance(spec: ModelSpec, jac: np.ndarray, r: np.ndarray, npos: int, names: list[str]):
    """Gauss-Newton covariance; per-side sigma^2 when the sides are independent."""
    n, k = jac.shape
    colnorm = np.linalg.norm(jac, axis=0)
    colnorm[colnorm == 0] = 1.0
    jn = jac / colnorm
    u, sv, vt = np.linalg.svd(jn, full_matrices=False)
    keep = sv > 1e-10 * max(sv.max(initial=0.0), 1e-300)
    inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    if (~keep).any():  # directions without information: infinite variance along them
        null = vt[~keep]
        bad = np.any(np.abs(null) > 1e-3, axis=0)
        inv[bad, :] = np.nan
        inv[:, bad] = np.nan
    base = inv / np.outer(colnorm, colnorm)  # (J^T J)^-1
    if not spec.symmetric and not spec.offset:
        w = np.empty(n)
        dofs = []
        for side, rows in (("positive", slice(0, npos)), ("negative", slice(npos, n))):
            m = r[rows].size
            p_side = sum(1 for nm in names if nm.startswith(side + "."))
            d = m - p_side
            dofs.append(d)
            w[rows] = float(r[rows] @ r[rows]) / d if d > 0 else np.nan
        jw = jac * w[:, None]
        with np.errstate(invalid="ignore"):
            middle = jac.T @ jw
            cov = base @ middle @ base
        # NaN propagation through matrix products: rebuild the NaN pattern of base
        cov[np.isnan(base).any(axis=1), :] = np.nan
        cov[:, np.isnan(base).any(axis=0)] = np.nan
        return cov, min(dofs)
    dof = n - k
    sigma2 = float(r @ r) / dof if dof > 0 else np.nan
    return sigma2 * base, dof
