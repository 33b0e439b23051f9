"""Start-up: ``frictune --help`` and the simulate path import only what they use."""

import subprocess
import sys

import click
import pytest

from frictune.cli import COMMANDS, app

HEAVY = ("casadi", "pandas", "numba", "scipy", "matplotlib")


def _modules_after(argv: list[str]) -> set[str]:
    code = ("import sys\nfrom frictune.cli import main\nrc = main(%r)\n"
            "print(' '.join(sorted(sys.modules)))\nsys.exit(rc)" % (argv,))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return set(out.stdout.split("\n")[-2].split())


def test_help_imports_no_heavy_library():
    loaded = _modules_after(["--help"])
    assert not [m for m in HEAVY if m in loaded]
    assert not [m for m in loaded if m.startswith("frictune.") and m not in ("frictune.cli", "frictune.errors",
                                                                             "frictune.cli.notices")]


def test_simulate_imports_neither_scipy_integrate_nor_matplotlib():
    loaded = _modules_after(["simulate", "--scheme", "mallon", "--horizon", "0.2"])
    assert "scipy.integrate" not in loaded and "matplotlib" not in loaded and "casadi" not in loaded


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_command_list_summary_is_the_commands_own_help(name):
    """The summaries ``frictune --help`` shows without importing a command are the first
    line of that command's own help."""
    cmd = app.get_command(click.Context(app), name)
    assert cmd is not None and cmd.name == name
    assert " ".join((cmd.help or "").split("\n\n")[0].split()) == COMMANDS[name][2]


def test_public_names_load_on_first_use():
    import frictune

    assert frictune.Friction.preset("table1").positive.Fs == 0.5738 and frictune.TABLE1_J == 0.026
    assert "load_friction" in dir(frictune)
    with pytest.raises(AttributeError):
        frictune.no_such_name  # noqa: B018
