"""`dynsurf render CHARACTER --script "walk 4s, run 4s, jump" -o out.mp4`: offline synthesis,
shaded headless rendering and mesh export."""

from __future__ import annotations

from pathlib import Path

import typer

from dynsurf.errors import InputError


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise InputError(f"--size {text!r}: sides must be between 16 and 8192 pixels")
    return w, h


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
                                   help='Actions, e.g. "walk 4s, run 4s, jump, walk 2s".'),
        path: str = typer.Option(None, "--path", help='Ground path "x,y; x,y; ..." to follow.'),
        motion: str = typer.Option(None, "--motion", help="Motion that follows --path "
                                   "(default: the script's first, else the first travelling)."),
        action: list[str] = typer.Option([], "--action", help="With --path: FRACTION:MOTION, "
                                         "e.g. 0.6:jump (repeatable)."),
        interpolate: str = typer.Option(None, "--interpolate", help="Still strip of latent "
                                        "interpolation A:B, e.g. walk:10:run:5 (paper Fig 7)."),
        steps: int = typer.Option(7, "--steps", help="Meshes in an --interpolate strip."),
        fps: float = typer.Option(None, "--fps", help="Output frame rate (default: the "
                                  "character's; 60 upsamples 30 fps data)."),
        size: str = typer.Option("640x480", "--size", help="Image size WIDTHxHEIGHT."),
        export: Path = typer.Option(None, "--export", help="Also write the meshes (world "
                                    "coordinates): .npz, .pc2, .mdd, .usd/.usda, or an .obj/.ply "
                                    "folder name ending in _obj/_ply or given with a suffix."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing outputs."),
    ) -> None:
        """Render a scripted or path-following animation of a character, headless."""
        from tqdm import tqdm

        from dynsurf.bundle import load_character
        from dynsurf.synth.path_follow import parse_path
        from dynsurf.synth.player import Player
        from dynsurf.synth.script import parse_script
        from dynsurf.view.offline import (
            interpolation_strip,
            parse_interpolate,
            path_frames,
            render_run,
            script_frames,
        )
        from dynsurf.view.video import output_kind, write_frames, write_image

        w, h = parse_size(size)
        if output is None and export is None:
            raise InputError("give -o OUTPUT (video, image or frames folder) and/or --export")
        if output is not None:
            output_kind(output)  # refuse an unknown output type before any work
        if not (script or path or interpolate):
            raise InputError("nothing to render: give --script, --path or --interpolate")
        if interpolate is not None and (script or path):
            raise InputError("--interpolate makes a still strip; it does not combine with "
                             "--script/--path")
        ch = load_character(character)

        if interpolate is not None:
            if output is None or output.suffix.lower() != ".png":
                raise InputError("--interpolate writes a still: give -o STRIP.png")
            a, b = parse_interpolate(interpolate, ch.motions)
            img = interpolation_strip(ch, a, b, steps=steps,
                                      size=(w, h) if size != "640x480" else (1400, 420))
            write_image(output, img, overwrite=overwrite)
            typer.echo(f"wrote {output}: {steps} meshes from {a[0]}:{a[1]} to {b[0]}:{b[1]}")
            return

        actions = parse_script(script, ch.motions) if script else []
        start = actions[0].motion if actions else motion
        player = Player(ch, fps=fps, motion=start)
        out_fps = player.fps
        if path is not None:
            points = parse_path(path)
            gen = path_frames(player, points, parse_actions(action), motion=motion)
        else:
            if action:
                raise InputError("--action needs --path (use the script for timed actions)")
            gen = script_frames(player, actions)
        frames = list(tqdm(gen, desc="synthesise", unit="frame", leave=False, mininterval=0.5))
        if not frames:
            raise InputError("the script produced no frames")
        if export is not None:
            import numpy as np

            from dynsurf.data.formats import write_sequence

            fmt = None
            name = export.name.lower()
            for tag in ("obj", "ply"):
                if name.endswith(f"_{tag}") or export.suffix.lower() == f".{tag}":
                    fmt = tag
            written = write_sequence(
                export, np.stack([f.vertices for f in frames]), ch.faces, fmt, fps=out_fps,
                name=Path(ch.meta.get("name") or "character").stem, up_axis=ch.up_axis,
                units=ch.units,
                overwrite=overwrite,
            )
            typer.echo(f"exported {len(frames)} frames to {written[0]}")
        if output is not None:
            with tqdm(total=len(frames), desc="render", unit="frame", leave=False,
                      mininterval=0.5) as bar:
                images = render_run(ch, frames, out_fps, size=(w, h), progress=bar.update)
                if output_kind(output) == "png":
                    write_image(output, next(iter(images)), overwrite=overwrite)
                    n = 1
                else:
                    n = write_frames(output, images, out_fps, overwrite=overwrite)
            blends = sum(1 for a, b in zip(frames, frames[1:], strict=False)
                         if a.state == "play" and b.state == "blend")
            typer.echo(f"wrote {output}: {n} frames at {out_fps:g} fps, {w}x{h}, "
                       f"{blends} transition(s)")
