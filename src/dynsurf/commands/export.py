"""`dynsurf export DATASET -o OUT --format ...`: dataset motions to animated-mesh files;
`dynsurf export CHARACTER -o character.glb`: a character bundle as one glTF 2.0 file."""

from __future__ import annotations

from pathlib import Path

import typer

from dynsurf.data import formats
from dynsurf.errors import InputError
from dynsurf.progress import bar, info, quiet_option


def _dataset_formats() -> str:
    """"obj, ply, ... or usd": the formats a dataset exports to (from the format registry)."""
    w = formats.names("write")
    return ", ".join(w[:-1]) + " or " + w[-1]


def _export_character(character: Path, output: Path, fmt: str | None, representation: str,
                      targets: str, overwrite: bool, rig: bool = False) -> None:
    from dynsurf.deploy.export import export_character
    from dynsurf.deploy.glb import GltfExport

    out = export_character(character, output, fmt=fmt, representation=representation,
                           targets=targets, rig=rig, overwrite=overwrite)
    paths = ", ".join(str(p) for p in out.paths)
    if not isinstance(out, GltfExport):
        info(f"wrote {paths} ({out.bytes:,} bytes; rig of "
             f"{len(out.joints)} joints, {out.morph_targets} corrective target(s); "
             f"{len(out.animations)} animation(s): {', '.join(out.animations)})")
        return
    kind = out.representation + (f", {out.targets} targets" if out.representation == "morph"
                                 else "")
    info(f"wrote {paths} ({out.bytes:,} bytes; {kind}; "
         f"{len(out.animations)} animation(s): {', '.join(out.animations)})")


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export(
        source: Path = typer.Argument(..., help="Dataset directory, or character bundle "
                                      "(exported as glTF)."),
        output: Path = typer.Option(..., "-o", "--output", help="File, or folder for obj/ply "
                                    "and for several motions; for a character a .glb or "
                                    ".gltf file."),
        fmt: str = typer.Option(None, "--format", "-f",
                                help=f"Dataset: {_dataset_formats()} (required). "
                                "Character: glb or gltf (default: from the suffix of OUT)."),
        motion: list[str] = typer.Option(None, "--motion", "--sequence", help="Motion to "
                                         "export (repeatable; default: all; --sequence is its "
                                         "old name)."),
        centred: bool = typer.Option(False, "--centred", help="Write centred positions (root "
                                     "trajectory not re-applied)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists "
                                       "(a folder only if it holds an earlier export)."),
        no_template: bool = typer.Option(False, "--no-template", help="pc2/mdd: do not write "
                                         "the template mesh OUT.obj (walk.pc2.obj)."),
        representation: str = typer.Option("auto", "--representation", help="Character: skin "
                                            "(default codec), morph (PCA; the default codec "
                                            "expanded) or auto."),
        targets: str = typer.Option("float32", "--targets", help="Character as morph targets "
                                    "(and --rig's correctives): float32 (exact), int16 or int8 "
                                    "(KHR_mesh_quantization, smaller, not exact)."),
        rig: bool = typer.Option(False, "--rig", help="Character: export its skeleton (from "
                                 "`dynsurf bundle --rig`) as a rigged glTF: one node per joint, "
                                 "captured motions as joint animation, correctives as morph "
                                 "targets."),
        quiet: bool = quiet_option(),
    ) -> None:
        """Export a dataset as animated-mesh files (`--format`), or a character as glTF
        (.glb / .gltf), atomically."""
        # a character bundle, or a glTF target (only characters export to glTF: a source that
        # is not one is refused as such, not asked for a dataset --format)
        gltf_target = (fmt or output.suffix.lower().lstrip(".")) in ("glb", "gltf")
        from dynsurf.identity import kind_of

        if kind_of(source, ("character",)) == "character" or gltf_target:
            _export_character(source, output, fmt, representation, targets, overwrite, rig)
            return
        if rig:
            raise InputError("--rig exports a character bundle's skeleton as glTF; this is "
                             "not a character bundle", path=source)
        from dynsurf.data.dataset import Dataset
        from dynsurf.data.exporter import export_dataset

        if fmt is None:
            raise InputError("--format is required to export a dataset (one of: "
                             f"{', '.join(formats.names('write'))})", path=source)
        ds = Dataset.open(source)
        names = motion or ds.motion_names
        total = sum(ds.motion_meta(n).frames for n in names if n in ds.motion_names)
        with bar("export", total=total) as task:
            paths = export_dataset(ds, output, fmt, motions=motion or None,
                                   centred=centred, overwrite=overwrite,
                                   template=not no_template, progress=task.advance)
        # one motion to a file: the file written (OUT may have got the format's suffix)
        to_file = not formats.get_format(fmt, "write").writes_folder
        where = paths[0] if len(names) == 1 and paths and to_file else output
        info(f"wrote {len(names)} motion(s) to {where}"
                   f" ({len(paths)} {'path' if len(paths) == 1 else 'paths'})")
