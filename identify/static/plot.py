"""The picture of a static friction fit (the seed's Fig. 6, with residuals)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_fit(fit, path: str | Path | None = None):
    """Draw a :class:`~frictune.identify.static.StaticFit`; see :meth:`StaticFit.plot`."""
    from frictune.plotting import finish, subplots

    d = fit.data
    u = fit.units
    v, tau = d.velocity, d.torque
    res = fit.solutions["asymmetric"].residuals
    err = d.scatter if d.scatter is not None and np.any(d.scatter > 0) else None
    fig, axes = subplots(2, 2, path=path, figsize=(11, 7), sharex="col", gridspec_kw={"height_ratios": [3, 1]})
    (ax, axl), (axr, axlr) = axes
    colors = {1: "tab:blue", -1: "tab:red"}
    vmax = np.max(np.abs(v))
    for sign, name in ((1, "q'>0"), (-1, "q'<0")):
        m = np.sign(v) == sign
        if not m.any():
            continue
        kw = dict(fmt="o", ms=4, color=colors[sign], capsize=2, lw=0.8)
        e = None if err is None else err[m]
        ax.errorbar(v[m], tau[m], yerr=e, label=f"measured, {name}", **kw)
        s = np.abs(v[m])
        off = fit.offset["asymmetric"]["value"]
        axl.errorbar(s, sign * (tau[m] - off), yerr=e, label=name, **kw)
        axr.plot(v[m], res[m], "o", ms=4, color=colors[sign])
        axlr.plot(s, res[m], "o", ms=4, color=colors[sign])
        grid = np.geomspace(max(s.min() / 3, vmax * 1e-4), vmax * 1.05, 400)
        vg = sign * grid
        axl.plot(grid, sign * (fit.predict(vg) - off), color=colors[sign], lw=1.8)
        axl.plot(grid, sign * (fit.predict(vg, symmetric=True) - fit.offset["symmetric"]["value"]),
                 color="k", lw=1.0, ls="--")
    vg = np.concatenate([-np.geomspace(vmax * 1.05, vmax * 1e-4, 400), np.geomspace(vmax * 1e-4, vmax * 1.05, 400)])
    for side in (vg < 0, vg > 0):
        ax.plot(vg[side], fit.predict(vg[side]), color="tab:green", lw=1.8,
                label="asymmetric fit" if side[-1] else None)
        ax.plot(vg[side], fit.predict(vg[side], symmetric=True), color="k", lw=1.0, ls="--",
                label="symmetric fit" if side[-1] else None)
    ax.axhline(0, color="0.7", lw=0.5)
    ax.axvline(0, color="0.7", lw=0.5)
    ax.set_ylabel(f"torque [{u['Fs']}]")
    ax.set_title("steady-state friction map", fontsize=10)
    ax.legend(fontsize=8)
    axl.set_xscale("log")
    axl.set_ylabel(f"|friction| [{u['Fs']}]")
    axl.set_title("|friction| per direction over log speed; dashed: symmetric fit", fontsize=10)
    axl.legend(fontsize=8)
    for a, lab in ((axr, f"velocity [{u['vs']}]"), (axlr, f"|velocity| [{u['vs']}]")):
        a.axhline(0, color="0.5", lw=0.8)
        a.set_xlabel(lab)
        a.set_ylabel(f"residual [{u['Fs']}]")
    axlr.set_xscale("log")
    for a in axes.ravel():
        a.grid(True, alpha=0.3)
    fig.suptitle(f"{fit.spec.kind} fit of {d.n} points; RMSE q'>0 {fit.columns['positive'].rmse:.3g}, "
                 f"q'<0 {fit.columns['negative'].rmse:.3g} {u['Fs']}", fontsize=10)
    fig.tight_layout()
    return finish(fig, path)
