"""``frictune simulate``: one closed-loop step response with exact stick-slip friction."""

from __future__ import annotations

from pathlib import Path

import click

from .errors import InputError
from .friction import TABLE1_J, load_friction
from .outputs import atomic_write, check_writable, write_json
from .schemes import SCHEMES, Plant, load_gains, make_scheme, parse_gains


def positive_float(name: str, value: float | None) -> float | None:
    if value is not None and not (value == value and value > 0 and value != float("inf")):
        raise InputError(f"--{name} must be a positive number, got {value}")
    return value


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


def default_inertia(friction, doc: dict) -> float:
    for src in (doc.get("task", {}), doc, friction.meta):
        if isinstance(src, dict) and isinstance(src.get("J"), (int, float)):
            return float(src["J"])
    return TABLE1_J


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
    @click.option("--friction", "friction_spec", default="table1", show_default=True,
                  help="Friction JSON file or preset (table1, table1-symmetric).")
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
    @sampling_options
    def simulate_cmd(scheme, gains, friction_spec, inertia, jhat, bhat, r, step, horizon, dt, simulator, band,
                     plot_path, out_path, force, sample_time, encoder_counts, encoder_resolution, delay,
                     velocity_filter, observer):
        """Simulate a step response with the true, set-valued friction and print its metrics."""
        from .batch import simulate_batch
        from .simulate import simulate

        for name, val in (("inertia", inertia), ("jhat", jhat), ("bhat", bhat), ("horizon", horizon),
                          ("dt", dt), ("band", band)):
            positive_float(name, val)
        if r is not None and not (r >= 0):
            raise InputError(f"--r must be >= 0, got {r}")
        if not (step == step) or step == 0:
            raise InputError("--step must be a non-zero number of radians")
        if out_path and Path(out_path).suffix.lower() not in (".json", ".csv"):
            raise InputError(f"--out {out_path}: use a .json or .csv file name")
        check_writable(out_path, force)
        check_writable(plot_path, force)
        sampling = make_sampling(sample_time, encoder_counts, encoder_resolution, delay, velocity_filter, observer)
        sch, doc = resolve_scheme(scheme, gains, jhat, bhat, r)
        friction = load_friction(friction_spec)
        J = inertia if inertia is not None else default_inertia(friction, doc)
        plant = Plant(J, friction)
        if sampling is not None:
            from .sampling import realisability

            dt = min(dt, sampling.Ts / 10) if simulator == "batch" else dt
            dt = sampling.output_step(dt)
            for msg in realisability(sch, plant, sampling):
                click.echo(f"warning: {msg}", err=True)
        if simulator == "event":
            res = simulate(sch, plant, qr=step, horizon=horizon, dt_out=dt, sampling=sampling)
        else:
            res = simulate_batch(sch, plant, qr=step, horizon=horizon, dt=dt, sampling=sampling).result(0)
        m = res.metrics(band=band)
        mode = "continuous" if sampling is None else sampling.describe()
        click.echo(f"{sch.for_plant(plant)} on J = {J:.4g} kg m^2, step {step:g} rad, {horizon:g} s ({simulator}; {mode})")
        click.echo(str(m))
        if out_path:
            if out_path.lower().endswith(".csv"):
                atomic_write(out_path, lambda p: res.to_pandas().to_csv(p), force)
            else:
                write_json(out_path, {**sch.to_dict(), "plant": {"J": J, "friction": friction.to_dict()},
                                      "task": {"step": step, "horizon": horizon, "simulator": simulator,
                                               "sampling": None if sampling is None else sampling.to_dict()},
                                      "metrics": m.to_dict(), "events": len(res.events)}, force)
            click.echo(f"wrote {out_path}")
        if plot_path:
            atomic_write(plot_path, lambda p: res.plot(p), force)
            click.echo(f"wrote {plot_path}")
