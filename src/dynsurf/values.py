"""The values that come into dynsurf from outside -- a capture frame rate, an output frame
rate, an up axis, a length unit, a motion name -- each with its one spec.

A value is checked once, where it enters (a CLI option in commands/_options.py, a library
call's argument, a field of an imported file, a manifest field through the schemas of
`dynsurf.manifest`), with the spec here, and trusted afterwards; every entry refuses it with
the same message. The web page's URL bound is the output rate written into the site assets
from `OUTPUT_FPS`.

This module is the bottom layer's: it imports only `dynsurf.errors`."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from dynsurf.errors import InputError, InvalidValueError


@dataclass(frozen=True)
class NumberSpec:
    """A finite number in [lo, hi] ((lo, hi] when `lo_open`); `reason` says why the bounds."""

    what: str
    lo: float
    hi: float
    lo_open: bool = False
    reason: str = ""

    def ok(self, value: object) -> bool:
        """Whether `value` is a number (not a bool or a string) inside the bounds."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        v = float(value)
        return math.isfinite(v) and (v > self.lo if self.lo_open else v >= self.lo) \
            and v <= self.hi

    def wanted(self) -> str:
        """The bounds in words, as every refusal states them."""
        if self.lo_open:
            return f"more than {self.lo:g} and at most {self.hi:g}"
        return f"between {self.lo:g} and {self.hi:g}"

    def check(self, value: object, name: str | None = None, *,
              path: str | Path | None = None,
              error: type[InputError] = InvalidValueError) -> float:
        """`value` as a float, or one `error` "NAME must be ..., got VALUE" naming `name` (the
        option or argument: "--fps", "fps"; default `what`). The default, InvalidValueError,
        is also a ValueError, as a library argument's should be; a file reader whose handler
        turns its parser's ValueErrors into "unreadable" passes `InputError`."""
        if self.ok(value):
            return float(value)  # type: ignore[arg-type]  # ok() checked it is a number
        got = f"{value:g}" if isinstance(value, int | float) and not isinstance(value, bool) \
            else f"{value!r:.40}"
        raise error(f"{name or self.what} must be {self.wanted()}, got {got}", path=path)


#: the rate a motion was captured at (a dataset's, model's, graph's, character's, rig's
#: `fps`). The fastest motion-capture cameras record a few thousand frames a second;
#: 10,000 keeps every real capture and refuses a typo (a second of motion at 1e9 fps would be
#: a billion frames, and a Player stepping at it freezes)
CAPTURE_FPS = NumberSpec("fps", 0.0, 10_000.0, lo_open=True, reason=(
    "positive; at most 10,000: beyond the fastest capture, a typo"))

#: the rate frames are drawn or written at (`play`, `render`, the Player, the web page's
#: `?fps=`). Displays refresh at most 240 times a second, so a frame drawn faster is never
#: seen; below 1 fps it is a slide show, not playback
OUTPUT_FPS = NumberSpec("output fps", 1.0, 240.0, reason=(
    "1 to 240: the fastest displays refresh at 240 Hz"))

#: the names of the up axis every artifact records (parsing and use: dynsurf.data.axes)
UP_AXES = ("x", "y", "z")

#: a length unit as recorded ("m", "cm", "mm", "inch", ...): free text, but short
MAX_UNITS_CHARS = 100

#: a motion name: it becomes a file or folder name, so no separators, no leading dot (hence
#: no `..`), at most 200 characters
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,199}")  # used with fullmatch


def valid_name(name: object) -> bool:
    """Whether `name` is a motion name (`NAME_RE`): safe as a file name."""
    return isinstance(name, str) and NAME_RE.fullmatch(name) is not None


def check_motion_name(name: str) -> str:
    """`name` if it is a motion name (`valid_name`), else one `InputError` saying the rule."""
    if not valid_name(name):
        raise InputError(
            f"invalid motion name {name!r}: use letters, digits, '_', '-', '.' "
            "(starting with a letter or digit)"
        )
    return name


def check_up_axis(value: object, name: str = "up axis") -> str:
    """"x", "y" or "z", else one `InvalidValueError` naming `name` (the CLI's lenient spelling,
    "+Z", is `dynsurf.data.axes.parse_up_axis`, which ends here)."""
    if value not in UP_AXES:
        raise InvalidValueError(f"{name} must be x, y or z, got {value!r:.40}")
    return str(value)


def check_units(value: object, name: str = "units") -> str:
    """A length unit: a non-empty string of at most `MAX_UNITS_CHARS` characters."""
    if not isinstance(value, str) or not value or len(value) > MAX_UNITS_CHARS \
            or not value.isprintable():
        raise InvalidValueError(f"{name} must be a short unit name such as m or cm, got "
                                f"{value!r:.40}")
    return value
