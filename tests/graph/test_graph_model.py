"""A graph built from a Model measures similarity on the decoder's output (paper Sec 4.1)."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.codec.base import FitConfig
from dynsurf.graph.build import build_graph, open_input
from dynsurf.graph.similarity import motion_features, similarity_matrix
from dynsurf.model.store import load_model
from dynsurf.model.train import train_model

pytestmark = pytest.mark.slow


def test_graph_from_model_uses_decoded_meshes(low_res_sample, tmp_path):
    path = train_model(low_res_sample, tmp_path / "model", codec_name="pca",
                       config=FitConfig(latent_dim=4))
    model = load_model(path)
    src = open_input(path)
    assert src.kind == "model" and src.motions == model.motion_names
    r = build_graph(src)
    assert r.stats["source"]["kind"] == "model"
    assert r.stats["similarity"]["on"] == "decoded"
    assert r.stats["source"]["topology_hash"] == model.topology_hash
    assert r.stats["source"]["codec"] == "pca" and isinstance(r.stats["source"]["dataset"], str)
    decoded = [model.codec.decode(model.latents[m]) for m in model.motion_names]
    S_dec, _, _ = similarity_matrix(motion_features(decoded))
    np.testing.assert_allclose(r.similarity, S_dec, atol=1e-6)
    S_raw = build_graph(open_input(low_res_sample)).similarity
    assert np.abs(S_raw - S_dec).max() > 1e-3  # a 4-d PCA is visibly not the raw capture
    assert r.graph.num_nodes == sum(len(model.latents[m]) for m in model.motion_names)
