"""Playing a character: the Player state machine and what drives it (scripts, paths)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dynsurf.synth.drivers import path_frames, script_frames
    from dynsurf.synth.player import Player, PlayerFrame
    from dynsurf.synth.script import parse_script

#: exported name -> the module that defines it (imported on first use)
_HOME = {
    "Player": "dynsurf.synth.player",
    "PlayerFrame": "dynsurf.synth.player",
    "parse_script": "dynsurf.synth.script",
    "path_frames": "dynsurf.synth.drivers",
    "script_frames": "dynsurf.synth.drivers",
}

__all__ = ["Player", "PlayerFrame", "parse_script", "path_frames", "script_frames"]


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
