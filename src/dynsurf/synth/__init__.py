"""Playing a character: the Player state machine and what drives it (scripts, paths)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dynsurf.exports import lazy_exports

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


#: the names above, each imported from its module on first use (dynsurf/exports.py)
__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)
