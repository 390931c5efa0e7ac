"""Skeletons: fitted from a capture, driven by motion files, turned back into the surface."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dynsurf.exports import lazy_exports

if TYPE_CHECKING:
    from dynsurf.rig.build import fit_rig
    from dynsurf.rig.drive import add_driven_motion, drive_motion
    from dynsurf.rig.make import RigParams, RigResult, make_rig
    from dynsurf.rig.motion_files import read_motion
    from dynsurf.rig.rig import Rig
    from dynsurf.rig.store import load_rig, save_rig

#: exported name -> the module that defines it (imported on first use)
_HOME = {
    "Rig": "dynsurf.rig.rig",
    "fit_rig": "dynsurf.rig.build",
    "RigParams": "dynsurf.rig.make",
    "RigResult": "dynsurf.rig.make",
    "make_rig": "dynsurf.rig.make",
    "load_rig": "dynsurf.rig.store",
    "save_rig": "dynsurf.rig.store",
    "add_driven_motion": "dynsurf.rig.drive",
    "drive_motion": "dynsurf.rig.drive",
    "read_motion": "dynsurf.rig.motion_files",
}

__all__ = [
    "Rig", "RigParams", "RigResult", "add_driven_motion", "drive_motion", "fit_rig", "load_rig",
    "make_rig", "read_motion", "save_rig",
]


#: the names above, each imported from its module on first use (dynsurf/exports.py)
__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)
