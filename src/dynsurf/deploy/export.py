"""`export_character`: the glTF stage as one library call, from a character bundle directory
to a .glb / .gltf (`dynsurf export CHARACTER`). It owns the stage's option rules (the
suffix checked before anything loads, the morph-target types, the representation, and that
`rig` exports the skeleton instead of a representation), then loads the bundle once and
writes through `export_gltf` or, with `rig`, `export_character_rig`."""

from __future__ import annotations

from pathlib import Path
from typing import cast

from dynsurf.bundle import load_character
from dynsurf.deploy.glb import GltfExport, Representation, TargetType, export_gltf, gltf_format
from dynsurf.deploy.glb_rig import RigGltfExport, export_character_rig
from dynsurf.errors import InputError

__all__ = ["REPRESENTATIONS", "TARGETS", "export_character"]

TARGETS = ("float32", "int16", "int8")
REPRESENTATIONS = ("auto", "skin", "morph")


def export_character(character: str | Path, output: str | Path, *, fmt: str | None = None,
                     representation: str = "auto", targets: str = "float32",
                     rig: bool = False, overwrite: bool = False) -> GltfExport | RigGltfExport:
    """Write the character bundle `character` as glTF to `output` (`fmt`: glb or gltf;
    default from the suffix): its surface animation (`GltfExport`) or, with `rig`, its
    skeleton as a rigged glTF (`RigGltfExport`). One InputError for a bad option, before
    the bundle is read."""
    output = Path(output)
    gltf_format(output, fmt)  # refuse a wrong suffix before loading anything
    if targets not in TARGETS:
        raise InputError(f"--targets must be float32, int16 or int8, got {targets!r}")
    if rig:
        if representation != "auto":
            raise InputError("--rig exports the character's skeleton; --representation "
                             "applies to the export without --rig")
        return export_character_rig(load_character(character), output, fmt=fmt,
                                    targets=cast(TargetType, targets), overwrite=overwrite)
    if representation not in REPRESENTATIONS:
        raise InputError(f"--representation must be auto, skin or morph, got {representation!r}")
    return export_gltf(load_character(character), output, fmt=fmt,
                       representation=cast(Representation, representation),
                       targets=cast(TargetType, targets), overwrite=overwrite)
