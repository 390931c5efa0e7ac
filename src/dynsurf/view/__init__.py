"""Looking at a character: the browser viewer, the headless renderer (stills, videos) and
the drive of a rigged character by a motion file."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dynsurf.exports import lazy_exports

if TYPE_CHECKING:
    from dynsurf.view.drive_job import DriveOptions, DriveResult, drive_to_files
    from dynsurf.view.render_job import (
        PathRun,
        RenderOptions,
        RenderResult,
        ScriptRun,
        render_character,
    )

#: exported name -> the module that defines it (imported on first use)
_HOME = {
    "DriveOptions": "dynsurf.view.drive_job",
    "DriveResult": "dynsurf.view.drive_job",
    "drive_to_files": "dynsurf.view.drive_job",
    "PathRun": "dynsurf.view.render_job",
    "RenderOptions": "dynsurf.view.render_job",
    "RenderResult": "dynsurf.view.render_job",
    "ScriptRun": "dynsurf.view.render_job",
    "render_character": "dynsurf.view.render_job",
}

__all__ = [
    "DriveOptions", "DriveResult", "PathRun", "RenderOptions", "RenderResult", "ScriptRun",
    "drive_to_files", "render_character",
]


#: the names above, each imported from its module on first use (dynsurf/exports.py)
__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)
