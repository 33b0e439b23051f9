"""The command line's shared vocabulary: options that every command spells, documents and
checks the same way (docs/cli.md has the table), and the progress display."""

from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import Any, Callable, Iterator

import click

__all__ = ["parse_in_position", "note", "out_option", "force_option", "quiet_option", "verbose_option", "sampling_options",
           "make_sampling", "standstill_option", "parse_standstill", "Progress", "progress"]


def note(text: str) -> None:
    """A one-line note about the command line (said after the command: :func:`frictune.cli.note`)."""
    from .. import cli

    cli.note(text)


# --------------------------------------------------------------------------- files and verbosity
def out_option(dest: str, help: str, **kwargs: Any) -> Callable:
    """``-o/--out``: the command's main output (a file, or a folder with ``file_okay=False``)."""
    kwargs.setdefault("type", click.Path(dir_okay=False))
    return click.option("--out", "-o", dest, help=help, **kwargs)


def force_option(help: str = "Overwrite existing output files.") -> Callable:
    return click.option("--force", is_flag=True, help=help)


def quiet_option(help: str = "No progress display (the summary is still printed).") -> Callable:
    return click.option("--quiet", "-q", is_flag=True, help=help)


def verbose_option(help: str) -> Callable:
    return click.option("--verbose", "-v", is_flag=True, help=help)


# --------------------------------------------------------------------------- the digital drive
def sampling_options(fn: Callable) -> Callable:
    """The digital-implementation options shared by simulate, tune and study."""
    opts = [
        click.option("--sample-time", "sample_time", type=float,
                     help="Controller sample time [s]; the torque is held between samples  [default: continuous "
                          "time]"),
        click.option("--encoder-counts", type=int,
                     help="Encoder counts per revolution (quantised position)  [default: none, exact position]"),
        click.option("--encoder-resolution", type=float,
                     help="Encoder resolution [rad/count], instead of --encoder-counts  [default: none]"),
        click.option("--delay", type=int, default=0, show_default=True,
                     help="Computation delay [samples]: a whole number from 0 to 3."),
        click.option("--velocity-filter", type=float,
                     help="Indri: low-pass cut-off [Hz] on the differenced velocity  [default: none]"),
        click.option("--observer", type=click.Choice(["exact", "euler"]), default="exact", show_default=True,
                     help="Discretisation of the controller/observer state: exact (zero-order hold) or forward "
                          "Euler."),
    ]
    for o in reversed(opts):
        fn = o(fn)
    return fn


def make_sampling(sample_time, encoder_counts, encoder_resolution, delay, velocity_filter, observer):
    """A :class:`frictune.model.sampling.Sampling` from the CLI options, or None for continuous time."""
    from ..errors import InputError
    from ..model.sampling import MAX_COUNTS, Sampling, check_velocity_filter
    from ..validate import option

    option("--sample-time", sample_time, positive=True, what="seconds")
    option("--encoder-counts", encoder_counts, lo=2, hi=MAX_COUNTS, integer_=True, what="counts per revolution")
    option("--encoder-resolution", encoder_resolution, positive=True, what="rad per count")
    option("--velocity-filter", velocity_filter, positive=True, what="cut-off in Hz")
    if sample_time is not None:
        check_velocity_filter(velocity_filter, sample_time)

    if sample_time is None:
        given = [n for n, v in (("--encoder-counts", encoder_counts), ("--encoder-resolution", encoder_resolution),
                                ("--velocity-filter", velocity_filter)) if v is not None]
        if given or delay:
            raise InputError(f"{(given or ['--delay'])[0]} needs --sample-time (the digital controller's period)")
        return None
    return Sampling(sample_time, encoder_counts, encoder_resolution, delay, velocity_filter, observer)


def parse_in_position(text, sampling, option_name: str = "--in-position"):
    """``--in-position``: an angle [rad] (``1e-4``, ``1e-4rad``) or encoder counts
    (``2counts``, ``2 counts``, which need an encoder); None passes. Returns rad."""
    from ..validate import parse_angle

    return parse_angle(text, 0.0 if sampling is None else sampling.step, option_name)


def parse_standstill(text):
    """``--standstill``: None, ``"auto"`` or a band width >= 0 [rad/s] (one-line error otherwise)."""
    from ..errors import InputError

    from ..validate import MAX_MAGNITUDE

    if text is None:
        return text
    if str(text).strip().lower() == "auto":
        return "auto"
    try:
        w = float(text)
    except ValueError:
        raise InputError(f"--standstill {text!r}: give a band width in rad/s (0: the exact law) or 'auto'") from None
    if not (0 <= w <= MAX_MAGNITUDE):  # NaN fails too; the limit every quantity has
        raise InputError(f"--standstill {text}: the band width must be a finite number >= 0 rad/s of magnitude "
                         f"<= {MAX_MAGNITUDE:g}")
    return w


def standstill_option(fn: Callable) -> Callable:
    """``--standstill W|auto``: Mallon's standstill band (shared by simulate, tune, study, export)."""
    return click.option(
        "--standstill", default=None, metavar="W|auto", callback=lambda ctx, param, value: parse_standstill(value),
        help="Mallon: band [rad/s] around vhat = 0 in which the compensation blends linearly instead of "
             "switching (no torque chatter at standstill); 'auto' sizes it from the gains so that its stuck "
             "band keeps the smallest move's in-position window (or the final-error spec)  "
             "[default: the gains file's, else 0: the exact switching law]")(fn)


# --------------------------------------------------------------------------- progress
class Progress:
    """Progress of a long command on stderr: on a terminal a live status line (rich) under
    the finished steps, otherwise one plain line per step; nothing when ``quiet``.

    ``step(msg)`` starts a step (a line of its own); ``detail(msg)`` updates the status
    line within a step (shown on a terminal only, so logs get one line per step).
    """

    def __init__(self, quiet: bool = False, console: Any = None) -> None:
        self.quiet = quiet
        self._console = console
        self._status = None

    @property
    def live(self) -> bool:
        return not self.quiet and self._console is not None and self._console.is_terminal

    def step(self, msg: str) -> None:
        if self.quiet:
            return
        if self.live:
            self._console.log(msg)
            self.detail(msg)
        else:
            click.echo(msg, err=True)

    def detail(self, msg: str) -> None:
        if self.live and self._status is not None:  # one line: the status must not wrap
            self._status.update(" ".join(str(msg).split())[:max(20, self._console.width - 6)])


@contextmanager
def progress(quiet: bool = False, what: str = "working...") -> Iterator[Progress]:
    """A :class:`Progress` for the duration of the block (a rich status on a terminal)."""
    if quiet or not sys.stderr.isatty():
        yield Progress(quiet)
        return
    from rich.console import Console

    console = Console(stderr=True)
    p = Progress(False, console)
    with console.status(what, spinner="dots") as status:
        p._status = status
        yield p


# --------------------------------------------------------------------------- reference
def markdown_reference(order: tuple[str, ...] = ("identify static", "identify dynamic", "simulate", "tune", "study",
                                                 "export", "demo")) -> str:
    """The per-command option tables of docs/cli.md, from the commands' own help (option,
    meaning, unit, default): ``python -m frictune.cli.options`` prints them."""
    import re

    from . import app

    ctx = click.Context(app)
    cmds: dict[str, click.Command] = {}
    for name in app.list_commands(ctx):
        cmd = app.get_command(ctx, name)
        subs = cmd.commands.items() if isinstance(cmd, click.Group) else [(None, cmd)]
        cmds.update({f"{name} {s}" if s else name: c for s, c in subs})
    out = []
    for path in order:
        c = cmds[path]
        args = " ".join(p.human_readable_name for p in c.params if isinstance(p, click.Argument))
        out += [f"### `frictune {path}`{' ' + args if args else ''}", "", "| option | meaning | unit | default |",
                "|---|---|---|---|"]
        for p in c.params:
            if not isinstance(p, click.Option) or p.hidden:
                continue
            names = ", ".join(f"`{o}`" for o in sorted(p.opts, key=len)) + "".join(f" / `{o}`" for o in p.secondary_opts)
            text = p.help or ""
            m = re.search(r"\s*\[default: (.*)\]\.?\s*$", text)
            default = m.group(1) if m else None
            text = text[:m.start()] if m else text
            if default is None:
                d = p.default
                if p.required:
                    default = "required"
                elif p.is_flag and not p.secondary_opts:
                    default = "off"
                elif d is None or d == "" or d == () or "UNSET" in repr(d):
                    default = "none"
                else:
                    if p.secondary_opts and isinstance(d, bool):
                        d = p.opts[0] if d else p.secondary_opts[0]
                    default = f"`{d}`"
            um = re.search(r"\[([^\]]*)\]", text)
            unit = um.group(1) if um and not re.match(r"min, max|default", um.group(1)) else ""
            text = text.replace(f" [{unit}]", "") if unit else text
            if isinstance(p.type, click.Choice):
                text = text.rstrip(". ") + " (" + " | ".join(p.type.choices) + ")"
            cells = [names, text.strip().rstrip("."), unit, default]
            out.append("| " + " | ".join(c.replace("|", "\\|") if i else c for i, c in enumerate(cells)) + " |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover - a documentation helper
    print(markdown_reference())
