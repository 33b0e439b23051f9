"""``frictune simulate``: one closed-loop step response with exact stick-slip friction."""

from __future__ import annotations

from pathlib import Path

import click

from .cli_export import standstill_option
from .errors import InputError
from .friction import PRESETS, TABLE1_J, Friction, load_friction
from .outputs import OutputPlan
from .schemes import SCHEMES, Plant, load_gains, make_scheme, parse_gains
from .validate import check_simulation, option, real


def positive_float(name: str, value: float | None) -> float | None:
    """``--name`` is a positive finite number of sensible magnitude (or not given)."""
    return option(f"--{name}", value, positive=True)


def resolve_scheme(scheme: str | None, gains: str | None, jhat, bhat, r):
    """The scheme from ``--scheme`` + ``--gains K=V,...`` or from a GAINS.json file."""
    if gains and (gains.endswith(".json") or Path(gains).is_file()):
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


def sampling_options(fn):
    """The digital-implementation options shared by simulate, tune and verify."""
    opts = [
        click.option("--sample-time", "sample_time", type=float,
                     help="Run the controller every TS seconds with a zero-order hold (default: continuous time)."),
        click.option("--encoder-counts", type=int, help="Encoder counts per revolution (quantised position)."),
        click.option("--encoder-resolution", type=float, help="Encoder resolution [rad/count] (instead of counts)."),
        click.option("--delay", type=int, default=0, show_default=True, help="Computation delay [samples], 0 or 1."),
        click.option("--velocity-filter", type=float, help="Low-pass cut-off [Hz] on the differenced velocity (Indri)."),
        click.option("--observer", type=click.Choice(["exact", "euler"]), default="exact", show_default=True,
                     help="Discretisation of the controller/observer state."),
    ]
    for o in reversed(opts):
        fn = o(fn)
    return fn


def make_sampling(sample_time, encoder_counts, encoder_resolution, delay, velocity_filter, observer):
    """A :class:`frictune.sampling.Sampling` from the CLI options, or None for continuous time."""
    from .sampling import Sampling

    option("--sample-time", sample_time, positive=True, what="seconds")
    option("--encoder-counts", encoder_counts, lo=2, hi=2**32, integer_=True, what="counts per revolution")
    option("--encoder-resolution", encoder_resolution, positive=True, what="rad per count")
    option("--velocity-filter", velocity_filter, positive=True, what="cut-off in Hz")
    if sample_time is not None and velocity_filter is not None and velocity_filter >= 0.5 / sample_time:
        raise InputError(f"--velocity-filter {velocity_filter:g} Hz is at or above the Nyquist frequency "
                         f"{0.5 / sample_time:g} Hz of --sample-time {sample_time:g} s; give a lower cut-off")

    if sample_time is None:
        given = [n for n, v in (("--encoder-counts", encoder_counts), ("--encoder-resolution", encoder_resolution),
                                ("--velocity-filter", velocity_filter)) if v is not None]
        if given or delay:
            raise InputError(f"{(given or ['--delay'])[0]} needs --sample-time (the digital controller's period)")
        return None
    return Sampling(sample_time, encoder_counts, encoder_resolution, delay, velocity_filter, observer)


def register(app: click.Group) -> None:
    @app.command("simulate")
    @click.option("--scheme", type=click.Choice(sorted(SCHEMES)), help="Control scheme.")
    @click.option("--gains", help="KEY=VAL,... (e.g. Kp=900,Kv=60,mu=50 or n1=0.4,n2=0.02,L=150) or a GAINS.json; "
                  "missing gains take the defaults (seed's for Mallon).")
    @click.option("--friction", "friction_spec", default=None,
                  help="Friction JSON file or preset (table1, table1-symmetric)  [default: the one stored in "
                  "GAINS.json, else table1]")
    @click.option("--inertia", type=float, help="Plant inertia J [kg m^2/rad]  [default: from the friction/gains file, else 0.026]")
    @click.option("--jhat", type=float, help="Controller's model inertia [kg m^2/rad]  [default: the plant's]")
    @click.option("--bhat", type=float, help="Mallon observer's viscous coefficient [N m s/rad]  [default: 0.0809]")
    @click.option("--r", "r", type=float, help="Mallon compensation scale (1 exact, <1 under, >1 over)  [default: 1]")
    @click.option("--step", type=float, default=1.0, show_default=True, help="Step size q_r - q_0 [rad].")
    @click.option("--horizon", type=float, default=5.0, show_default=True, help="Simulated time [s].")
    @click.option("--dt", type=float, default=1e-3, show_default=True, help="Output sample time (batch: step) [s].")
    @click.option("--simulator", type=click.Choice(["event", "batch"]), default="event", show_default=True,
                  help="Exact event-driven, or fixed-step batch.")
    @click.option("--band", type=float, help="Settling band [rad]  [default: 2 % of the step]")
    @click.option("--plot", "plot_path", type=click.Path(dir_okay=False), help="Write a figure (PNG/PDF/SVG).")
    @click.option("--out", "out_path", type=click.Path(dir_okay=False), help="Write the result: .json (metrics) or .csv (trajectory).")
    @click.option("--force", is_flag=True, help="Overwrite existing output files.")
    @standstill_option
    @sampling_options
    def simulate_cmd(scheme, gains, friction_spec, inertia, jhat, bhat, r, step, horizon, dt, simulator, band,
                     plot_path, out_path, force, standstill, sample_time, encoder_counts, encoder_resolution, delay,
                     velocity_filter, observer):
        """Simulate a step response with the true, set-valued friction and print its metrics.

        With --gains GAINS.json the plant's friction is the one stored in that file (the
        model the gains were tuned for) unless --friction is given; the first line says
        which friction was used.
        """
        from .batch import simulate_batch
        from .simulate import simulate

        for name, val in (("inertia", inertia), ("jhat", jhat), ("horizon", horizon), ("dt", dt), ("band", band)):
            positive_float(name, val)
        option("--bhat", bhat, nonnegative=True, what="N m s/rad")
        option("--r", r, nonnegative=True, what="compensation scale")
        option("--step", step, what="rad")
        if step == 0:
            raise InputError("--step must be a non-zero number of radians")
        gains_file = gains if gains and (gains.endswith(".json") or Path(gains).is_file()) else None
        plan = OutputPlan(force, inputs=(gains_file, friction_spec))
        plan.add("--out", out_path, suffixes=(".json", ".csv"))
        plan.add("--plot", plot_path, figure=True)
        sampling = make_sampling(sample_time, encoder_counts, encoder_resolution, delay, velocity_filter, observer)
        sch, doc = resolve_scheme(scheme, gains, jhat, bhat, r)
        friction, source = resolve_friction(friction_spec, doc, gains_file)
        J = inertia if inertia is not None else default_inertia(friction, doc, str(gains_file), source)
        plant = Plant(J, friction)
        if standstill is not None:
            from .export import standstill_from_doc

            sch = standstill_from_doc(sch.for_plant(plant), standstill, doc, 0.0 if sampling is None else sampling.step)
        if sampling is not None:
            dt = min(dt, sampling.Ts / 10) if simulator == "batch" else dt
            dt = sampling.output_step(min(dt, horizon))
        check_simulation(horizon, dt, sampling=sampling, n_signals=3 + sch.n_ctrl + 1, fixed_step=simulator == "batch")
        if sampling is not None:
            from .sampling import realisability

            for msg in realisability(sch, plant, sampling):
                click.echo(f"warning: {msg}", err=True)
        if simulator == "event":
            res = simulate(sch, plant, qr=step, horizon=horizon, dt_out=dt, sampling=sampling)
        else:
            res = simulate_batch(sch, plant, qr=step, horizon=horizon, dt=dt, sampling=sampling).result(0)
        m = res.metrics(band=band)
        mode = "continuous" if sampling is None else sampling.describe()
        click.echo(f"{sch.for_plant(plant)} on J = {J:.4g} kg m^2, step {step:g} rad, {horizon:g} s ({simulator}; {mode})")
        click.echo(f"friction: {source}")
        click.echo(str(m))
        if out_path and out_path.lower().endswith(".csv"):
            plan.put("--out", lambda p: res.to_pandas().to_csv(p))
        elif out_path:
            plan.put_json("--out", {**sch.to_dict(), "plant": {"J": J, "friction": friction.to_dict()},
                                    "task": {"step": step, "horizon": horizon, "simulator": simulator,
                                             "sampling": None if sampling is None else sampling.to_dict()},
                                    "metrics": m.to_dict(), "events": len(res.events)})
        plan.put("--plot", lambda p: res.plot(p))
        for p in plan.commit():
            click.echo(f"wrote {p}")
