"""`dynsurf render CHARACTER --script "walk 4s, run 4s, jump" -o out.mp4`: offline synthesis,
shaded headless rendering and mesh export."""

from __future__ import annotations

from pathlib import Path

import typer

from dynsurf.commands._options import (
    MAX_FPS,
    MAX_SIDE,
    MIN_FPS,
    MIN_SIDE,
    check_fps,
    parse_size,
)
from dynsurf.errors import InputError
from dynsurf.progress import info, quiet_option

#: most meshes in an --interpolate strip, as --help states it (view/render_job.py holds the
#: rule; not imported from there so that --help loads no renderer; a test keeps them equal)
MAX_STEPS = 64


def parse_actions(items: list[str]) -> list[tuple[float, str]]:
    out = []
    for it in items:
        frac, sep, motion = it.partition(":")
        try:
            f = float(frac.rstrip("%")) / (100.0 if frac.endswith("%") else 1.0)
        except ValueError:
            f = -1.0
        if not sep or not motion.strip() or not 0.0 <= f <= 1.0:
            raise InputError(f"--action {it!r}: expected FRACTION:MOTION, e.g. 0.6:jump or "
                             "60%:jump")
        out.append((f, motion.strip()))
    return out


def register(app: typer.Typer) -> None:
    @app.command("render")
    def render(
        character: Path = typer.Argument(..., help="Character bundle (from `dynsurf bundle`)."),
        output: Path = typer.Option(None, "-o", "--output",
                                    help="out.mp4, out.gif, still.png or a folder for PNG frames."),
        script: str = typer.Option(None, "--script",
                                   help='Actions, e.g. "walk 4s, run 4s, jump, steer 1.5 90 4s" '
                                   '(docs/steering.md).'),
        path: str = typer.Option(None, "--path", help='Ground path "x,y; x,y; ..." to follow.'),
        motion: str = typer.Option(None, "--motion", help="Motion that follows --path "
                                   "(default: the first that travels)."),
        action: list[str] = typer.Option([], "--action", help="With --path: FRACTION:MOTION, "
                                         "e.g. 0.6:jump (repeatable)."),
        interpolate: str = typer.Option(None, "--interpolate", help="Still strip of the "
                                        "codec's blend from A to B, e.g. walk:10:run:5 (paper "
                                        "Fig 7; bone space for the default codec)."),
        steps: int = typer.Option(None, "--steps", help="Meshes in an --interpolate strip "
                                  f"(2 to {MAX_STEPS}; default 7)."),
        fps: float = typer.Option(None, "--fps", help="Output frame rate, "
                                  f"{MIN_FPS:g} to {MAX_FPS:g} (default: the character's; 60 "
                                  "upsamples 30 fps data; a GIF plays at most 50)."),
        size: str = typer.Option(None, "--size", help="Image size WIDTHxHEIGHT, sides "
                                 f"{MIN_SIDE} to {MAX_SIDE}, at most {MAX_SIDE}x2160 in all "
                                 "(default 640x480, an --interpolate strip 1400x420; an .mp4 "
                                 "needs even sides: odd ones are rounded down)."),
        export: Path = typer.Option(None, "--export", help="Also write the meshes (world "
                                    "coordinates): .npz, .pc2, .mdd, .usd/.usda, or an .obj/.ply "
                                    "folder name ending in _obj/_ply or given with a suffix."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing outputs."),
        quiet: bool = quiet_option(),
    ) -> None:
        """Render a scripted or path-following animation of a character, headless.

        One render makes at most 10 minutes of animation; frames are streamed to the
        encoder, so memory does not grow with its length."""
        run_render(character, output=output, script=script, path=path, motion=motion,
                   action=action, interpolate=interpolate, steps=steps, fps=fps, size=size,
                   export=export, overwrite=overwrite)


def run_render(character: Path, *, output: Path | None, script: str | None, path: str | None,
               motion: str | None, action: list[str], interpolate: str | None,
               steps: int | None,
               fps: float | None, size: str | None, export: Path | None,
               overwrite: bool) -> None:
    """The `render` verb (module level so that its memory can be measured in-process): the
    flags mapped onto `view.render_job.render_request`, and its result printed."""
    from dynsurf.progress import bars
    from dynsurf.view.render_job import RenderOptions, RenderRequest, StripResult, render_request

    check_fps(fps)
    # no --size: 640x480, or the wide default of an --interpolate strip
    w, h = parse_size(size or ("1400x420" if interpolate is not None else "640x480"))
    options = RenderOptions(output=output, export=export, size=(w, h), fps=fps,
                            overwrite=overwrite)
    request = RenderRequest(script=script, path=path, motion=motion,
                            actions=tuple(parse_actions(action)), interpolate=interpolate,
                            steps=steps)
    with bars() as shown:
        result = render_request(character, request, options,
                                lambda stage, total=None: shown.add(stage, total).advance)
    if isinstance(result, StripResult):
        (a, b), (sw, sh) = (result.a, result.b), result.size
        info(f"wrote {result.output}: {result.steps} meshes from {a[0]}:{a[1]} to "
             f"{b[0]}:{b[1]}, {sw}x{sh}")
        return
    if result.exported is not None:
        info(f"exported {result.frames} frames to {result.exported}")
    if result.output is None or result.size is None:
        return
    n, (rw, rh) = result.frames, result.size
    info(f"wrote {result.output}: {n} frame{'s' if n != 1 else ''} at {result.fps:g} fps, "
         f"{rw}x{rh}{''.join(result.notes)}, {result.transitions} transition(s)"
         + (" (a still of the first frame)" if result.kind == "png" else ""))
