"""`dynsurf export DATASET -o OUT --format ...`: dataset sequences to animated-mesh files."""

from __future__ import annotations

from pathlib import Path

import typer

from dynsurf.data.dataset import Dataset
from dynsurf.data.exporter import export_dataset
from dynsurf.data.formats import EXPORT_FORMATS
from dynsurf.progress import bar, info, quiet_option


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export(
        dataset: Path = typer.Argument(..., help="Dataset directory."),
        output: Path = typer.Option(..., "-o", "--output", help="File, or folder for obj/ply "
                                    "and for several sequences."),
        fmt: str = typer.Option(..., "--format", "-f",
                                help=f"One of: {', '.join(EXPORT_FORMATS)}."),
        sequence: list[str] = typer.Option(None, "--sequence", help="Sequence to export "
                                           "(repeatable; default: all)."),
        centred: bool = typer.Option(False, "--centred", help="Write centred positions (root "
                                     "trajectory not re-applied)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists "
                                       "(a folder only if it holds an earlier export)."),
        no_template: bool = typer.Option(False, "--no-template", help="pc2/mdd: do not write "
                                         "the template mesh OUT.obj (walk.pc2.obj)."),
        quiet: bool = quiet_option(),
    ) -> None:
        """Export sequences as obj/ply frame folders, npz, pc2, mdd or usd (atomic)."""
        ds = Dataset.open(dataset)
        names = sequence or ds.sequence_names
        total = sum(ds.sequence_meta(n).frames for n in names if n in ds.sequence_names)
        with bar("export", total=total) as task:
            paths = export_dataset(ds, output, fmt, sequences=sequence or None,
                                   centred=centred, overwrite=overwrite,
                                   template=not no_template, progress=task.advance)
        info(f"wrote {len(names)} sequence(s) to {output}"
                   f" ({len(paths)} {'path' if len(paths) == 1 else 'paths'})")
