"""`dynsurf info PATH [--json]`: summarise any dynsurf artifact."""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import typer

from dynsurf.errors import FormatError

# marker file inside an artifact directory -> "module:function" returning the info dict
DESCRIBERS = {
    "dataset.json": "dynsurf.data.dataset:describe",
    "model.json": "dynsurf.codec.store:describe",
    "graph.json": "dynsurf.graph.store:describe",
    "character.json": "dynsurf.bundle:describe",
}


def describe(path: Path) -> dict[str, Any]:
    """Info dict of the artifact at `path`, whichever kind it is."""
    if not path.exists():
        raise FormatError(f"{path}: no such file or directory")
    for marker, target in DESCRIBERS.items():
        if path.is_dir() and (path / marker).is_file():
            mod, fn = target.split(":")
            return getattr(importlib.import_module(mod), fn)(path)
    raise FormatError(
        f"{path}: not a dynsurf dataset, model, graph or character "
        f"(none of {', '.join(DESCRIBERS)} found)"
    )


def _print_human(d: dict[str, Any], indent: int = 0) -> None:
    pad = "  " * indent
    for k, v in d.items():
        if isinstance(v, dict):
            typer.echo(f"{pad}{k}:")
            _print_human(v, indent + 1)
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            typer.echo(f"{pad}{k}:")
            for item in v:
                typer.echo(f"{pad}  - " + ", ".join(f"{a}={b}" for a, b in item.items()))
        else:
            if isinstance(v, float):
                v = f"{v:.6g}"
            elif isinstance(v, list) and v and isinstance(v[0], float):
                v = "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
            typer.echo(f"{pad}{k}: {v}")


def register(app: typer.Typer) -> None:
    @app.command("info")
    def info(
        path: Path = typer.Argument(..., help="A dataset, model, graph or character bundle."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    ) -> None:
        """Summarise a dataset, model, graph or character bundle (schema: docs/formats.md)."""
        d = describe(path)
        if as_json:
            typer.echo(json.dumps(d, indent=2))
        else:
            _print_human(d)
