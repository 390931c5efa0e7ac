"""`dynsurf sample OUT`: build the built-in sample character's dataset (no capture needed)."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("sample")
    def sample(
        out: Path = typer.Argument(..., help="Dataset directory to create."),
        clips: str = typer.Option(
            "all", "--clips", help="Comma-separated clip names (walk,run,jump,...) or 'all'."
        ),
        resolution: str = typer.Option(
            "full", "--resolution", help="'full' (13,718 vertices) or 'low' (1,229 vertices)."
        ),
        bodies: int = typer.Option(
            1, "--bodies", min=1, help="Number of body shapes; sequences become b1-walk, ..."
        ),
        fps: float = typer.Option(30.0, "--fps", help="Frame rate of the dataset."),
        seed: int = typer.Option(0, "--seed", help="Seed of the body shapes b2..bK."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    ) -> None:
        """Make a multi-motion dataset: the open anny body model performing the motion-capture
        clips that ship with pybullet (see docs/sample.md)."""
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        from dynsurf.data.sample.clips import resolve_clip_names
        from dynsurf.data.sample.generate import build_sample

        resolve_clip_names(clips)  # fail on a bad name before the model is built
        with Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), transient=True
        ) as bar:
            task = bar.add_task("loading the anny body model", total=None)

            def progress(done: int, total: int, name: str) -> None:
                bar.update(task, completed=done, total=total,
                           description=f"posing {name}" if name else "done")

            path = build_sample(
                out, clips=clips, resolution=resolution, bodies=bodies, fps=fps, seed=seed,
                overwrite=overwrite, progress=progress,
            )
        from dynsurf.data.dataset import Dataset

        ds = Dataset.open(path)
        typer.echo(
            f"wrote {path}: {len(ds)} sequences, {ds.total_frames} frames at {ds.fps:g} fps, "
            f"{ds.num_vertices} vertices"
        )
