"""Synthesis drivers: a parsed script ("walk 4s, run 4s, jump") or a ground path becomes a
stream of Player frames, capped at `MAX_SECONDS` of output. The offline renderer
(`dynsurf.view.offline`, `dynsurf.view.render_job`), `dynsurf demo` and the web player's
parity tests play runs through these; the JS port mirrors them in deploy/web/js/script.js."""

from __future__ import annotations

import math
import weakref
from collections.abc import Iterable, Iterator, Sequence

import numpy as np

from dynsurf.errors import InputError
from dynsurf.progress import warn
from dynsurf.synth.path_follow import Polyline
from dynsurf.synth.player import Player, PlayerFrame
from dynsurf.synth.script import Action

#: the longest run one render makes (seconds of output)
MAX_SECONDS = 600.0
#: steer notes already said per character (a render plays its script twice: survey, frames),
#: by the character's id (a Character is a dataclass: unhashable, so no WeakKeyDictionary),
#: each entry dropped when its character is collected
_SAID: dict[int, set[str]] = {}


def _say_once(character: object, message: str) -> None:
    """Warn `message` (stderr) unless it was already said for this character."""
    said = _SAID.get(id(character))
    if said is None:
        said = set()
        try:
            weakref.finalize(character, _SAID.pop, id(character), None)
            _SAID[id(character)] = said
        except TypeError:  # not weak-referenceable: nothing to key it by, say it
            pass
    if message not in said:
        said.add(message)
        warn(message)


def script_frames(player: Player, actions: Sequence[Action]) -> Iterator[PlayerFrame]:
    """Play a parsed script. Action i requests its motion (the transition counts towards its
    duration); without a duration it plays until the motion has shown a clip's length of
    frames (blend into it included), or until the clip ends and playback leaves it. A steer
    action steers for its duration, its heading relative to the character's heading when
    the script starts; a speed clamped to the family's range is said once (stderr)."""
    ch = player.character
    longest = max(ch.frames(m) for m in ch.motions)
    base = player.heading  # degrees: what steer headings are relative to
    said = len(player.steer_notes)
    for i, act in enumerate(actions):
        if act.kind in ("steer", "stop"):
            if act.kind == "steer":
                player.steer(act.speed, base + act.heading)
            else:
                player.stop()
            for note in player.steer_notes[said:]:
                _say_once(ch, f"script action {i + 1}: {note}")
            said = len(player.steer_notes)
            for _ in range(act.duration_frames(player.fps) or 0):
                yield player.step()
            continue
        if i > 0 or player.current_motion != act.motion:
            player.request(act.motion)
        n = act.duration_frames(player.fps)
        if n is not None:
            for _ in range(n):
                yield player.step()
            continue
        length = max(1, round(ch.frames(act.motion) * player.fps / player.source_fps))
        cap = int(math.ceil(6 * longest * player.fps / player.source_fps)) + length + 10
        shown = 0
        for _ in range(cap):
            f = player.step()
            yield f
            if f.motion == act.motion:
                shown += 1
            elif shown:
                break  # the clip ended and playback left it
            if shown >= length:
                break
        else:
            raise InputError(
                f"script action {i + 1} ({act.motion!r}): the motion was not reached and played "
                f"within {cap} frames (is it reachable in the graph?)"
            )


def path_frames(player: Player, points: np.ndarray, actions: Sequence[tuple[float, str]] = (),
                motion: str | None = None, max_seconds: float | None = None
                ) -> Iterator[PlayerFrame]:
    """Follow a ground polyline `points` `(K, 2)` until its end (or a time cap well beyond the
    expected time); `actions` are (fraction of the path, motion) pairs."""
    player.follow(points, actions, motion=motion)
    expected = player.path_seconds() or 0.0
    if not math.isfinite(expected) or expected > MAX_SECONDS:
        m = motion or player.current_motion
        raise InputError(
            f"the path is {Polyline(points).length:.4g} long: at {m!r}'s speed "
            f"({player.speed(m):.3g}/s) it takes about {expected:.3g} s, more than the "
            f"{MAX_SECONDS:g} s one render makes")
    limit = max_seconds or (3.0 * expected + 10.0)
    for _ in range(int(limit * player.fps)):
        yield player.step()
        if player.path_done:
            return
    raise InputError(f"the character did not reach the end of the path within {limit:.0f} s")


def max_frames(fps: float, max_seconds: float = MAX_SECONDS) -> int:
    """Output frames in `max_seconds` at `fps`: the most one render makes."""
    return int(math.ceil(max_seconds * fps))


def limit_frames(frames: Iterable[PlayerFrame], fps: float,
                 max_seconds: float = MAX_SECONDS) -> Iterator[PlayerFrame]:
    """Pass `frames` through, refusing the run once it passes `max_seconds` of output."""
    limit = max_frames(fps, max_seconds)
    for n, f in enumerate(frames, start=1):
        if n > limit:
            raise InputError(
                f"the animation runs longer than {max_seconds:g} s ({limit} frames at {fps:g} "
                "fps), the most one render makes: shorten the script or path")
        yield f
