"""One drive of a rigged character by a motion file, behind `dynsurf drive`: the clip
(BVH or DeepMimic) retargeted onto the character's skeleton and turned into its surface
(`dynsurf.rig.drive`), then rendered like `dynsurf render` (the same renderer, camera track
and writers), exported as meshes, and/or appended to a dataset as one more motion.

Every option is checked before any work, in the order the verb's errors read (nothing to
do, the outputs, the motion's name and dataset, the file's type, the joint map, the
character's rig, the file itself); the verb maps its flags to `DriveOptions` and prints the
`DriveResult`."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynsurf.bundle import load_character
from dynsurf.data.dataset import check_motion_name
from dynsurf.data.formats import write_sequence
from dynsurf.errors import InputError
from dynsurf.palette import motion_colour
from dynsurf.rig.drive import add_driven_motion, drive_rig, rig_of
from dynsurf.rig.motion_files import format_of, read_motion
from dynsurf.rig.retarget import read_retarget_map
from dynsurf.view.offline import Survey, track_from_survey
from dynsurf.view.render import Renderer, orbit_camera
from dynsurf.view.render_job import RenderOptions, StageProgress, check_outputs, even_size
from dynsurf.view.video import output_kind, write_frames, write_image

__all__ = ["DriveOptions", "DriveResult", "drive_to_files", "render_driven"]


@dataclass(frozen=True)
class DriveOptions:
    """What a drive writes: `output` (.mp4, .gif, .png or a PNG folder), `export` (meshes in
    world coordinates, as `RenderOptions.export`), `add_to` (a dataset the driven motion is
    appended to, as motion `name`; default the motion file's name), at least one of them;
    `joint_map` a JSON file (motion joint -> character joint)."""

    output: Path | None = None
    export: Path | None = None
    add_to: Path | None = None
    name: str | None = None
    size: tuple[int, int] = (640, 480)
    joint_map: Path | None = None
    overwrite: bool = False

    def check(self) -> None:
        """One InputError for options that give nothing to do or do not go together."""
        if self.output is None and self.export is None and self.add_to is None:
            raise InputError("nothing to do: give -o OUTPUT (video, image or frames folder), "
                             "--export MESHES and/or --add-to DATASET")
        if self.name is not None and self.add_to is None:
            raise InputError("--name needs --add-to (it names the motion added to the "
                             "dataset)")


@dataclass(frozen=True)
class DriveResult:
    """What a drive made: the clip's name and the driven frames at `fps`; the video/still
    written (`output`, `rendered` frames at `size`, `size_note` saying where an odd side
    was rounded), the meshes exported, the dataset motion added (None where not asked)."""

    clip: str
    frames: int
    fps: float
    output: Path | None
    rendered: int
    size: tuple[int, int]
    size_note: str
    exported: Path | None
    added: str | None


def _silent(stage: str, total: int | None = None) -> Callable[[int], None]:
    return lambda n: None


def drive_to_files(character: str | Path, motion_file: str | Path, options: DriveOptions, *,
                   progress: StageProgress = _silent,
                   on_note: Callable[[str], None] | None = None) -> DriveResult:
    """Drive the rigged character bundle `character` by `motion_file` and write what
    `options` asks; `on_note(line)` hears what the motion file's reader noted about the file
    (the verb warns), `progress(stage, total)` the "drive" and "render" stages."""
    motion_file = Path(motion_file)
    options.check()
    kind = None
    if options.output is not None or options.export is not None:
        kind = check_outputs(RenderOptions(output=options.output, export=options.export,
                                           size=options.size, overwrite=options.overwrite))
    # the file's name only where --name is not given: an explicit --name "" is refused
    name = motion_file.stem if options.name is None else options.name
    if options.add_to is not None:
        check_motion_name(name)
        if not (options.add_to / "dataset.json").is_file():
            raise InputError(f"no dataset at {options.add_to} to add the motion to")
    format_of(motion_file)  # an unknown file type fails before the character loads
    mapping = read_retarget_map(options.joint_map) if options.joint_map is not None else None
    ch = load_character(character)
    rig = rig_of(ch)  # a character without a rig fails before the motion file is read
    clip = read_motion(motion_file)
    for note in clip.notes:
        if on_note is not None:
            on_note(f"{motion_file.name}: {note}")
    advance = progress("drive", 1)
    driven = drive_rig(rig, clip, fps=ch.fps, up_axis=ch.up_axis, joint_map=mapping)
    advance(1)
    n = driven.vertices.shape[0]
    if options.export is not None:
        fmt = next((t for t in ("obj", "ply") if options.export.name.lower().endswith(f"_{t}")
                    or options.export.suffix.lower() == f".{t}"), None)
        write_sequence(options.export, driven.vertices, ch.faces, fmt, fps=driven.fps,
                       name=clip.name, up_axis=ch.up_axis, units=ch.units,
                       overwrite=options.overwrite)
    rendered, size, note = 0, options.size, ""
    if options.output is not None:
        size, note = even_size(kind, options.size)
        rendered = render_driven(driven.vertices, ch.faces, ch.up_axis, driven.fps,
                                 options.output, size, overwrite=options.overwrite,
                                 progress=progress("render", 1 if kind == "png" else n))
    if options.add_to is not None:
        add_driven_motion(options.add_to, name, driven, ch.faces)
    return DriveResult(clip.name, n, driven.fps, options.output, rendered, size, note,
                       options.export, name if options.add_to is not None else None)


def render_driven(vertices: np.ndarray, faces: np.ndarray, up_axis: str, fps: float,
                  output: Path, size: tuple[int, int], *, overwrite: bool = False,
                  progress: Callable[[int], None] | None = None) -> int:
    """Render driven world vertices `(T, N, 3)` like `dynsurf render` (the same renderer,
    camera track and writers) to `output`; returns the frames written."""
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
