"""Skeletons: fitted from a capture, driven by motion files, turned back into the surface."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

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


def __getattr__(name: str) -> Any:
    """An exported name, from its module on first use (then cached here)."""
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
