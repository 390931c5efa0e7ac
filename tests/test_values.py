"""The one spec of each incoming value (dynsurf.values): every entry refuses a value with the
same words, before any work."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from dynsurf.commands._options import check_capture_fps, check_fps
from dynsurf.data.dataset import Dataset
from dynsurf.data.importer import import_motions
from dynsurf.errors import InputError, InvalidValueError
from dynsurf.manifest import FPS, SchemaError
from dynsurf.values import CAPTURE_FPS, OUTPUT_FPS, check_up_axis, valid_name


@pytest.mark.parametrize("fps", [20000.0, 0.0, -1.0, math.nan, math.inf])
def test_a_capture_rate_is_refused_alike_at_every_entry(tmp_path: Path, fps: float) -> None:
    """`dynsurf import --fps 20000` passed the CLI and importer checks (> 0), read the whole
    input and failed in Dataset.build with other words; now each entry says the same."""
    words = f"must be {CAPTURE_FPS.wanted()}, got {fps:g}"
    missing = tmp_path / "never_read.npz"  # the check comes before the input is looked at
    calls = [
        ("--fps", lambda: check_capture_fps(fps)),
        ("fps", lambda: import_motions([missing], tmp_path / "ds", fps=fps)),
        ("fps", lambda: Dataset.build(tmp_path / "ds", np.zeros((1, 3)), 3,
                                      fps=fps).__enter__()),
    ]
    for name, call in calls:
        with pytest.raises(InputError) as e:
            call()
        assert str(e.value) == f"{name} {words}"
    with pytest.raises(SchemaError, match=f"fps: must be {CAPTURE_FPS.wanted()}"):
        FPS(fps, "fps")
    assert not (tmp_path / "ds").exists()


def test_the_bounds_are_the_specs() -> None:
    assert CAPTURE_FPS.ok(10_000) and not CAPTURE_FPS.ok(10_000.5) and not CAPTURE_FPS.ok(0)
    assert CAPTURE_FPS.ok(0.5) and not CAPTURE_FPS.ok(True) and not CAPTURE_FPS.ok("30")
    assert OUTPUT_FPS.ok(1) and OUTPUT_FPS.ok(240) and not OUTPUT_FPS.ok(0.5)
    assert not OUTPUT_FPS.ok(241)
    check_fps(240)
    with pytest.raises(InputError, match=r"^--fps must be between 1 and 240, got 500$"):
        check_fps(500)
    with pytest.raises(InvalidValueError, match="up axis must be x, y or z, got 'w'"):
        check_up_axis("w")
    assert valid_name("walk_1.b") and not valid_name("../x") and not valid_name(".hidden")
