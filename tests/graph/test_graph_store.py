"""Graph file round trip, `dynsurf info GRAPH`, the query API the Player relies on, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.data.dataset import Dataset
from dynsurf.errors import FormatError
from dynsurf.graph.build import build_graph, open_input
from dynsurf.graph.motion_graph import Edge, MotionGraph
from dynsurf.graph.store import describe, save_graph


@pytest.fixture(scope="module")
def built(low_res_sample, tmp_path_factory):
    r = build_graph(open_input(low_res_sample))
    path = save_graph(r.graph, tmp_path_factory.mktemp("g") / "graph")
    return r, path


def assert_same_edge(a: Edge, b: Edge) -> None:
    """Field by field; the warps (arrays, several entries for a transition) element-wise."""
    assert (a.src, a.dst, a.kind, a.cost, a.c_d, a.c_l, a.b_u, a.b_v) == (
        b.src, b.dst, b.kind, b.cost, b.c_d, b.c_l, b.b_u, b.b_v)
    np.testing.assert_array_equal(a.warp_u, b.warp_u)
    np.testing.assert_array_equal(a.warp_v, b.warp_v)


def test_round_trip_through_the_file(built):
    r, path = built
    g0, g = r.graph, MotionGraph.load(path)
    assert g.motions == g0.motions == ["walk", "run", "jump", "dance_a"]
    assert g.offsets == g0.offsets and g.num_nodes == g0.num_nodes and g.fps == g0.fps
    for k in ("src", "dst", "kind", "cost", "c_d", "c_l", "b_u", "b_v", "warp_u", "warp_v"):
        np.testing.assert_array_equal(getattr(g.edges, k), getattr(g0.edges, k))
    np.testing.assert_array_equal(g.next_edge_table, g0.next_edge_table)
    for n in range(g.num_nodes):
        assert_same_edge(g.next_frame(n), g0.next_frame(n))
        assert g.next_frame(n).src == n
    multi_entry_warps = 0
    for e in range(len(g0.edges.src)):
        assert_same_edge(g.edge(e), g0.edge(e))
        multi_entry_warps += len(g0.edge(e).warp_u) > 1
    assert multi_entry_warps > 0  # the transitions' warps: the array comparison is exercised
    meta = json.loads((path / "graph.json").read_text())
    assert meta["format"] == "dynsurf.graph" and meta["version"] == 1
    assert meta["source"]["kind"] == "dataset" and len(meta["source"]["content_hash"]) == 16
    assert meta["alpha"] == pytest.approx(r.stats["alpha"])


def test_queries_reach_the_target_and_costs_add_up(built):
    _, path = built
    g = MotionGraph.load(path)
    for node in range(g.num_nodes):
        for m in g.motions:
            route = g.transition(node, m)
            if g.motion_of(node) == m:
                assert route == []
                continue
            assert route[0] == g.next_edge(node, m) and route[0].src == node
            for a, b in zip(route, route[1:], strict=False):
                assert a.dst == b.src
            assert g.motion_of(route[-1].dst) == m
            assert all(g.motion_of(e.src) != m for e in route)
            assert route[-1].kind in ("transition", "loop")
            assert sum(e.cost for e in route) == pytest.approx(g.route_cost(node, m), rel=1e-9)
            for e in route:  # blend windows stay inside their clips
                if e.kind != "step":
                    assert g.motion_of(e.src + int(e.warp_u.max())) == g.motion_of(e.src)
                    assert g.motion_of(e.dst - e.b_v + 1) == g.motion_of(e.dst)
                    assert len(e.warp_u) == len(e.warp_v) == e.c_l


def sample_frames(dataset) -> tuple[int, int]:
    """(frames, sequences) of a dataset: one graph node per frame, one chain per sequence."""
    ds = Dataset.open(dataset)
    return ds.total_frames, len(ds.motion_names)


def test_describe(built, low_res_sample):
    _, path = built
    frames, clips = sample_frames(low_res_sample)
    d = describe(path)
    assert d["nodes"] == frames
    assert d["edges"]["step"] == frames - clips and d["edges"]["loop"] >= clips
    assert {"nodes", "edges", "strongly_connected", "motions"} <= d.keys()
    walk = next(m for m in d["motions"] if m["name"] == "walk")
    assert walk["cyclic"] is True and set(walk["cheapest_transition_to"]) == {
        "run", "jump", "dance_a"}
    assert d["reachability"]["all_reachable"] is True and d["warnings"] == []


def test_corrupt_or_foreign_graph_is_a_format_error(built, tmp_path):
    import shutil

    _, path = built
    bad = tmp_path / "bad"
    shutil.copytree(path, bad)
    doc = json.loads((bad / "graph.json").read_text())
    doc["version"] = 99
    (bad / "graph.json").write_text(json.dumps(doc))
    with pytest.raises(FormatError, match="version 99"):
        MotionGraph.load(bad)
    doc["version"] = 1
    (bad / "graph.json").write_text(json.dumps(doc))
    (bad / "graph.npz").write_bytes(b"not a zip")
    with pytest.raises(FormatError, match="graph.npz"):
        MotionGraph.load(bad)


@pytest.mark.slow
def test_cli_graph_and_info(low_res_sample, tmp_path):
    from dynsurf.cli import app

    out, rep = tmp_path / "g", tmp_path / "rep"
    runner = CliRunner()
    res = runner.invoke(app, ["graph", str(low_res_sample), "-o", str(out), "--report",
                              str(rep)])
    assert res.exit_code == 0, res.output
    assert "edges per node" in res.output and "cyclic clips: walk" in res.output
    assert (rep / "similarity.png").stat().st_size > 1000
    assert "| walk |" in (rep / "transition_costs.md").read_text()
    res = runner.invoke(app, ["graph", str(low_res_sample), "-o", str(out)])
    assert res.exit_code != 0  # exists, no --overwrite
    res = runner.invoke(app, ["info", str(out), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["nodes"] == sample_frames(low_res_sample)[0]
