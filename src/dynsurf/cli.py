"""The `dynsurf` command line: one entry point, one verb per pipeline step.

The verbs live in `dynsurf.commands.<verb>`; each module exposes `register(app)`. This file
only assembles them and turns `DynsurfError` into a one-line message and exit code 2."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import typer

from dynsurf import __version__
from dynsurf.errors import DynsurfError

# Verbs in the order of the pipeline; modules found in dynsurf.commands but not listed here
# are appended alphabetically.
VERB_ORDER = [
    "sample", "import_", "export", "info", "train", "eval", "graph", "bundle",
    "play", "render", "web", "demo",
]

app = typer.Typer(
    name="dynsurf",
    help="Turn 4D performance capture into a compact, generative, animatable character.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"dynsurf {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """dynsurf: import capture, compress it with a generative model, build a motion graph,
    animate it in real time."""


def _register_all() -> None:
    import dynsurf.commands as pkg

    found = [m.name for m in pkgutil.iter_modules(pkg.__path__) if not m.name.startswith("_")]
    ordered = [v for v in VERB_ORDER if v in found] + sorted(set(found) - set(VERB_ORDER))
    for name in ordered:
        importlib.import_module(f"dynsurf.commands.{name}").register(app)


_register_all()


def main() -> None:
    """Run the CLI: usage errors as click shows them, DynsurfError as one line (exit 2),
    Ctrl-C as "interrupted" (exit 130; typer turns KeyboardInterrupt into that exit)."""
    try:
        app()
    except DynsurfError as e:
        typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
        sys.exit(2)
    except SystemExit as e:
        if e.code == 130:
            typer.secho("interrupted", fg=typer.colors.YELLOW, err=True)
        raise


if __name__ == "__main__":
    main()
