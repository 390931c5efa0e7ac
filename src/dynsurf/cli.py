"""The `dynsurf` command line: one entry point, one verb per pipeline step.

The verbs live in `dynsurf.commands.<verb>`; each module exposes `register(app)`. This file
only assembles them and turns `DynsurfError` into a one-line message and exit code 2."""

from __future__ import annotations

import contextlib
import importlib
import inspect
import io
import os
import pkgutil
import signal
import sys
import threading
from collections.abc import Iterator
from types import FrameType

import typer

from dynsurf.atomic import note_interrupt
from dynsurf.errors import DynsurfError, OutputExistsError, PeerRankError, shorten_words
from dynsurf.progress import error_line, secondary_rank
from dynsurf.version import __version__

# Verbs in the order of the pipeline; modules found in dynsurf.commands but not listed here
# are appended alphabetically.
VERB_ORDER = [
    "sample", "import_", "export", "info", "train", "eval", "graph", "rig", "bundle",
    "play", "render", "drive", "web", "demo",
]

app = typer.Typer(
    name="dynsurf",
    help="Turn 4D performance capture into a compact, generative, animatable character.",
    no_args_is_help=True,
    add_completion=True,  # --install-completion / --show-completion [bash|zsh|fish|pwsh]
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


def reflow_help(text: str) -> str:
    """A docstring as help text: each paragraph on one line, so that the terminal's width
    wraps it (typer's rich help keeps the docstring's own line breaks after the first
    paragraph, which reads as ragged lines). A paragraph starting with click's `\\b` marker,
    or with indented lines (an example), keeps its lines."""
    out = []
    for para in inspect.cleandoc(text).split("\n\n"):
        lines = para.splitlines()
        if para.startswith("\b") or any(line.startswith(" ") for line in lines):
            out.append(para)
        else:
            out.append(" ".join(line.strip() for line in lines))
    return "\n\n".join(out)


def _reflow_all() -> None:
    for info in app.registered_commands:
        doc = info.help or (inspect.getdoc(info.callback) if info.callback else None)
        if doc:
            info.help = reflow_help(doc)


_register_all()
_reflow_all()


_INTERRUPTED = threading.Event()


def _terminate_like_ctrl_c(main_pid: int) -> None:
    """SIGTERM (`kill`, a job scheduler, a closing terminal's session) unwinds like Ctrl-C, so
    every atomic write removes its temporaries and training still writes its best model.
    Worker processes forked from this one (the import reader pool) keep the default action
    for SIGTERM. Both signals are remembered: a C library that turns the KeyboardInterrupt
    into an error of its own (numpy's file reader raises TypeError when the signal lands
    inside it) still ends as "interrupted", not as a traceback."""

    def handler(signum: int, frame: FrameType | None) -> None:
        if os.getpid() != main_pid:
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        _INTERRUPTED.set()
        note_interrupt()  # no atomic write commits now, even if the exception is lost
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():  # signals are main-thread only
        signal.signal(signal.SIGTERM, handler)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, handler)


@contextlib.contextmanager
def _stderr_held() -> Iterator[None]:
    """A secondary torchrun rank's stderr, held back: dropped when the rank exits 2 (a usage
    error or DynsurfError, which rank 0 prints too), written out when it ends otherwise."""
    real, held = sys.stderr, io.StringIO()
    sys.stderr = held
    drop = False
    try:
        yield
    except SystemExit as e:
        drop = e.code == 2
        raise
    finally:
        sys.stderr = real
        if not drop:
            real.write(held.getvalue())


def main() -> None:
    """Run the CLI: usage errors as click shows them, DynsurfError as one line (exit 2),
    Ctrl-C and SIGTERM as "interrupted" (exit 130; typer turns KeyboardInterrupt into that
    exit). Under torchrun only rank 0 prints these lines: a user error is the same on every
    rank, and the other ranks exit 2 (or 130) quietly."""
    _terminate_like_ctrl_c(os.getpid())
    with _stderr_held() if secondary_rank() else contextlib.nullcontext():
        _run()


def _run() -> None:
    try:
        app()
    except SystemExit as e:
        if e.code == 130 and not secondary_rank():
            typer.echo("interrupted", err=True)
        raise
    except BaseException as e:
        if _INTERRUPTED.is_set():  # whatever the signal became on its way up
            if not secondary_rank():
                typer.echo("interrupted", err=True)
            sys.exit(130)
        if isinstance(e, PeerRankError) or (isinstance(e, DynsurfError) and secondary_rank()):
            sys.exit(2)  # rank 0 of the torchrun group printed the error
        # a name or path of thousands of characters is shortened, not echoed whole
        if isinstance(e, OutputExistsError):  # the hint only where --overwrite would work
            hint = " (--overwrite replaces it)" if e.replaceable else ""
            typer.echo(error_line(shorten_words(f"{e}{hint}")), err=True)
            sys.exit(2)
        if isinstance(e, DynsurfError):  # red only on a terminal without NO_COLOR
            typer.echo(error_line(shorten_words(str(e))), err=True)
            sys.exit(2)
        if isinstance(e, OSError):  # last resort: an OS error no library call turned into one
            where = f"{e.filename}: " if e.filename else ""
            typer.echo(error_line(shorten_words(f"{where}{e.strerror or e}")), err=True)
            sys.exit(2)
        raise


if __name__ == "__main__":
    main()
