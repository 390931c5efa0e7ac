"""Model directory: train_model writes it, load_model reads it back, errors are clear."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dynsurf.codec.base import FitConfig
from dynsurf.codec.registry import DEFAULT_CODEC, get_codec_class
from dynsurf.errors import FormatError, InputError, TopologyMismatchError
from dynsurf.model.evaluate import evaluate
from dynsurf.model.store import describe, load_model
from dynsurf.model.train import make_split, train_model
from tests.codec._datasets import build_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, capture_source):
    return build_dataset(
        capture_source, tmp_path_factory.mktemp("ds") / "chicken",
        pieces=(slice(0, 30), slice(30, 50), slice(50, 65)),
                         names=("walk", "turn", "peck"))


@pytest.fixture(scope="module")
def model_path(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("m") / "model"
    return train_model(dataset, out, codec_name="pca", config=FitConfig(latent_dim=6, seed=3),
                       val_fraction=0.25, holdout=["peck"])


def test_registry_names_and_default():
    assert DEFAULT_CODEC == "dynsurf"
    assert get_codec_class("pca").name == "pca"
    assert get_codec_class("paper").name == "paper" and get_codec_class("ae").name == "ae"
    with pytest.raises(InputError, match="unknown codec"):
        get_codec_class("zip")


def test_split_is_seeded_and_respects_holdout(dataset):
    a = make_split(dataset, 0.25, ["peck"], seed=3)
    assert a.to_json() == make_split(dataset, 0.25, ["peck"], seed=3).to_json()
    assert a.to_json() != make_split(dataset, 0.25, ["peck"], seed=4).to_json()
    assert set(a.validation) == {"walk", "turn"} and a.holdout == ["peck"]
    assert len(a.validation["walk"]) == round(0.25 * 30)
    with pytest.raises(InputError, match="no such motion"):
        make_split(dataset, 0.2, ["fly"])


def test_model_round_trip(dataset, model_path):
    m = load_model(model_path)
    meta = json.loads((model_path / "model.json").read_text())
    assert meta["format"] == "dynsurf.model" and meta["version"] == 1
    assert m.motion_names == dataset.motion_names
    assert m.topology_hash == dataset.topology_hash and m.fps == dataset.fps
    assert m.up_axis == dataset.meta.up_axis and m.latent_dim == 6
    assert m.split["holdout"] == ["peck"]
    for seq in dataset:
        assert m.latents[seq.name].shape == (len(seq), 6)
        assert m.latents[seq.name].dtype == np.float32
        np.testing.assert_array_equal(m.roots[seq.name], seq.root)
        # stored latents are the codec's encodings of every frame, held-out ones included
        np.testing.assert_allclose(m.latents[seq.name], m.codec.encode(seq.vertices),
                                   rtol=1e-5, atol=1e-4 * np.abs(m.latents[seq.name]).max())
    np.testing.assert_array_equal(m.faces, dataset.faces)
    assert m.all_latents().shape == (dataset.total_frames, 6)
    assert m.frame_offsets() == dataset.frame_offsets()
    d = describe(model_path)
    assert d["codec"] == "pca" and d["latent_dim"] == 6 and d["holdout"] == ["peck"]
    assert d["sizes"]["decoder_bytes"] == m.codec.nbytes()
    assert d["validation_frames"] == sum(len(v) for v in m.split["validation"].values())


def test_existing_output_needs_overwrite(dataset, model_path):
    with pytest.raises(InputError, match="already exists"):
        train_model(dataset, model_path, codec_name="pca", config=FitConfig(latent_dim=2))


def test_bad_model_json_is_a_format_error(model_path, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(model_path, bad)
    meta = json.loads((bad / "model.json").read_text())
    meta["version"] = 99
    (bad / "model.json").write_text(json.dumps(meta))
    with pytest.raises(FormatError, match="version 99"):
        load_model(bad)
    (bad / "model.json").write_text("{not json")
    with pytest.raises(FormatError, match="unreadable"):
        load_model(bad)
    with pytest.raises(FormatError, match="no model.json"):
        load_model(tmp_path)


def test_model_with_dataset_of_another_topology(model_path, tmp_path, capture_source):
    other = build_dataset(
        capture_source, tmp_path / "samba", capture="samba", pieces=(slice(0, 5),),
        names=("dance",))
    with pytest.raises(TopologyMismatchError) as e:
        evaluate(load_model(model_path), other)
    assert str(model_path) in str(e.value) and str(other.path) in str(e.value)


def test_evaluate_splits_and_figures(dataset, model_path):
    m = load_model(model_path)
    r = evaluate(m, dataset, hausdorff_frames=2, interpolation_pairs=4)
    walk = r["sequences"]["walk"]
    assert walk["train"]["frames"] + walk["validation"]["frames"] == 30
    assert walk["holdout"] is None and r["sequences"]["peck"]["train"] is None
    assert r["sequences"]["peck"]["holdout"]["frames"] == 15
    assert r["overall"]["all"]["frames"] == 65
    for s in ("all", "train", "validation", "holdout"):
        o = r["overall"][s]
        assert 0 < o["mean_error"] <= o["max_error"]
        assert 0 <= o["hausdorff"] <= o["hausdorff_max"]
        assert o["hausdorff_max"] <= o["max_error"] + 1e-9  # surface distance <= vertex distance
        assert o["kg"] > 0
    # validation frames are unseen: worse than the training frames for a fitted PCA
    assert r["overall"]["validation"]["mean_error"] > r["overall"]["train"]["mean_error"]
    z = r["sizes"]
    assert z["raw_float32_bytes"] == 65 * dataset.num_vertices * 12
    assert z["total_bytes"] == z["decoder_bytes"] + z["latent_bytes"] + z["root_bytes"]
    assert z["ratio_raw"] == pytest.approx(z["raw_float32_bytes"] / z["total_bytes"])
    assert z["bpvf"] == pytest.approx(8 * z["total_bytes"] / (65 * dataset.num_vertices))
    assert z["bpvf"] == pytest.approx(96 / z["ratio_raw"])  # raw float32 is 96 bpvf
    assert z["latent_bytes"] == 65 * 6 * 4
    assert r["interpolation"]["pairs"] == 12
    json.dumps(r)  # JSON-ready


def test_full_rank_model_evaluates_to_zero_error(tmp_path, capture_source):
    ds = build_dataset(
        capture_source, tmp_path / "tiny", pieces=(slice(0, 12),), names=("walk",))
    out = train_model(ds, tmp_path / "m", codec_name="pca", val_fraction=0.0,
                      config=FitConfig(latent_dim=11, options={"dtype": "float32"}))
    r = evaluate(load_model(out), ds, hausdorff_frames=2)
    diag = r["sequences"]["walk"]["diagonal"]
    assert r["overall"]["all"]["max_error"] < 1e-5 * diag
    assert r["overall"]["all"]["kg"] < 1e-3


@pytest.mark.slow
def test_ctrl_c_during_training_still_writes_a_usable_model(dataset, tmp_path):
    def progress(rec):
        if rec["epoch"] == 2:
            raise KeyboardInterrupt

    cfg = FitConfig(latent_dim=3, epochs=100, device="cpu",
                    options={"optimizer": "adam", "hidden": "16,8"})
    out = train_model(dataset, tmp_path / "m", codec_name="ae", config=cfg, progress=progress)
    m = load_model(out)
    assert m.meta["training"]["interrupted"] is True
    assert m.meta["training"]["epochs"] == 2
    assert m.latents["walk"].shape == (30, 3)


def test_dataset_sequences_unknown_to_the_model_are_encoded_as_holdout(model_path, tmp_path,
                                                                       capture_source):
    bigger = build_dataset(
        capture_source, tmp_path / "more", pieces=(slice(0, 30), slice(70, 80)),
        names=("walk", "extra"))
    r = evaluate(load_model(model_path), bigger, hausdorff_frames=1, interpolation_pairs=2)
    extra = r["sequences"]["extra"]
    assert extra["latents"] == "encoded" and r["sequences"]["walk"]["latents"] == "stored"
    assert extra["holdout"]["frames"] == 10 and extra["train"] is None
    assert r["sizes"]["frames"] == 40
