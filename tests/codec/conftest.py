"""The codec tests' data source: every test that builds a dataset with
`tests.codec._datasets.build_dataset` runs on the real capture (skipped without it) and on its
synthetic stand-in (tests/synthetic.py), so a fresh machine still trains and evaluates."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module", params=[pytest.param("real", marks=pytest.mark.slow), "synthetic"])
def capture_source(request: pytest.FixtureRequest) -> str:
    return str(request.param)
