"""`dynsurf drive CHARACTER MOTION_FILE -o out.mp4`: a rigged character driven by a motion
file (BVH or a DeepMimic clip) it was never captured doing: rendered like `dynsurf render`,
exported as meshes (`--export`), or appended to a dataset as one more motion (`--add-to`)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import typer

from dynsurf.commands._options import MAX_SIDE, MIN_SIDE, parse_size
from dynsurf.errors import InputError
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
    """The `drive` verb: options checked before any work, then `rig.drive` does it."""
    from dynsurf.bundle import load_character
    from dynsurf.data.dataset import check_motion_name
    from dynsurf.progress import bars
    from dynsurf.rig.drive import add_driven_motion, drive_rig, rig_of
    from dynsurf.rig.motion_files import format_of, read_motion
    from dynsurf.rig.retarget import read_retarget_map
    from dynsurf.view.render_job import RenderOptions, check_outputs, even_size

    if output is None and export is None and add_to is None:
        raise InputError("nothing to do: give -o OUTPUT (video, image or frames folder), "
                         "--export MESHES and/or --add-to DATASET")
    if name is not None and add_to is None:
        raise InputError("--name needs --add-to (it names the motion added to the dataset)")
    w, h = parse_size(size or "640x480")
    kind = None
    if output is not None or export is not None:
        kind = check_outputs(RenderOptions(output=output, export=export, size=(w, h),
                                           overwrite=overwrite))
    # the file's name only where --name is not given: an explicit --name "" is refused
    motion_name = motion_file.stem if name is None else name
    if add_to is not None:
        check_motion_name(motion_name)
        if not (add_to / "dataset.json").is_file():
            raise InputError(f"no dataset at {add_to} to add the motion to")
    format_of(motion_file)  # an unknown file type fails before the character loads
    mapping = read_retarget_map(joint_map) if joint_map is not None else None
    ch = load_character(character)
    rig_of(ch)  # a character without a rig fails before the motion file is read
    clip = read_motion(motion_file)
    for note in clip.notes:
        warn(f"{motion_file.name}: {note}")
    with bars() as shown:
        task = shown.add("drive", 1)
        driven = drive_rig(rig_of(ch), clip, fps=ch.fps, up_axis=ch.up_axis,
                           joint_map=mapping)
        task.advance(1)
        n = driven.vertices.shape[0]
        if export is not None:
            from dynsurf.data.formats import write_sequence

            fmt = next((t for t in ("obj", "ply") if export.name.lower().endswith(f"_{t}")
                        or export.suffix.lower() == f".{t}"), None)
            write_sequence(export, driven.vertices, ch.faces, fmt, fps=driven.fps,
                           name=clip.name, up_axis=ch.up_axis, units=ch.units,
                           overwrite=overwrite)
        if output is not None:
            (rw, rh), note = even_size(kind, (w, h))
            advance = shown.add("render", 1 if kind == "png" else n).advance
            frames = render_driven(driven.vertices, ch.faces, ch.up_axis, driven.fps,
                                   output, (rw, rh), overwrite=overwrite, progress=advance)
    if export is not None:
        info(f"exported {n} frames to {export}")
    if output is not None:
        info(f"wrote {output}: {frames} frame{'s' if frames != 1 else ''} at "
             f"{driven.fps:g} fps, {rw}x{rh}{note}, {clip.name} driven from {motion_file.name}")
    if add_to is not None:
        add_driven_motion(add_to, motion_name, driven, ch.faces)
        info(f"appended to {add_to}: motion {motion_name!r}, {n} frames")


def render_driven(vertices: np.ndarray, faces: np.ndarray, up_axis: str, fps: float,
                  output: Path, size: tuple[int, int], *, overwrite: bool = False,
                  progress: Callable[[int], None] | None = None) -> int:
    """Render driven world vertices `(T, N, 3)` like `dynsurf render` (the same renderer,
    camera track and writers) to `output`; returns the frames written."""
    from dynsurf.palette import motion_colour
    from dynsurf.view.offline import Survey, track_from_survey
    from dynsurf.view.render import Renderer, orbit_camera
    from dynsurf.view.video import output_kind, write_frames, write_image

    r = Renderer(faces, vertices.shape[1], size[0], size[1], up_axis)
    rows = []
    for v in vertices:  # a few numbers a frame, no float64 copy of the whole run
        y = r.to_render_space(v)
        rows.append((*y.mean(axis=0), y[:, 1].min(), np.ptp(y[:, 1])))
    a = np.array(rows, np.float64).reshape(-1, 5)
    survey = Survey(a[:, :3], a[:, 3], a[:, 4])
    track = track_from_survey(survey, fps)
    colour = motion_colour(0)

    def images() -> Iterator[np.ndarray]:
        for i, v in enumerate(vertices):
            cam = orbit_camera(track.targets[i], track.distance, track.azimuth_deg, 12.0)
            yield r.render(v, colour, cam, track.ground, track.grid)
            if progress:
                progress(1)

    if output_kind(output) == "png":
        write_image(output, next(images()), overwrite=overwrite)
        return 1
    return write_frames(output, images(), fps, overwrite=overwrite, count=len(vertices))
