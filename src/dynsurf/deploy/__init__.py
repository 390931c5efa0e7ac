"""Deploying a character outside dynsurf: glTF/GLB export and the static web player."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from dynsurf.errors import OutputError
from dynsurf.exports import lazy_exports

if TYPE_CHECKING:
    from dynsurf.deploy.export import export_character
    from dynsurf.deploy.glb import GltfExport, export_gltf
    from dynsurf.deploy.site import SiteSizes, write_site

#: exported name -> the module that defines it (imported on first use)
_HOME = {
    "export_character": "dynsurf.deploy.export",
    "GltfExport": "dynsurf.deploy.glb",
    "export_gltf": "dynsurf.deploy.glb",
    "SiteSizes": "dynsurf.deploy.site",
    "write_site": "dynsurf.deploy.site",
}

__all__ = [
    "GltfExport", "SiteSizes", "check_outside_bundle", "export_character", "export_gltf",
    "write_site",
]


#: the names above, each imported from its module on first use (dynsurf/exports.py)
__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)


def check_outside_bundle(output: str | Path, bundle: str | Path) -> None:
    """Refuse (`OutputError`) an output at or inside the character bundle it is made from: a
    bundle loads only the files its manifest lists, so anything written there would leave the
    character refusing to load."""
    out, root = Path(output).resolve(), Path(bundle).resolve()
    if out == root or root in out.parents:
        raise OutputError(f"is inside the character bundle {bundle} it is made from (a bundle "
                          "holds only the files it lists: it would no longer load); write it "
                          "elsewhere", path=output)
