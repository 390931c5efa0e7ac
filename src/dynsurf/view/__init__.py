"""Looking at a character: the browser viewer, the headless renderer (stills, videos) and
the drive of a rigged character by a motion file."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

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
