"""Motion families (graph/families.py, graph/family_detect.py): the sample's walk + run
found automatically, their speeds, cycles and DTW phases; the Family record's look-ups;
storage in the graph file (round trip, old graphs, corrupt files); declared families and
their checks; the CLI."""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.data.dataset import Dataset
from dynsurf.errors import FormatError, InputError, UnknownNameError
from dynsurf.graph.build import FamilySource, GraphParams, build_graph, open_input
from dynsurf.graph.families import Family
from dynsurf.graph.family_detect import (
    MIN_TRAVEL,
    align_cycles,
    detect_families,
    parse_family_spec,
)
from dynsurf.graph.motion_graph import MotionGraph
from dynsurf.graph.similarity import raw_similarity
from dynsurf.graph.store import describe


@pytest.fixture(scope="module")
def built(low_res_sample):
    return build_graph(open_input(low_res_sample)).graph


@pytest.fixture(scope="module")
def saved(built, tmp_path_factory):
    path = tmp_path_factory.mktemp("fam") / "g"
    built.save(path)
    return path


def _source(dataset: Path) -> FamilySource:
    ds = Dataset.open(dataset)
    return FamilySource(list(ds.motion_names), [s.frames for s in ds.meta.motions], ds.fps,
                        ds.meta.up_axis, lambda m: ds.motion(m).vertices,
                        {m: ds.motion(m).root for m in ds.motion_names}, ds.num_vertices)


def test_sample_family_is_walk_and_run(built, low_res_sample):
    """The sample's steady travelling cycles (walk, run) form one family; the jump (a burst)
    and the dance (unsteady) do not, though both loop and travel."""
    assert len(built.families) == 1
    f = built.families[0]
    assert f.members == ("walk", "run") and f.reference == "walk" and not f.declared
    ds = Dataset.open(low_res_sample)
    for m, (s, e), speed, turn in zip(f.members, f.cycles, f.speeds, f.turns, strict=True):
        clip = next(c for c in built.meta["clips"] if c["motion"] == m)
        u, v = clip["loop"]
        assert e == u - built.offsets[m] and 0 <= s < e  # the cycle ends where the loop leaves
        root = ds.motion(m).root.astype(np.float64)
        ground = root[s : e + 1][:, [0, 2]]  # y up: the ground is x, z
        expect = np.linalg.norm(np.diff(ground, axis=0), axis=1).sum() / (e - s) * ds.fps
        assert speed == pytest.approx(expect, rel=1e-9)
        assert abs(turn) < 10.0  # straight captured clips
    assert f.speeds[1] > 2 * f.speeds[0]  # two clearly different speeds
    assert built.family_of("run") is f and built.family_of("jump") is None


def test_phases_reference_linear_members_increasing(built):
    f = built.families[0]
    L = f.cycles[0][1] - f.cycles[0][0]
    np.testing.assert_array_equal(f.phase("walk"), np.arange(L) / L)
    for p in f.phases:
        assert 0 <= p[0] < 1 and (np.diff(p) > 0).all() and p[-1] < p[0] + 1


def _loop_features(phases: np.ndarray, K: int = 12) -> np.ndarray:
    """`(6, L, K)` features of a synthetic periodic motion at the given phases: K points on
    closed curves, positions a smooth function of the phase."""
    c = np.linspace(0, 2 * np.pi, K, endpoint=False)
    a = 2 * np.pi * phases[:, None]
    pos = np.stack([np.sin(a + c), np.cos(2 * a + c), 0.3 * np.sin(3 * a - c)])  # (3, L, K)
    vel = np.gradient(pos, axis=1)
    return np.concatenate([pos, vel]).astype(np.float32)


def test_align_cycles_recovers_a_resampled_rotated_cycle():
    """A member that is the reference played faster (25 vs 40 frames a cycle) and starting
    0.3 of a cycle later gets the true phase of each of its frames from the DTW."""
    ref_ph = np.arange(40) / 40
    mem_true = 0.3 + np.arange(25) / 25
    ref, mem = _loop_features(ref_ph), _loop_features(mem_true % 1.0)
    raw = raw_similarity(np.concatenate([ref, mem], axis=1))
    phase, cost = align_cycles(ref, mem, float(raw.min()), float(raw.max()), alpha=0.01)
    assert phase.shape == (25,) and (np.diff(phase) > 0).all()
    assert np.abs(phase - mem_true).max() <= 1.5 / 40
    # the same cycle aligned to itself costs ~nothing; a different motion costs more
    _, self_cost = align_cycles(ref, ref, float(raw.min()), float(raw.max()), alpha=0.01)
    assert self_cost < 1e-6 < cost


def _family() -> Family:
    # member b's cycle [10, 14) starts at phase 0.6 and wraps past 1
    return Family("loco", ("a", "b"), "a", ((0, 4), (10, 14)),
                  (np.array([0.0, 0.25, 0.5, 0.75]), np.array([0.6, 0.8, 1.1, 1.3])),
                  (1.0, 3.0), (0.0, 0.0))


def test_frame_at_inverts_the_phase_map():
    f = _family()
    assert f.frame_at("a", 0.25) == (1, 2, 0.0)
    a, b, t = f.frame_at("a", 0.875)  # between the last frame and the cycle's first
    assert (a, b) == (3, 0) and t == pytest.approx(0.5)
    a, b, t = f.frame_at("b", 0.7)
    assert (a, b) == (10, 11) and t == pytest.approx(0.5)
    a, b, t = f.frame_at("b", 0.2)  # 1.2 unwrapped: between phases 1.1 and 1.3
    assert (a, b) == (12, 13) and t == pytest.approx(0.5)
    a, b, t = f.frame_at("b", 0.5)  # 1.5: after the last frame (1.3) towards 1.6
    assert (a, b) == (13, 10) and t == pytest.approx(2 / 3)
    assert f.frame_at("b", 1.7) == f.frame_at("b", 0.7)  # phases are taken modulo 1
    for m in f.members:
        s, e = f.cycle(m)
        for fr in range(s, e):
            a, _, t = f.frame_at(m, f.phase_at(m, fr))
            assert a == fr and t == pytest.approx(0.0, abs=1e-9)
    assert f.phase_at("b", 16) == f.phase_at("b", 12)  # outside the cycle: modulo its length
    with pytest.raises(UnknownNameError, match="not in family"):
        f.frame_at("jump", 0.1)


def test_weights_for_speed_bracket_and_clamp():
    f = Family("x", ("a", "b", "c"), "a", ((0, 2),) * 3, (np.array([0.0, 0.5]),) * 3,
               (1.0, 2.0, 4.0), (0.0,) * 3)
    w, clamped = f.weights_for_speed(3.0)
    np.testing.assert_allclose(w, [0, 0.5, 0.5])
    assert not clamped and float(w @ np.array(f.speeds)) == pytest.approx(3.0)
    w, clamped = f.weights_for_speed(9.0)
    np.testing.assert_array_equal(w, [0, 0, 1])
    assert clamped
    w, clamped = f.weights_for_speed(0.0)
    np.testing.assert_array_equal(w, [1, 0, 0])
    assert clamped


def test_round_trip_and_describe(built, saved):
    g = MotionGraph.load(saved)
    (a,), (b,) = built.families, g.families
    assert (a.name, a.members, a.reference, a.cycles, a.speeds, a.turns) == (
        b.name, b.members, b.reference, b.cycles, b.speeds, b.turns)
    for p, q in zip(a.phases, b.phases, strict=True):
        np.testing.assert_array_equal(p, q)
    d = describe(saved)
    assert d["families"][0]["members"] == ["walk", "run"]
    assert d["families"][0]["speeds"][0] == pytest.approx(a.speeds[0], abs=1e-6)


def _rewrite(src: Path, dst: Path, doc_edit=None, npz_edit=None) -> None:
    dst.mkdir()
    doc = json.loads((src / "graph.json").read_text())
    if doc_edit:
        doc_edit(doc)
    (dst / "graph.json").write_text(json.dumps(doc))
    with np.load(src / "graph.npz") as z:
        arrays = {k: z[k] for k in z.files}
    if npz_edit:
        npz_edit(arrays)
    np.savez(dst / "graph.npz", **arrays)


def test_old_graph_without_families_loads(saved, tmp_path):
    def drop(doc):
        del doc["families"]

    def drop_arr(a):
        del a["family_phase"]

    _rewrite(saved, tmp_path / "old", drop, drop_arr)
    assert MotionGraph.load(tmp_path / "old").families == []
    assert describe(tmp_path / "old")["families"] == []


@pytest.mark.parametrize("what, doc_edit, npz_edit, needle", [
    ("no phases", None, lambda a: a.pop("family_phase"), "family_phase"),
    ("phase not increasing", None,
     lambda a: a.__setitem__("family_phase", a["family_phase"][::-1].copy()),
     "strictly increasing"),
    ("phase count", None,
     lambda a: a.__setitem__("family_phase", np.concatenate([a["family_phase"], [0.5]])),
     "holds"),
    ("unknown member", lambda d: d["families"][0]["members"][1].update(motion="fly"), None,
     "no motion 'fly'"),
    ("cycle outside", lambda d: d["families"][0]["members"][0].update(cycle=[0, 500]), None,
     "outside"),
    ("one member", lambda d: d["families"][0]["members"].pop(), None, "families"),
    ("bad speed", lambda d: d["families"][0]["members"][0].update(speed="fast"), None,
     "speed"),
    ("reference", lambda d: d["families"][0].update(reference="jump"), None, "reference"),
])
def test_corrupt_families_are_a_format_error(saved, tmp_path, what, doc_edit, npz_edit,
                                             needle):
    bad = tmp_path / "bad"
    _rewrite(saved, bad, doc_edit, npz_edit)
    with pytest.raises(FormatError, match=needle):
        MotionGraph.load(bad)


def test_phases_are_never_unpickled(saved, tmp_path):
    bad = tmp_path / "bad"
    _rewrite(saved, bad, None, lambda a: a.__setitem__(
        "family_phase", np.array([object()] * len(a["family_phase"]), dtype=object)))
    assert zipfile.is_zipfile(bad / "graph.npz")
    with pytest.raises(FormatError):
        MotionGraph.load(bad)


def test_declared_family_checks(built, low_res_sample):
    src = _source(low_res_sample)
    fams = detect_families(src, built.edges, built.meta, {"hop": ["walk", "jump"]})
    assert [(f.name, f.declared) for f in fams] == [("hop", True)]
    assert set(fams[0].members) == {"walk", "jump"}
    meta = dict(built.meta, clips=[dict(c, cyclic=c["motion"] != "run")
                                   for c in built.meta["clips"]])
    with pytest.raises(InputError, match="'run' is not cyclic"):
        detect_families(src, built.edges, meta, {"loco": ["walk", "run"]})
    still = {m: np.repeat(r[:1], len(r), axis=0) if m == "walk" else r
             for m, r in src.roots.items()}
    src_still = FamilySource(src.motions, src.frames, src.fps, src.up_axis, src.read, still,
                             src.num_vertices)
    with pytest.raises(InputError, match="'walk' does not travel"):
        detect_families(src_still, built.edges, built.meta, {"loco": ["walk", "run"]})
    # and the standing walk is no longer found automatically: one travelling member is left
    assert detect_families(src_still, built.edges, built.meta) == []


@pytest.mark.parametrize("spec, needle", [
    (["loco"], "expected NAME="), (["loco=walk"], "at least two"),
    (["loco=walk,walk"], "twice"), (["a=walk,run", "a=jump,run"], "given twice"),
    (["a=walk,run", "b=run,jump"], "already in another family"), (["../x=walk,run"], "NAME"),
    (["loco=walk,run,"], "empty motion name"), (["loco=walk,,run"], "empty motion name"),
])
def test_family_spec_errors(spec, needle):
    with pytest.raises(InputError, match=needle):
        parse_family_spec(spec)


def test_min_travel_is_the_players():
    from dynsurf.synth import player

    assert MIN_TRAVEL == player._MIN_TRAVEL


@pytest.mark.parametrize("families, needle", [
    ({"x": ["walk", "fly"]}, "no motion 'fly'"), ({"x": ["walk"]}, "at least two"),
    ({"x": ["walk", "run"], "y": ["run", "jump"]}, "already in family 'x'"),
])
def test_bad_declared_families_fail_before_the_build(low_res_sample, families, needle):
    with pytest.raises(InputError, match=needle):
        build_graph(open_input(low_res_sample), GraphParams(families=families))


@pytest.mark.slow
def test_cli_family_flag_and_info(low_res_sample, tmp_path):
    from dynsurf.cli import app

    out = tmp_path / "g"
    runner = CliRunner()
    res = runner.invoke(app, ["graph", str(low_res_sample), "-o", str(out), "--family",
                              "loco=run,walk"])
    assert res.exit_code == 0, res.output
    assert "family loco (declared): walk" in res.output
    g = MotionGraph.load(out)
    assert [(f.name, f.members, f.declared) for f in g.families] == [
        ("loco", ("walk", "run"), True)]
    assert json.loads((out / "graph.json").read_text())["params"]["families"] == {
        "loco": ["run", "walk"]}
    res = runner.invoke(app, ["info", str(out)])
    assert res.exit_code == 0 and "members=['walk', 'run']" in res.output
    res = runner.invoke(app, ["graph", str(low_res_sample), "-o", str(tmp_path / "h"),
                              "--family", "loco=walk"])
    assert isinstance(res.exception, InputError) and "at least two" in str(res.exception)
    assert not (tmp_path / "h").exists()
    assert math.isfinite(g.families[0].match_cost)


@pytest.mark.slow
def test_tiled_build_finds_the_same_family(built, low_res_sample):
    """The families stage reads the graph's similarity scale, which the tiled build keeps
    bitwise equal to the in-memory one: the same members, cycles and phases."""
    tiled = build_graph(open_input(low_res_sample), GraphParams(tile=64)).graph
    assert tiled.meta["tiling"]["mode"] == "tiled"
    (a,), (b,) = built.families, tiled.families
    assert (a.members, a.cycles, a.speeds) == (b.members, b.cycles, b.speeds)
    for p, q in zip(a.phases, b.phases, strict=True):
        np.testing.assert_array_equal(p, q)


@pytest.mark.slow
def test_graph_from_a_model_measures_families_on_its_roots_and_decoded_frames(
        low_res_sample, tmp_path):
    """A model input: speeds from the model's root trajectories (as the dataset's), phases
    from the decoded frames (a 16-d PCA: still walk + run)."""
    from dynsurf.codec.base import FitConfig
    from dynsurf.model.store import load_model
    from dynsurf.model.train import train_model

    path = train_model(low_res_sample, tmp_path / "model", codec_name="pca",
                       config=FitConfig(latent_dim=16))
    model = load_model(path)
    (f,) = build_graph(open_input(path)).graph.families
    assert f.members == ("walk", "run")
    for m, cyc, speed in zip(f.members, f.cycles, f.speeds, strict=True):
        g = model.roots[m].astype(np.float64)[cyc[0] : cyc[1] + 1][:, [0, 2]]
        assert speed == pytest.approx(
            np.linalg.norm(np.diff(g, axis=0), axis=1).sum() / (cyc[1] - cyc[0]) * model.fps)
