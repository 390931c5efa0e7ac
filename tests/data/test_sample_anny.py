"""The faster parser used for anny's first build gives exactly anny's own result."""

from __future__ import annotations

import gzip
from pathlib import Path

import anny
import pytest
import roma
import torch
from anny.models import full_model

from dynsurf.data.sample.anny_speedup import faster_first_build, load_blend_shape

TARGETS = Path(anny.__file__).parent / "data" / "mpfb2" / "targets"


def _world() -> roma.Linear:
    # the transformation anny's load_data applies (decimetres, Y up -> metres, Z up)
    return roma.Linear(0.1 * roma.euler_to_rotmat("X", [90], degrees=True,
                                                  dtype=torch.float64))[None]


@pytest.mark.parametrize("target", [
    "macrodetails/universal-female-young-averagemuscle-averageweight.target.gz",  # no offsets
    "macrodetails/universal-male-old-maxmuscle-maxweight.target.gz",
    "macrodetails/height/female-young-averagemuscle-averageweight-maxheight.target.gz",
    "buttocks/buttocks-volume-incr.target.gz",
    "legs/l-upperleg-fat-decr.target.gz",
])
def test_same_blend_shape_as_anny(target: str) -> None:
    path = TARGETS / target
    assert path.is_file(), path
    n = 19158  # vertices of anny's base mesh
    ref = full_model.load_blend_shape(str(path), n, _world(), torch.float64)
    new = load_blend_shape(str(path), n, _world(), torch.float64)
    assert torch.equal(ref, new)


def test_malformed_target_is_an_error(tmp_path) -> None:
    p = tmp_path / "bad.target.gz"
    p.write_bytes(gzip.compress(b"0 0.1 0.2 0.3\n99999 0.1 0.2 0.3\n"))
    with pytest.raises(ValueError, match="malformed"):
        load_blend_shape(str(p), 100, _world(), torch.float64)


def test_patch_is_scoped() -> None:
    original = full_model.load_blend_shape
    with faster_first_build() as used:
        assert used and full_model.load_blend_shape is load_blend_shape
    assert full_model.load_blend_shape is original
