"""The CasADi model of the static fit: the residuals as an MX graph and the problem's functions.

The model is an MX graph of element-wise operations on the data vectors, which enter as
*parameters*: the graph and its exact Hessian and Jacobian (CasADi AD) have the same few
nodes for any number of points, are built once per model and size, cached, and reused for
every start and later fit. The solver on these functions: :mod:`.solver`.
"""

from __future__ import annotations

import functools

import casadi as ca

from ..models import ModelSpec

IPOPT_OPTIONS = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-10,
                 "ipopt.acceptable_tol": 1e-8, "ipopt.max_iter": 300,
                 # CasADi's raw "NaN detected" lines never reach the user; the status says it
                 "show_eval_warnings": False}


def residual_model(spec: ModelSpec, theta, v_pos, v_neg):
    """Model torque at the measured speeds: ``(tau_hat_pos, tau_hat_neg)``.

    ``v_pos > 0`` and ``v_neg < 0`` are the speeds of each side; ``theta`` may be numeric or
    CasADi. Uses :meth:`StribeckSide.curve` (the one Stribeck expression) per side.
    """
    f = spec.friction(theta)
    pos = f.positive.curve(v_pos) + f.positive.B * v_pos + f.offset
    neg = -f.negative.curve(-v_neg) + f.negative.B * v_neg + f.offset
    return pos, neg


@functools.lru_cache(maxsize=32)
def _graph(spec: ModelSpec, n_pos: int, n_neg: int):
    """Scaled residuals ``(x, p, r)``: x scaled parameters, p = [scale, 1/T, v+, tau+, v-, tau-].

    MX with element-wise operations on the data vectors: the graph and its derivatives have
    the same few nodes for any number of points (an SX graph has a node per point and
    operation, and building its exact Hessian dominated a cold fit: docs/performance.md).
    """
    k = spec.size
    x, p = ca.MX.sym("x", k), ca.MX.sym("p", k + 1 + 2 * (n_pos + n_neg))
    scale, inv_t = p[:k], p[k]
    vp, tp, vn, tn = ca.vertsplit(p[k + 1:], [0, n_pos, 2 * n_pos, 2 * n_pos + n_neg, 2 * (n_pos + n_neg)])
    hp, hn = residual_model(spec, ca.vertsplit(scale * x), vp, vn)
    return x, p, ca.vertcat(tp - hp, tn - hn) * inv_t


@functools.lru_cache(maxsize=32)
def _problem(spec: ModelSpec, n_pos: int, n_neg: int):
    """CasADi functions of (x, p), cached by spec and sizes: ``(f, grad, hess)``, ``f``, ``r``, ``dr/dx``."""
    x, p, r = _graph(spec, n_pos, n_neg)
    f = 0.5 * ca.dot(r, r)
    hess, grad = ca.hessian(f, x)
    fgh = ca.Function("static_fgh", [x, p], [f, grad, ca.densify(hess)])
    cost = ca.Function("static_f", [x, p], [f])
    res = ca.Function("res", [x, p], [r])
    # k forward sweeps (cheaper to build than jacobian); dense: a sparse DM converts slower
    jac = ca.Function("res_jac", [x, p], [ca.densify(ca.jtimes(r, x, ca.DM.eye(spec.size)))])
    return fgh, cost, res, jac


@functools.lru_cache(maxsize=32)
def _ipopt(spec: ModelSpec, n_pos: int, n_neg: int):
    """IPOPT on the same NLP: the fallback when the Newton iteration does not converge."""
    x, p, r = _graph(spec, n_pos, n_neg)
    return ca.nlpsol("static_fit", "ipopt", {"x": x, "p": p, "f": 0.5 * ca.dot(r, r)}, IPOPT_OPTIONS)

