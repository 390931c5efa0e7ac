"""One offline render of a character, behind `dynsurf render`: a script or path run (played
by `dynsurf.synth.drivers`) becomes a video, a still, a folder of PNG frames and/or an
exported mesh sequence; or an `--interpolate` strip becomes a still.

Two passes of the (deterministic) Player keep memory flat: the first surveys the run for the
camera (a few numbers a frame) and spools the meshes to a temporary file for the export; the
second streams the shaded images to the encoder. `render_request` is the call behind the
command: what was asked (`RenderRequest`: a script, a path, a strip) checked with the outputs
before any work, the character loaded, then `render_character` on a typed `ScriptRun` /
`PathRun`, or `render_strip`; the command prints its `RenderResult` / `StripResult`."""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Protocol

import numpy as np

from dynsurf.bundle import Character, load_character
from dynsurf.errors import InputError
from dynsurf.synth.drivers import MAX_SECONDS, limit_frames, max_frames, path_frames, script_frames
from dynsurf.synth.path_follow import parse_path
from dynsurf.synth.player import Player, PlayerFrame
from dynsurf.synth.script import Action, parse_script
from dynsurf.view.offline import (
    Surveyor,
    interpolation_strip,
    make_renderer,
    parse_interpolate,
    render_frames,
    replayed,
    track_from_survey,
)
from dynsurf.view.video import (
    MAX_GIF_FPS,
    check_gif,
    output_kind,
    read_size,
    write_frames,
    write_image,
)

#: most meshes in an --interpolate strip (`dynsurf render --help` states it)
MAX_STEPS = 64


@dataclass(frozen=True)
class ScriptRun:
    """Play a parsed script (`dynsurf.synth.script.parse_script`)."""

    actions: Sequence[Action]


@dataclass(frozen=True)
class PathRun:
    """Follow a ground polyline `points` `(K, 2)`; `actions` are (fraction of the path,
    motion) pairs; `motion` follows the path (None: the first motion that travels)."""

    points: np.ndarray
    actions: Sequence[tuple[float, str]] = ()
    motion: str | None = None


@dataclass(frozen=True)
class RenderOptions:
    """Where and how to render. `output`: .mp4, .gif, .png (a still of the first frame) or a
    folder for PNG frames; `export`: the meshes in world coordinates (.npz, .pc2, .mdd,
    .usd/.usda, or an .obj/.ply folder: a name ending in _obj/_ply or with that suffix);
    `fps` None: the character's (at most `MAX_GIF_FPS` for a GIF)."""

    output: Path | None = None
    export: Path | None = None
    size: tuple[int, int] = (640, 480)
    fps: float | None = None
    overwrite: bool = False


@dataclass
class RenderResult:
    """What a render wrote. `size` is the image size read back from the output (None without
    one); `notes` say where an option was adjusted (odd sides of an .mp4, a GIF's fps)."""

    frames: int
    fps: float
    output: Path | None
    kind: str | None  # output_kind of `output`
    size: tuple[int, int] | None
    transitions: int
    exported: Path | None = None
    notes: list[str] = field(default_factory=list)


class StageProgress(Protocol):
    """Progress of a render: `stage("synthesise")` / `stage("render", total)` returns the
    function to call with the number of frames just done."""

    def __call__(self, stage: str, total: int | None = None) -> Callable[[int], None]: ...


def _silent(stage: str, total: int | None = None) -> Callable[[int], None]:
    return lambda n: None


def check_outputs(options: RenderOptions) -> str | None:
    """Refuse unusable outputs before any work; returns the output's kind (`output_kind`:
    "mp4" | "gif" | "png" | "frames"), or None when there is only an export."""
    output, export = options.output, options.export
    if output is None and export is None:
        raise InputError("give -o OUTPUT (video, image or frames folder) and/or --export")
    kind = output_kind(output) if output is not None else None  # refuse unknown types early
    if output is not None and export is not None and output.resolve() == export.resolve():
        raise InputError("-o and --export name the same path: give each its own",
                         path=output)
    for target in (output, export):
        if target is not None and target.exists() and not options.overwrite:
            raise InputError("already exists (use --overwrite to replace it)", path=target)
    return kind


def even_size(kind: str | None, size: tuple[int, int]) -> tuple[tuple[int, int], str]:
    """The image size an output takes: an .mp4 (H.264) needs even sides, so odd ones are
    rounded down; returns the size and a note ("" when unchanged)."""
    w, h = size
    if kind == "mp4" and (w % 2 or h % 2):
        return (w - w % 2, h - h % 2), f" (asked {w}x{h}: H.264 needs even sides)"
    return (w, h), ""


def render_strip(character: Character, a: tuple[str, int], b: tuple[str, int], *, steps: int,
                 size: tuple[int, int], output: Path, overwrite: bool = False) -> None:
    """Write the latent interpolation strip (paper Fig 7) from frame `a` to frame `b`,
    `steps` meshes side by side, as a still image `output` of `size` (width, height)."""
    img = interpolation_strip(character, a, b, steps=steps, size=size)
    write_image(output, img, overwrite=overwrite)


def render_character(character: Character, run: ScriptRun | PathRun, options: RenderOptions,
                     progress: StageProgress = _silent) -> RenderResult:
    """Render one run of `character` to `options.output` and/or export its meshes to
    `options.export`, in two passes with bounded memory (module docstring)."""
    kind = check_outputs(options)
    (w, h), rounded = even_size(kind, options.size)
    notes = [rounded] if rounded else []
    out_fps = float(options.fps) if options.fps is not None else float(character.fps)
    if kind == "gif" and options.fps is None and out_fps > MAX_GIF_FPS:
        notes.append(f" (GIF at {MAX_GIF_FPS:g} fps: the character's {out_fps:g} is faster "
                     "than a GIF plays)")
        out_fps = MAX_GIF_FPS
    if kind == "gif":
        check_gif(out_fps, path=options.output)
    if isinstance(run, ScriptRun):
        planned = sum(a.duration_frames(out_fps) or 0 for a in run.actions)
        if planned > max_frames(out_fps):
            raise InputError(f"--script lasts {planned / out_fps:g} s, more than the "
                             f"{MAX_SECONDS:g} s one render makes")
        start = run.actions[0].motion if run.actions else None
        motion = None
    else:
        motion = run.motion
        if motion is None:
            moving = Player(character, fps=out_fps).travelling_motions()
            motion = moving[0] if moving else None  # none: follow() names the problem
        start = motion

    def frames() -> Iterator[PlayerFrame]:
        """The run from its start; the Player is deterministic, so every call replays it."""
        player = Player(character, fps=out_fps, motion=start)
        if isinstance(run, PathRun):
            gen = path_frames(player, run.points, run.actions, motion=motion)
        else:
            gen = script_frames(player, run.actions)
        return limit_frames(gen, out_fps)

    renderer = make_renderer(character, (w, h))
    surveyor = Surveyor(renderer)
    blends, previous = 0, None
    exported = None
    with tempfile.TemporaryFile(prefix="dynsurf-render-") as spool:
        advance = progress("synthesise")
        for f in frames():  # pass 1: the camera survey, and the meshes spooled for the export
            surveyor.add(f)
            if previous is not None and previous.state == "play" and f.state == "blend":
                blends += 1
            previous = f
            if options.export is not None:
                spool.write(np.ascontiguousarray(f.vertices, np.float32).tobytes())
            advance(1)
        n = len(surveyor)
        if n == 0:
            raise InputError("the script produced no frames")
        if kind == "gif":
            check_gif(out_fps, n, (w, h), path=options.output)
        if options.export is not None:
            exported = export_spooled(character, options.export, spool, n, out_fps,
                                      options.overwrite)
        if options.output is None:
            return RenderResult(n, out_fps, None, None, None, blends, exported, notes)
        survey = surveyor.survey()
        track = track_from_survey(survey, out_fps)
        advance = progress("render", 1 if kind == "png" else n)
        images = render_frames(character, renderer, track,
                               replayed(frames(), survey, renderer), progress=advance)
        if kind == "png":
            write_image(options.output, next(iter(images)), overwrite=options.overwrite)
        else:
            write_frames(options.output, images, out_fps, overwrite=options.overwrite, count=n)
    return RenderResult(n, out_fps, options.output, kind, read_size(options.output), blends,
                        exported, notes)


def export_spooled(character: Character, export: Path, spool: IO[bytes], n: int, fps: float,
                   overwrite: bool) -> Path:
    """Write a run's `n` meshes, `(n, N, 3)` float32 read back from the on-disk `spool` (not
    held in memory), to `export`; returns the path written first."""
    from dynsurf.data.formats import write_sequence

    spool.flush()
    vertices = np.memmap(spool, dtype=np.float32, mode="r",
                         shape=(n, character.num_vertices, 3))
    fmt = None
    name = export.name.lower()
    for tag in ("obj", "ply"):
        if name.endswith(f"_{tag}") or export.suffix.lower() == f".{tag}":
            fmt = tag
    written = write_sequence(
        export, vertices, character.faces, fmt, fps=fps,
        name=Path(character.meta.get("name") or "character").stem, up_axis=character.up_axis,
        units=character.units, overwrite=overwrite,
    )
    del vertices
    return Path(written[0])


@dataclass(frozen=True)
class RenderRequest:
    """What one render is asked to show, as given: a `script` ("walk 4s, run 4s"), or a
    ground `path` ("x,y; x,y") followed by `motion` with timed `actions` (fraction of the
    path, motion), or an `interpolate` strip ("walk:10:run:5") of `steps` meshes (default 7).
    Parsed against the character's motions by `render_request`."""

    script: str | None = None
    path: str | None = None
    motion: str | None = None
    actions: tuple[tuple[float, str], ...] = ()
    interpolate: str | None = None
    steps: int | None = None

    def check(self) -> None:
        """One InputError for a request whose parts do not combine (before any work)."""
        if not (self.script or self.path or self.interpolate):
            raise InputError("nothing to render: give --script, --path or --interpolate")
        if self.script and self.path is not None:
            raise InputError("--script and --path do not combine: a path run takes its "
                             "motion from --motion and its timed actions from --action")
        if self.steps is not None and self.interpolate is None:
            raise InputError("--steps needs --interpolate (it counts the meshes of a strip)")
        if self.interpolate is not None and (self.script or self.path):
            raise InputError("--interpolate makes a still strip; it does not combine with "
                             "--script/--path")


@dataclass(frozen=True)
class StripResult:
    """What an interpolation strip wrote: `steps` meshes from frame `a` to frame `b`
    ((motion, frame) each) in the still `output` of `size` (width, height)."""

    output: Path
    steps: int
    a: tuple[str, int]
    b: tuple[str, int]
    size: tuple[int, int]


def render_request(character: str | Path, request: RenderRequest, options: RenderOptions,
                   progress: StageProgress = _silent) -> RenderResult | StripResult:
    """The render as one call (`dynsurf render`): the outputs and the request checked before
    anything is loaded, the character bundle at `character` loaded, then the strip
    (`render_strip`) or the run (`render_character`)."""
    kind = check_outputs(options)
    request.check()
    ch = load_character(character)
    if request.interpolate is not None:
        if options.output is None or kind != "png":
            raise InputError("--interpolate writes a still: give -o STRIP.png")
        steps = 7 if request.steps is None else request.steps
        if not 2 <= steps <= MAX_STEPS:
            raise InputError(f"--steps must be between 2 and {MAX_STEPS}, got {steps}")
        a, b = parse_interpolate(request.interpolate, ch.motions)
        render_strip(ch, a, b, steps=steps, size=options.size, output=options.output,
                     overwrite=options.overwrite)
        return StripResult(options.output, steps, a, b, options.size)
    actions = parse_script(request.script, ch.motions) if request.script else []
    if request.actions and request.path is None:
        raise InputError("--action needs --path (use the script for timed actions)")
    if request.motion is not None and request.path is None:
        raise InputError("--motion needs --path (a script names its own motions)")
    run: ScriptRun | PathRun = (
        PathRun(parse_path(request.path), request.actions, request.motion)
        if request.path is not None else ScriptRun(actions))
    return render_character(ch, run, options, progress)
