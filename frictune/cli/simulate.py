"""``frictune simulate``: one closed-loop step response with exact stick-slip friction."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import click

from .options import (force_option, make_sampling, out_option, parse_in_position, sampling_options, standstill_option,
                      verbose_option)
from ..errors import InputError, VerificationError
from ..model.friction import PRESETS, TABLE1_J, Friction, load_friction
from ..model.schemes import SCHEMES, Plant, check_scheme_options, load_gains, make_scheme, parse_gains
from ..outputs import OutputPlan
from ..validate import check_band, check_move, check_simulation, check_window_floor, option, real

__all__ = ["register", "gains_file", "resolve_scheme", "resolve_friction", "default_inertia", "make_sampling", "sampling_options"]


def positive_float(name: str, value: float | None) -> float | None:
    """``--name`` is a positive finite number of sensible magnitude (or not given)."""
    return option(f"--{name}", value, positive=True)


def gains_file(gains: str | None) -> str | None:
    """``--gains`` names a GAINS.json (anything that is not ``KEY=VALUE`` pairs is taken as a
    file name, so that a mistyped one is reported as a missing file), else None."""
    if not gains:
        return None
    gain_names = {g for cls in SCHEMES.values() for g in cls.gain_names}
    pairs = "=" in gains or gains.split(",")[0].strip() in gain_names  # 'Kp' alone: a pair without its value
    if gains.endswith(".json") or Path(gains).is_file() or not pairs:
        return gains
    return None


def resolve_scheme(scheme: str | None, gains: str | None, jhat, bhat, r):
    """The scheme from ``--scheme`` + ``--gains K=V,...`` or from a GAINS.json file."""
    if gains_file(gains):
        sch, doc = load_gains(gains)
        if scheme and scheme != sch.name:
            raise InputError(f"{gains}: holds gains of the {sch.name} scheme, not {scheme}")
        over = {k: v for k, v in (("Jhat", jhat), ("bhat", bhat), ("r", r)) if v is not None}
        if over:
            sch = make_scheme(sch.name, sch.gains(), **{**sch._model_params(), **over})
        return sch, doc
    if scheme is None:
        raise InputError("give --scheme indri|mallon (or --gains GAINS.json from 'frictune tune')")
    return make_scheme(scheme, parse_gains(gains, scheme), Jhat=jhat, bhat=bhat, r=r), {}


def default_inertia(friction, doc: dict, gains_where: str = "gains", friction_where: str = "friction") -> float:
    """The plant inertia when ``--inertia`` is not given: the gains file's ``task.J`` or
    ``J``, else the friction's ``J``, else the seed's 0.026 (checked like any number; the
    ``*_where`` name the files in messages)."""
    for src, key in ((doc.get("task") or {}, f"{gains_where}: task.J"), (doc, f"{gains_where}: J"),
                     (friction.meta, f"{friction_where}: J")):
        if isinstance(src, dict) and src.get("J") is not None:
            return real(src["J"], key, positive=True, unit="kg m^2")
    return TABLE1_J


def resolve_friction(spec: str | None, doc: dict, gains: str | None):
    """The plant's friction and where it came from: ``--friction``, else the friction stored
    in the gains file (the model the gains were tuned for, as ``verify`` reads it), else
    the seed's Table 1."""
    if spec is not None:
        return load_friction(spec), (f"preset {spec}" if spec in PRESETS else str(spec))
    if isinstance(doc.get("friction"), dict):
        return Friction.from_dict(doc["friction"]), f"stored in {gains} (the model it was tuned for)"
    return load_friction("table1"), "preset table1 (default)"


def register(app: click.Group) -> None:
    @app.command("simulate")
    @click.option("--scheme", type=click.Choice(sorted(SCHEMES)),
                  help="Control scheme  [default: the one in --gains GAINS.json; required with --gains K=V,...]")
    @click.option("--gains", help="KEY=VALUE,... (e.g. Kp=900,Kv=60,mu=50 or n1=0.4,n2=0.02,L=150) or a GAINS.json "
                  "from 'frictune tune'  [default: a missing gain takes the scheme's default (the seed's for "
                  "Mallon)]")
    @click.option("--friction", "friction_spec", default=None,
                  help="Plant friction: a friction JSON (from 'frictune identify') or a preset (table1, "
                  "table1-symmetric)  [default: the one stored in GAINS.json, else table1]")
    @click.option("--inertia", type=float,
                  help="Plant inertia J [kg m^2]  [default: GAINS.json's task, else the friction file's J, else 0.026]")
    @click.option("--jhat", type=float, help="Controller's model inertia Jhat [kg m^2]  [default: GAINS.json's, else "
                  "the plant's]")
    @click.option("--bhat", type=float, help="Mallon: observer's viscous coefficient [N m s/rad]  [default: "
                  "GAINS.json's, else the seed's 0.0809]")
    @click.option("--r", "r", type=float, help="Mallon: compensation scale [-] (1 exact, <1 under, >1 over)  "
                  "[default: GAINS.json's, else 1]")
    @click.option("--step", type=float, default=1.0, show_default=True, help="Step size q_r - q_0 [rad].")
    @click.option("--horizon", type=float, default=5.0, show_default=True, help="Simulated time [s].")
    @click.option("--dt", type=float, default=1e-3, show_default=True,
                  help="Output step of the exact simulator, integration step of the batch one [s].")
    @click.option("--simulator", type=click.Choice(["exact", "batch"]), default="exact",
                  show_default=True, help="exact: event-driven with set-valued (stick-slip) friction; batch: the "
                  "vectorised fixed-step one (torque peaks and event times off by O(dt)).")
    @click.option("--band", type=float, default=2.0, show_default=True,
                  help="In-position window: the part that scales with the step [% of the step].")
    @click.option("--in-position", "in_position", default=None,
                  help="In-position window's floor, in rad or encoder counts (2counts): the window is max(--band % "
                       "of the step, this)  [default: 2 encoder counts with an encoder, else none]")
    @click.option("--tau-max", "tau_max", type=float, default=None,
                  help="The drive's torque limit [N m]: the command is clipped there and the observer fed the clipped "
                       "torque; inf: none  [default: GAINS.json's, else none]")
    @click.option("--resonance", default=None,
                  help="The axis's first resonance, FREQ[,zeta=Z,ratio=R,encoder=motor|load] with FREQ in Hz or rad/s "
                       "(e.g. 100Hz): a two-mass axis of total inertia --inertia, on either simulator (the batch one "
                       "at a step that resolves it)  [default: a rigid axis]")
    @click.option("--presliding", default=None,
                  help="LuGre presliding instead of the set-valued law: the presliding displacement Fs / sigma0 in rad "
                       "or encoder counts (10counts), bristle damping 0.1 of critical; the exact simulator runs it in "
                       "the drive's sampled loop (--sample-time) and in the continuous loop on the rigid axis without "
                       "a switching compensation, the batch one otherwise  [default: none]")
    @out_option("out_path", "Write the result: .json (metrics) or .csv (trajectory).")
    @click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
                  help="Write a figure of q, v and tau (PNG, PDF or SVG).")
    @force_option()
    @verbose_option("Also print every mode change (stick, slip) of the exact simulator with its time.")
    @standstill_option
    @sampling_options
    def simulate_cmd(scheme, gains, friction_spec, inertia, jhat, bhat, r, step, horizon, dt, simulator, band,
                     in_position, tau_max, resonance, presliding, out_path, plot_path, force, verbose, standstill, sample_time,
                     encoder_counts, encoder_resolution, delay, velocity_filter, observer):
        """Simulate a step response with the true, set-valued friction and print its metrics.

        With --gains GAINS.json the plant's friction is the one stored in that file (the
        model the gains were tuned for) unless --friction is given; the first line says
        which friction was used.
        """
        from ..simulation.batch import simulate_batch
        from ..simulation.simulate import simulate

        for name, val in (("inertia", inertia), ("jhat", jhat), ("horizon", horizon), ("dt", dt)):
            positive_float(name, val)
        check_band(band)
        option("--bhat", bhat, nonnegative=True, what="N m s/rad")
        option("--r", r, nonnegative=True, what="compensation scale")
        check_move(step, "--step")
        gfile = gains_file(gains)
        plan = OutputPlan(force, inputs=(gfile, friction_spec))
        plan.add("--out", out_path, suffixes=(".json", ".csv"))
        plan.add("--plot", plot_path, figure=True)
        sampling = make_sampling(sample_time, encoder_counts, encoder_resolution, delay, velocity_filter, observer)
        from ..model.lugre import Presliding
        from ..model.resonance import Resonance

        axis = None if resonance is None else Resonance.parse(resonance)
        bristles = None if presliding is None else Presliding.parse(presliding, 0.0 if sampling is None else sampling.step)
        sch, doc = resolve_scheme(scheme, gains, jhat, bhat, r)
        check_scheme_options(sch.name, bhat=bhat, r=r, velocity_filter=velocity_filter)
        friction, source = resolve_friction(friction_spec, doc, gfile)
        J = inertia if inertia is not None else default_inertia(friction, doc, str(gfile), source)
        plant = Plant(J, friction)
        if bristles and simulator == "exact" and sampling is None and (axis or sch.for_plant(plant).switches):
            click.echo("note: presliding runs on the exact simulator in the drive's sampled loop (--sample-time), and "
                       "in the continuous loop on the rigid axis without a switching compensation; this one runs on "
                       "the batch simulator", err=True)
            simulator = "batch"
        if (axis or bristles) and simulator == "batch":
            from ..tune.verify import variant_step

            dt = min(dt, variant_step(axis, sampling, bristles, plant))
        if tau_max is not None:
            if not (math.isinf(tau_max) and tau_max > 0):
                option("--tau-max", tau_max, positive=True, what="N m")
            sch = replace(sch, tau_max=tau_max)
        floor = parse_in_position(in_position, sampling)
        check_window_floor(floor, [step])
        if floor is None and sampling is not None and sampling.step > 0:
            floor = 2.0 * sampling.step
        window = max(band / 100.0 * abs(step), floor or 0.0)
        if standstill is not None:
            from ..codegen.export import standstill_from_doc

            sch = standstill_from_doc(sch.for_plant(plant), standstill, doc, 0.0 if sampling is None else sampling.step)
        if sampling is not None:
            dt = min(dt, sampling.Ts / 10) if simulator == "batch" else dt
            dt = sampling.output_step(min(dt, horizon))
        check_simulation(horizon, dt, sampling=sampling, n_signals=3 + sch.n_ctrl + 1, fixed_step=simulator == "batch")
        if sampling is not None:
            from ..model.sampling import realisability

            for msg in realisability(sch, plant, sampling):
                click.echo(f"warning: {msg}", err=True)
        if simulator == "exact":
            res = simulate(sch, plant, qr=step, horizon=horizon, dt_out=dt, sampling=sampling, resonance=axis,
                           presliding=bristles)
        else:
            res = simulate_batch(sch, plant, qr=step, horizon=horizon, dt=dt, sampling=sampling,
                                 resonance=axis, presliding=bristles).result(0)
        m = res.metrics(band=window)
        unit = 0.0 if sampling is None else sampling.step
        finding = res.finding(window, unit)
        mode = "continuous" if sampling is None else sampling.describe()
        limit = "no torque limit" if not sch.saturates else f"torque clipped at {sch.tau_max:g} N m"
        two = ("" if axis is None else f"; {axis.describe()}") + (
            "" if bristles is None else f"; {bristles.describe(0.0 if sampling is None else sampling.step)}")
        click.echo(f"{sch.for_plant(plant)} on J = {J:.4g} kg m^2, step {step:g} rad, {horizon:g} s ({simulator}; {mode}; "
                   f"{limit}{two})")
        click.echo(f"friction: {source}")
        click.echo(str(m))
        click.echo(f"finding: {finding}")
        if simulator == "batch" and m.diverged and sampling is None:
            from ..simulation.batch import step_note

            note = step_note(sch, [plant], dt)
            if note:
                click.echo(note, err=True)
        if verbose:
            click.echo(f"mode changes ({len(res.events)}):" if res.events else "mode changes: none (batch "
                       "simulator, or no event)")
            for t_e, what in res.events:
                click.echo(f"  t = {t_e:.6g} s  {what}")
        if out_path and out_path.lower().endswith(".csv"):
            plan.put("--out", lambda p: res.to_pandas().to_csv(p))
        elif out_path:
            plan.put_json("--out", {**sch.to_dict(), "plant": {"J": J, "friction": friction.to_dict()},
                                    "task": {"step": step, "horizon": horizon, "simulator": simulator,
                                             "sampling": None if sampling is None else sampling.to_dict(),
                                             "resonance": None if axis is None else axis.to_dict(),
                                             "presliding": None if bristles is None else bristles.to_dict()},
                                    "metrics": m.to_dict(), "events": len(res.events)})
        plan.put("--plot", lambda p: res.plot(p))
        for p in plan.commit():
            click.echo(f"wrote {p}")
        if res.stopped:  # a finding, with the outputs written: exit 3 with the reason
            raise VerificationError(f"the simulation stopped before its horizon: {res.stopped}")
