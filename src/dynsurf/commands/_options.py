"""Checks of numeric CLI options shared by the verbs: NaN, infinities and out-of-range values
are refused with one line naming the option (InputError, exit 2), never replaced by a default
or passed on to fail later."""

from __future__ import annotations

import math

from dynsurf.errors import InputError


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
