"""`dynsurf drive CHARACTER MOTION_FILE -o out.mp4`: a rigged character driven by a motion
file (BVH or a DeepMimic clip) it was never captured doing: rendered like `dynsurf render`,
exported as meshes (`--export`), or appended to a dataset as one more motion (`--add-to`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import typer

from dynsurf.commands._options import MAX_SIDE, MIN_SIDE, parse_size
from dynsurf.progress import info, quiet_option, warn


def register(app: typer.Typer) -> None:
    @app.command("drive")
    def drive(
        character: Path = typer.Argument(..., help="Character bundle with a rig (`dynsurf "
                                         "bundle MODEL GRAPH --rig RIG`)."),
        motion_file: Path = typer.Argument(..., help="Motion file: .bvh, or a DeepMimic "
                                           "humanoid clip (.txt/.json)."),
        joint_map: Path = typer.Option(None, "--map", help="JSON object of motion joint name "
                                       "-> character joint name (default: by humanoid "
                                       "labels)."),
        output: Path = typer.Option(None, "-o", "--output",
                                    help="out.mp4, out.gif, still.png or a folder for PNG "
                                    "frames."),
        export: Path = typer.Option(None, "--export", help="Also write the meshes (world "
                                    "coordinates): .npz, .pc2, .mdd, .usd/.usda, or an "
                                    ".obj/.ply folder name ending in _obj/_ply."),
        add_to: Path = typer.Option(None, "--add-to", help="Append the driven motion to this "
                                    "dataset (as `import --append` does)."),
        name: str = typer.Option(None, "--name", help="Motion name for --add-to (default: "
                                 "the motion file's name)."),
        size: str = typer.Option(None, "--size", help=f"Image size WIDTHxHEIGHT, sides "
                                 f"{MIN_SIDE} to {MAX_SIDE} (default 640x480)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing outputs."),
        quiet: bool = quiet_option(),
    ) -> None:
        """Drive a rigged character with a motion file: retarget it onto the character's
        skeleton (feet on the ground, stride scaled to its legs) and make its surface."""
        run_drive(character, motion_file, joint_map=joint_map, output=output, export=export,
                  add_to=add_to, name=name, size=size, overwrite=overwrite)


def run_drive(character: Path, motion_file: Path, *, joint_map: Path | None,
              output: Path | None, export: Path | None, add_to: Path | None,
              name: str | None, size: str | None, overwrite: bool) -> None:
    """The `drive` verb: flags mapped to `DriveOptions`, then `view.drive_job` does it."""
    from dynsurf.progress import bars
    from dynsurf.view.drive_job import DriveOptions, drive_to_files

    options = DriveOptions(output=output, export=export, add_to=add_to, name=name,
                           joint_map=joint_map, overwrite=overwrite)
    options.check()  # before the size is read, as the errors always came
    options = dataclasses.replace(options, size=parse_size(size or "640x480"))
    with bars() as shown:
        r = drive_to_files(character, motion_file, options,
                           progress=lambda stage, total=None: shown.add(stage, total).advance,
                           on_note=warn)
    if r.exported is not None:
        info(f"exported {r.frames} frames to {r.exported}")
    if r.output is not None:
        (rw, rh), n = r.size, r.rendered
        info(f"wrote {r.output}: {n} frame{'s' if n != 1 else ''} at "
             f"{r.fps:g} fps, {rw}x{rh}{r.size_note}, {r.clip} driven from {motion_file.name}")
    if r.added is not None:
        info(f"appended to {add_to}: motion {r.added!r}, {r.frames} frames")
