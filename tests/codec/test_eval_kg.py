"""The KG error `dynsurf eval` ships is `metrics.kg_error` (the tested formula) of the frames
it reports on: per sequence and split, and pooled over sequences."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf import metrics
from dynsurf.codec.base import FitConfig
from dynsurf.model.evaluate import BLOCK, evaluate, split_indices
from dynsurf.model.store import load_model
from dynsurf.model.train import train_model
from tests.codec._datasets import build_dataset


@pytest.mark.slow
def test_shipped_kg_is_metrics_kg_error(tmp_path, capture_source):
    # walk is longer than one decode block, so the per-block sums are pooled too
    ds = build_dataset(capture_source, tmp_path / "ds", pieces=(slice(0, BLOCK + 12),
                                                                 slice(BLOCK + 12, BLOCK + 30)),
                       names=("walk", "peck"))
    out = train_model(ds, tmp_path / "m", codec_name="pca", val_fraction=0.25,
                      config=FitConfig(latent_dim=3, seed=1))
    model = load_model(out)
    r = evaluate(model, ds, hausdorff_frames=1, interpolation_pairs=2)
    originals, recons = {}, {}
    for name in ds.motion_names:
        seq = ds.motion(name)
        originals[name] = np.asarray(seq.vertices, np.float32)
        recons[name] = model.codec.decode(model.latents[name])
        idx = split_indices(model, name, len(seq), "stored")
        for split in ("all", "train", "validation"):
            i = idx[split]
            want = metrics.kg_error(originals[name][i], recons[name][i])
            assert r["sequences"][name][split]["kg"] == pytest.approx(want, rel=1e-9), split
    pooled = metrics.kg_error(np.concatenate(list(originals.values())),
                              np.concatenate(list(recons.values())))
    assert r["overall"]["all"]["kg"] == pytest.approx(pooled, rel=1e-9)
    assert 0 < pooled < 100
