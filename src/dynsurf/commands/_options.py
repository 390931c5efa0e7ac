"""Options and hints shared by the verbs (each verb module imports only this one from
commands/): numeric checks — NaN, infinities and out-of-range values are refused with one line
naming the option (InputError, exit 2), never replaced by a default or passed on to fail
later — image sizes, capture and output frame rates (their specs: dynsurf.values), and how
to open a written site."""

from __future__ import annotations

import math
from pathlib import Path

from dynsurf.errors import InputError
from dynsurf.values import CAPTURE_FPS, OUTPUT_FPS


def check_number(flag: str, value: float | None, *, low: float | None = None,
                 high: float | None = None, low_open: bool = False) -> None:
    """Refuse a non-finite `value`, or one outside [low, high] ((low, high] if `low_open`).
    None (option not given) passes."""
    if value is None:
        return
    ok = math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value <= high
    if ok:
        return
    if low is not None and high is not None:
        want = (f"more than {low:g} and at most {high:g}" if low_open
                else f"between {low:g} and {high:g}")
    elif low is not None:
        want = f"more than {low:g}" if low_open else f"at least {low:g}"
    elif high is not None:
        want = f"at most {high:g}"
    else:
        want = "a finite number"
    raise InputError(f"{flag} must be {want}, got {value:g}")


#: bounds of rendered and played output (stated in --help): frame rate (the one spec,
#: `dynsurf.values.OUTPUT_FPS`), image size
MIN_FPS, MAX_FPS = OUTPUT_FPS.lo, OUTPUT_FPS.hi
MIN_SIDE, MAX_SIDE = 16, 3840
MAX_PIXELS = 3840 * 2160


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    if not (MIN_SIDE <= w <= MAX_SIDE and MIN_SIDE <= h <= MAX_SIDE) or w * h > MAX_PIXELS:
        raise InputError(f"--size {text!r}: sides must be between {MIN_SIDE} and {MAX_SIDE} "
                         f"pixels, and at most {MAX_SIDE}x2160 in all")
    return w, h


def check_fps(fps: float | None) -> None:
    """An output frame rate (`play`, `render`): `values.OUTPUT_FPS`, as the Player checks it."""
    if fps is not None:
        OUTPUT_FPS.check(fps, "--fps")


def check_capture_fps(fps: float | None) -> None:
    """A capture frame rate (`import`, `sample`): `values.CAPTURE_FPS`, as the importer,
    `Dataset.build` and every manifest check it."""
    if fps is not None:
        CAPTURE_FPS.check(fps, "--fps")


def open_hint(site: Path) -> str:
    """How to look at a written site locally."""
    return (f"open it: python3 -m http.server -b 127.0.0.1 -d {site} 8000, then "
            "http://127.0.0.1:8000/ "
            "(any static host works, e.g. GitHub Pages; ?count=10 draws a crowd)")
