"""`dynsurf sample OUT`: build the built-in sample character's dataset (no capture needed)."""

from __future__ import annotations

from pathlib import Path

import typer

from dynsurf.commands._options import check_capture_fps, check_number
from dynsurf.progress import bar, info, quiet_option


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
            1, "--bodies", min=1, help="Number of body shapes; motions become b1-walk, ..."
        ),
        fps: float = typer.Option(
            30.0, "--fps", help="Frame rate of the dataset, more than 0 and at most 10000."
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of the body shapes b2..bK, 0 or more."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
        quiet: bool = quiet_option(),
    ) -> None:
        """Make a multi-motion dataset: the open anny body model performing the motion-capture
        clips that ship with pybullet (see docs/sample.md)."""
        from dynsurf.data.sample.clips import resolve_clip_names
        from dynsurf.data.sample.generate import build_sample

        check_capture_fps(fps)
        check_number("--seed", seed, low=0)
        resolve_clip_names(clips)  # fail on a bad name before the model is built
        with bar("loading the anny body model") as task:

            def progress(done: int, total: int, name: str) -> None:
                task.update(completed=done, total=total,
                            description=f"posing {name}" if name else "done")

            path = build_sample(
                out, clips=clips, resolution=resolution, bodies=bodies, fps=fps, seed=seed,
                overwrite=overwrite, progress=progress,
            )
        from dynsurf.data.dataset import Dataset

        ds = Dataset.open(path)
        info(
            f"wrote {path}: {len(ds)} motions, {ds.total_frames} frames at {ds.fps:g} fps, "
            f"{ds.num_vertices} vertices"
        )
