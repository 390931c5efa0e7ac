"""`dynsurf rig MODEL --skeleton true`: the sample's own DeepMimic skeleton as the rig (skin
and rest surface fitted to the model's frames for it), and the refusals around it."""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from dynsurf.rig.store import load_rig
from tests.test_untrusted_artifacts import run_cli

pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    importlib.util.find_spec("dynsurf.rig.truth") is None,
    reason="the sample's true skeleton (dynsurf.rig.truth, branch rigfit) is not merged")]


@pytest.fixture(scope="module")
def sample_model(low_res_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from dynsurf.codec.base import FitConfig
    from dynsurf.model.train import train_model

    out = tmp_path_factory.mktemp("truerig") / "model"
    return Path(train_model(low_res_sample, out, codec_name="pca",
                            config=FitConfig(latent_dim=24, seed=0)))


def test_true_skeleton_rig(sample_model: Path, low_res_sample: Path, tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    from dynsurf.data.dataset import Dataset

    true_skeleton = importlib.import_module("dynsurf.rig.truth").true_skeleton

    out = tmp_path / "true.rig"
    code, text = run_cli(capsys, "rig", sample_model, "--skeleton", "true", "-o", out)
    assert code == 0, text
    rig = load_rig(out)
    skel, poses = true_skeleton(Dataset.open(low_res_sample))
    assert rig.skeleton.names == skel.names and rig.skeleton.labelled()
    assert rig.meta["source"]["skeleton"] == "true"
    np.testing.assert_allclose(rig.motions["walk"].rotations, poses["walk"].rotations,
                               atol=1e-9)
    f = rig.meta["figures"]
    assert f["skinning_mean_pct"] < 2.0
    if rig.corrective is not None:
        assert f["pose_surface_mean_pct"] < f["skinning_mean_pct"]


def test_true_skeleton_refusals(sample_model: Path, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    code, text = run_cli(capsys, "rig", sample_model, "--skeleton", "bones", "-o", tmp_path / "r")
    assert code == 2 and "--skeleton must be fitted or true" in text
    code, text = run_cli(capsys, "rig", sample_model, "--dataset", tmp_path, "-o",
                         tmp_path / "r")
    assert code == 2 and "--dataset goes with --skeleton true" in text
    code, text = run_cli(capsys, "rig", sample_model, "--skeleton", "true", "--dataset",
                         tmp_path, "-o", tmp_path / "r")
    assert code == 2 and "not a dynsurf dataset" in text
    assert not (tmp_path / "r").exists()
