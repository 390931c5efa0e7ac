"""Each stage is one library call returning a typed result with its figures (issue 17,
item 2): `make_graph` -> GraphResult (GraphStats), `train` -> TrainResult, `make_bundle`
-> BundleResult, `export_character`; their policy (checks before any work) is theirs, not
the verbs'."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from dynsurf.codec.base import FitConfig
from dynsurf.errors import InputError, OutputError, OutputExistsError
from dynsurf.graph.make import GraphResult, make_graph
from dynsurf.graph.params import GraphParams
from dynsurf.graph.store import load_graph
from dynsurf.model.train import TrainParams, TrainResult, train

PARAMS = GraphParams(vertices=200, blend_min=0.3, blend_max=0.6)


@pytest.fixture(scope="module")
def made(low_res_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> GraphResult:
    return make_graph(low_res_sample, tmp_path_factory.mktemp("make") / "graph", PARAMS)


def test_make_graph_writes_the_graph_and_its_figures_agree_with_graph_json(
        made: GraphResult) -> None:
    st, meta = made.stats, load_graph(made.path).meta
    assert (st.alpha, st.b_min, st.b_max) == (meta["alpha"], meta["b_min"], meta["b_max"])
    assert st.evaluated == meta["candidates"]["evaluated"] > 0
    assert st.edges_before.as_json() == meta["edges_before"]
    assert st.edges_after.as_json() == meta["edges_after"]
    assert st.edges_after.transition > 0 and st.edges_after.total < st.edges_before.total
    assert list(st.cyclic) == [c["motion"] for c in meta["clips"] if c["cyclic"]]
    assert [dict(p) for p in st.problems] == meta["reachability"]["problems"]
    assert st.total_s == meta["timings"]["total_s"] > 0
    assert made.report == ()
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.alpha = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        PARAMS.alpha = 1.0  # type: ignore[misc]


def test_make_graph_refuses_its_output_before_reading_the_input(made: GraphResult,
                                                               tmp_path: Path) -> None:
    missing = tmp_path / "no-such-model"
    with pytest.raises(OutputExistsError):
        make_graph(missing, made.path, PARAMS)
    with pytest.raises(OutputError, match="inside the graph it reports on"):
        make_graph(missing, tmp_path / "g", PARAMS, report=tmp_path / "g" / "report")
    with pytest.raises(InputError, match="no such file or directory"):
        make_graph(missing, tmp_path / "g", PARAMS)
    assert not (tmp_path / "g").exists()


def test_train_params_hold_the_stage_policy(low_res_sample: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="--device must be auto, cpu or cuda"):
        TrainParams("pca", FitConfig(device="gpu")).check()
    with pytest.raises(InputError, match="this machine has"):
        TrainParams("pca", threads=100_000).check()
    with pytest.raises(InputError, match="under torchrun instead"):
        TrainParams("ae", workers=2).check()
    with pytest.raises(InputError, match="--device"):  # before the dataset is read
        train(tmp_path / "no-such-dataset", tmp_path / "m",
              TrainParams("pca", FitConfig(device="gpu")))
    r = train(low_res_sample, tmp_path / "m", TrainParams("pca", FitConfig(latent_dim=6)))
    assert isinstance(r, TrainResult)
    assert (r.path, r.codec, r.latent_dim, r.interrupted) == (tmp_path / "m", "pca", 6, False)
    assert r.decoder_bytes > 0 and r.latent_bytes > 0 and r.checkpoint is None


def test_make_bundle_and_export_character(made: GraphResult, low_res_sample: Path,
                                          tmp_path: Path) -> None:
    from dynsurf.bundle import load_character, make_bundle
    from dynsurf.deploy.export import export_character
    from dynsurf.deploy.glb import GltfExport

    with pytest.raises(InputError, match="--targets must be"):  # before the bundle is read
        export_character(tmp_path / "no-such-character", tmp_path / "x.glb", targets="int4")
    model = train(low_res_sample, tmp_path / "m", TrainParams("pca", FitConfig(latent_dim=6)))
    assert model is not None
    graph = make_graph(model.path, tmp_path / "g", PARAMS)
    b = make_bundle(model.path, graph.path, tmp_path / "c")
    ch = load_character(b.path)
    assert b.motions == tuple(ch.motions) and b.frames == sum(ch.frames(m) for m in ch.motions)
    assert b.total_bytes >= b.decoder_bytes + b.latent_bytes + b.graph_bytes > 0
    assert b.rig_bytes == 0
    out = export_character(b.path, tmp_path / "c.glb")
    assert isinstance(out, GltfExport) and out.paths == [tmp_path / "c.glb"]
    assert out.representation == "morph" and out.bytes == (tmp_path / "c.glb").stat().st_size


def test_rig_and_drive_options_are_checked_before_any_work(made: GraphResult,
                                                           tmp_path: Path) -> None:
    from dynsurf.errors import FormatError
    from dynsurf.rig.make import RigParams, make_rig
    from dynsurf.view.drive_job import DriveOptions, drive_to_files

    with pytest.raises(InputError, match="--skeleton must be fitted or true"):
        RigParams(skeleton="guessed").check()
    with pytest.raises(InputError, match="--dataset goes with --skeleton true"):
        RigParams(dataset=tmp_path).check()
    with pytest.raises(InputError, match="--joints must be 1 to"):
        RigParams(joints=100_000).check()
    with pytest.raises(FormatError):  # a graph is no model: refused before any fit
        make_rig(made.path, tmp_path / "rig")
    assert not (tmp_path / "rig").exists()
    missing = tmp_path / "no-such-character"
    with pytest.raises(InputError, match="nothing to do"):
        drive_to_files(missing, tmp_path / "kick.bvh", DriveOptions())
    with pytest.raises(InputError, match="--name needs --add-to"):
        drive_to_files(missing, tmp_path / "kick.bvh",
                       DriveOptions(output=tmp_path / "o.mp4", name="kick"))
    with pytest.raises(InputError, match="no dataset at"):
        drive_to_files(missing, tmp_path / "kick.bvh", DriveOptions(add_to=tmp_path))


def test_evaluate_to_files_checks_its_outputs_first_then_writes_the_figures(
        low_res_sample: Path, tmp_path: Path) -> None:
    import json

    from dynsurf.model.eval_job import EvalOptions, evaluate_to_files

    missing = tmp_path / "no-such-model"
    with pytest.raises(InputError, match="--hausdorff-frames must be at least 0"):
        evaluate_to_files(missing, low_res_sample, EvalOptions(hausdorff_frames=-1))
    (tmp_path / "a-folder").mkdir()
    with pytest.raises(OutputError):  # a folder is no JSON file: refused before the model
        evaluate_to_files(missing, low_res_sample, EvalOptions(json_path=tmp_path / "a-folder"))
    m = train(low_res_sample, tmp_path / "m", TrainParams("pca", FitConfig(latent_dim=6)))
    assert m is not None
    r = evaluate_to_files(m.path, low_res_sample,
                          EvalOptions(hausdorff_frames=1, json_path=tmp_path / "e.json"))
    assert r.json_path == tmp_path / "e.json" and r.report_file is None
    assert json.loads(r.json_path.read_text()) == json.loads(json.dumps(r.figures))
    assert r.figures["codec"] == "pca" and r.figures["latent_dim"] == 6


def test_import_motions_holds_its_reader_rule(tmp_path: Path) -> None:
    from dynsurf.data.importer import import_motions

    missing = tmp_path / "no-such.npz"  # the rule is checked before any input is looked at
    with pytest.raises(InputError, match="this machine has"):
        import_motions([missing], tmp_path / "ds", workers=100_000)
    with pytest.raises(InputError, match="--workers must be at least 1"):
        import_motions([missing], tmp_path / "ds", workers=0)
    assert not (tmp_path / "ds").exists()


def test_render_request_checks_what_was_asked_before_loading(tmp_path: Path) -> None:
    from dynsurf.commands.render import MAX_STEPS as HELP_MAX_STEPS
    from dynsurf.view.render_job import MAX_STEPS, RenderOptions, RenderRequest, render_request

    assert HELP_MAX_STEPS == MAX_STEPS  # --help states the rule render_job holds
    missing = tmp_path / "no-such-character"
    out = RenderOptions(output=tmp_path / "v.mp4")
    for request, message in [
        (RenderRequest(), "nothing to render"),
        (RenderRequest(script="walk 1s", path="0,0; 1,0"), "do not combine"),
        (RenderRequest(script="walk 1s", steps=3), "--steps needs --interpolate"),
        (RenderRequest(path="0,0; 1,0", interpolate="walk:run"), "still strip"),
    ]:
        with pytest.raises(InputError, match=message):
            render_request(missing, request, out)
    with pytest.raises(InputError, match="give -o OUTPUT"):
        render_request(missing, RenderRequest(script="walk 1s"), RenderOptions())
    assert not (tmp_path / "v.mp4").exists()


def test_the_demo_config_holds_the_video_option_rule(tmp_path: Path) -> None:
    from dynsurf.demo import DemoConfig, run_demo

    for cfg in (DemoConfig(out=tmp_path / "d", script="walk 1s"),
                DemoConfig(out=tmp_path / "d", video_size=(320, 240))):
        with pytest.raises(InputError, match="add --headless"):
            run_demo(cfg)
    assert not (tmp_path / "d").exists()  # refused before any stage
