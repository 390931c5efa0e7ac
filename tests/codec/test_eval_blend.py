"""`dynsurf eval --json` reports the codec's blend measures under `interpolation`
(far-pair edge deviation, half-way blends of t and t+k), computed through `decode_mix`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.codec.base import Codec
from dynsurf.model.evaluate import BLEND_GAPS, blend_figures
from dynsurf.model.store import load_model
from tests.codec._datasets import build_dataset

pytestmark = pytest.mark.slow

runner = CliRunner()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, capture_source):
    return build_dataset(
        capture_source, tmp_path_factory.mktemp("ds") / "chicken",
        pieces=(slice(0, 40), slice(40, 60)), names=("walk", "turn"))


def test_eval_json_has_the_blend_measures_of_the_codecs_blend(dataset, tmp_path):
    out = tmp_path / "model"
    r = runner.invoke(app, ["train", str(dataset.path), "-o", str(out), "--latent", "12",
                            "--epochs", "2", "--opt", "bones=8", "--opt", "target=0"])
    assert r.exit_code == 0, r.output
    js = tmp_path / "eval.json"
    r = runner.invoke(app, ["eval", str(out), str(dataset.path), "--json", str(js),
                            "--hausdorff-frames", "1"])
    assert r.exit_code == 0, r.output
    assert "far-pair edge deviation" in r.output
    it = json.loads(js.read_text())["interpolation"]
    assert it["far_edge_deviation_pct"] >= 0
    for k in map(str, BLEND_GAPS):
        g = it["gaps"][k]
        assert g["pairs"] > 0
        assert g["mean_error_pct_diag"] > 0 and g["vertex_lerp_mean_error_pct_diag"] > 0
    # gap 16 needs 17 frames: only `walk` (40 frames) has pairs for it, `turn` (20) too
    assert it["gaps"]["16"]["pairs"] <= it["gaps"]["4"]["pairs"]

    # the figures are the codec's own blend (decode_mix), not the latent lerp's
    model = load_model(out)
    seq = dataset.motion("walk")
    z = model.latents["walk"]
    diag = json.loads(js.read_text())["sequences"]["walk"]["diagonal"]
    own = blend_figures(model.codec.decode_mix, seq.vertices, dataset.faces, z, diag)
    walk = json.loads(js.read_text())["sequences"]["walk"]["interpolation"]
    assert walk["far_edge_deviation_pct"] == pytest.approx(own["far_edge_deviation_pct"])
    lerp = blend_figures(lambda a, w: Codec.decode_mix(model.codec, a, w), seq.vertices,
                         dataset.faces, z, diag)
    assert not np.isclose(lerp["far_edge_deviation_pct"], own["far_edge_deviation_pct"])
