"""`dynsurf train` and `dynsurf eval` end to end on a small real dataset."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.errors import InputError, TopologyMismatchError
from dynsurf.model.store import load_model
from tests.codec._datasets import build_dataset

pytestmark = pytest.mark.slow

runner = CliRunner()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, capture_source):
    return build_dataset(
        capture_source, tmp_path_factory.mktemp("ds") / "chicken",
        pieces=(slice(0, 24), slice(24, 40)), names=("walk", "turn"))


def test_train_then_eval_with_json_and_report(dataset, tmp_path):
    out = tmp_path / "model"
    r = runner.invoke(app, ["train", str(dataset.path), "-o", str(out), "--codec", "ae",
                            "--latent", "4", "--epochs", "3", "--seed", "1", "--holdout", "turn",
                            "--opt", "optimizer=adam", "--opt", "hidden=32,16",
                            "--keep-checkpoint"])  # kept to extend the run below
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output
    m = load_model(out)
    assert m.codec_name == "ae" and m.split["holdout"] == ["turn"]
    assert m.meta["training"]["epochs"] == 3 and len(m.meta["training"]["history"]) == 3
    assert (tmp_path / "model.checkpoint.pt").is_file()

    js, rep = tmp_path / "eval.json", tmp_path / "report"
    r = runner.invoke(app, ["eval", str(out), str(dataset.path), "--json", str(js),
                            "--report", str(rep), "--hausdorff-frames", "2"])
    assert r.exit_code == 0, r.output
    res = json.loads(js.read_text())
    assert res["schema"] == "dynsurf.eval" and res["codec"] == "ae"
    walk = res["sequences"]["walk"]
    for key in ("mean_error", "mean_error_pct_diag", "max_error_pct_diag", "hausdorff", "kg"):
        assert walk["validation"][key] > 0
    assert res["sequences"]["turn"]["holdout"]["frames"] == 16
    for key in ("total_bytes", "raw_float32_bytes", "ratio_raw", "ratio_obj"):
        assert res["sizes"][key] > 0
    assert res["interpolation"]["mean_error"] > 0
    md = (rep / "report.md").read_text()
    assert "heatmap.png" in md and (rep / "heatmap.png").stat().st_size > 1000
    assert (rep / "interpolation.png").stat().st_size > 1000

    # --resume continues that run (3 more epochs) and replaces the model it wrote
    r = runner.invoke(app, ["train", str(dataset.path), "-o", str(out), "--codec", "ae",
                            "--latent", "4", "--epochs", "6", "--seed", "1", "--holdout", "turn",
                            "--opt", "optimizer=adam", "--opt", "hidden=32,16", "--resume"])
    assert r.exit_code == 0, r.output
    m2 = load_model(out)
    assert m2.meta["training"]["epochs"] == 6 and m2.meta["training"]["resumed_from_epoch"] == 3
    assert [h["epoch"] for h in m2.meta["training"]["history"]] == list(range(1, 7))

    r = runner.invoke(app, ["info", str(out), "--json"])
    assert r.exit_code == 0 and json.loads(r.output)["codec"] == "ae"


def test_train_is_deterministic_for_a_seed(dataset, tmp_path):
    import numpy as np

    args = [str(dataset.path), "--codec", "paper", "--latent", "3", "--epochs", "2",
            "--threads", "1", "--opt", "hidden=16,8", "--seed", "7"]
    for name in ("a", "b"):
        r = runner.invoke(app, ["train", *args, "-o", str(tmp_path / name)])
        assert r.exit_code == 0, r.output
    a, b = load_model(tmp_path / "a"), load_model(tmp_path / "b")
    assert a.split == b.split
    for n in a.motion_names:
        np.testing.assert_array_equal(a.latents[n], b.latents[n])


def test_clear_errors(dataset, tmp_path, capture_source):
    r = runner.invoke(app, ["train", str(dataset.path), "-o", str(tmp_path / "m"),
                            "--codec", "nope"])
    assert isinstance(r.exception, InputError) and "unknown codec" in str(r.exception)
    r = runner.invoke(app, ["train", str(dataset.path), "-o", str(tmp_path / "m"),
                            "--codec", "ae", "--resume"])
    assert isinstance(r.exception, InputError) and "no checkpoint" in str(r.exception)
    assert not (tmp_path / "m").exists()
    out = tmp_path / "pca"
    r = runner.invoke(app, ["train", str(dataset.path), "-o", str(out), "--codec", "pca",
                            "--latent", "3"])
    assert r.exit_code == 0, r.output
    other = build_dataset(
        capture_source, tmp_path / "samba", capture="samba", pieces=(slice(0, 4),),
        names=("dance",))
    r = runner.invoke(app, ["eval", str(out), str(other.path)])
    assert isinstance(r.exception, TopologyMismatchError)
