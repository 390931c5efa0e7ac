"""`dynsurf import INPUT... -o DATASET`: capture files to a Dataset (one motion per input)."""

from __future__ import annotations

from pathlib import Path

import typer

from dynsurf.commands._options import check_capture_fps
from dynsurf.data.formats import input_help
from dynsurf.data.importer import import_motions, parse_root_vertices
from dynsurf.progress import Task, bars, info, quiet_option, warn


def register(app: typer.Typer) -> None:
    @app.command("import")
    def import_(
        inputs: list[Path] = typer.Argument(
            ..., help=f"Each is one motion: {input_help()}."),
        output: Path = typer.Option(..., "-o", "--output", help="Dataset directory."),
        name: list[str] = typer.Option(
            None, "--name", help="Motion name, once per input (default: input's stem)."),
        fps: float = typer.Option(None, "--fps", help="Frame rate (default: from the file, "
                                  "else 30)."),
        template: Path = typer.Option(
            None, "--template", help="Mesh (.obj/.ply) giving the faces of point caches."),
        append: bool = typer.Option(False, "--append", help="Add motions to an existing "
                                    "dataset (same mesh)."),
        units: str = typer.Option(None, "--units", help="Length unit of the data (default: "
                                  "from the file, else m)."),
        up_axis: str = typer.Option(None, "--up-axis", help="x, y or z (default: from the "
                                    "file, else y)."),
        no_centre: bool = typer.Option(False, "--no-centre", help="Keep positions as "
                                       "captured (root trajectory zero)."),
        root_vertices: str = typer.Option(
            None, "--root-vertices", help="Root = centroid of these vertices: FILE or i,j,k "
            "(default: all vertices)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing "
                                       "dataset."),
        workers: int = typer.Option(None, "--workers", help="Processes reading mesh folders, "
                                    "at least 1 and at most the CPU cores (default: CPU "
                                    "count, at most 4)."),
        quiet: bool = quiet_option(),
    ) -> None:
        """Import captured motions of one character into a dataset (all or nothing)."""
        check_capture_fps(fps)
        with bars() as shown:
            task: list[Task] = []  # made once the inputs are checked and the total is known

            def on_total(n: int) -> None:
                task.append(shown.add("import", total=n))

            def progress(n: int) -> None:
                if task:
                    task[0].advance(n)

            res = import_motions(
                inputs, output, names=name or None, fps=fps, template=template,
                append=append, units=units, up_axis=up_axis, centre=not no_centre,
                root_vertices=parse_root_vertices(root_vertices), overwrite=overwrite,
                workers=workers, progress=progress, on_total=on_total, warn=warn)
        frames = sum(n for _, n in res.motions)
        info(f"{'appended to' if append else 'wrote'} {res.path}: "
                   f"{len(res.motions)} motion(s), {frames} frames"
                   + (f", {len(res.warnings)} warning(s)" if res.warnings else ""))
