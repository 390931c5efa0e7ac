"""Shared fixtures. Real captured data lives in ../shared/data beside the repository."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Directory of the real capture .npz files; their absence is an error, not a skip."""
    if not (SHARED_DATA / "samba.npz").is_file():
        raise RuntimeError(f"real test data not found at {SHARED_DATA} (see README: shared/data)")
    return SHARED_DATA


def load_capture(name: str, frames: slice | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (T,N,3) float32, faces (F,3) int32) of a real capture, optionally sliced."""
    with np.load(SHARED_DATA / f"{name}.npz") as z:
        v = z["vertices"]
        f = z["faces"]
    if frames is not None:
        v = v[frames]
    return np.ascontiguousarray(v, dtype=np.float32), f.astype(np.int32)


SAMPLE_CLIPS = "walk,run,jump,dance_a"


@pytest.fixture(scope="session")
def low_res_sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The built-in sample dataset (`dynsurf sample`) at low resolution (1,229 vertices) with
    clips walk, run, jump, dance_a, built once per test session. Treat it as read-only."""
    from dynsurf.data.sample.generate import build_sample

    out = tmp_path_factory.mktemp("sample") / "low_res_sample"
    return build_sample(out, clips=SAMPLE_CLIPS, resolution="low")
