"""The build's stages and the graph package's structure: one edge record, one edge cost,
public edge kinds, the pipeline of named stages, imports that run one way -- and the same
graph as before the stages were split out (a fingerprint of the sample's graph)."""

from __future__ import annotations

import ast
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dynsurf.graph.build import (
    BuildResult,
    FrameIndex,
    GraphParams,
    build_graph,
    choose_alpha,
    clip_endings,
    collect_edges,
    evaluate_transitions,
    find_candidates,
    measure_similarity,
    motion_features_of,
    open_input,
    query_tables,
)
from dynsurf.graph.dtw import best_transitions
from dynsurf.graph.edges import KINDS, EdgeArrays, EdgeKind, edge_cost
from dynsurf.graph.motion_graph import EdgeKind as PublicEdgeKind
from dynsurf.graph.prune import prune

GRAPH_SRC = Path(__file__).resolve().parents[2] / "src" / "dynsurf" / "graph"
GOLDEN = Path(__file__).with_name("data") / "sample_graph_fingerprint.json"
CASES = {
    "default": GraphParams(),
    "bounded": GraphParams(max_cost=0.05, blend_min=0.2, blend_max=1.0),
    "no_rows": GraphParams(row_stride=0, vertices=300, alpha=0.05, cyclic_factor=1.0),
}


def fingerprint(r: BuildResult) -> dict[str, object]:
    """What must not change when the build is restructured: every integer array of the graph
    (hashed, exactly), the costs (to compare with a float tolerance) and the build record."""

    def digest(*arrays: np.ndarray) -> str:
        h = hashlib.sha256()
        for a in arrays:
            h.update(np.ascontiguousarray(a, np.int64).tobytes())
        return h.hexdigest()

    g, E, U = r.graph, r.graph.edges, r.unpruned
    ints = ("src", "dst", "kind", "c_l", "b_u", "b_v", "warp_offsets", "warp_u", "warp_v")
    meta = {k: r.stats[k] for k in ("b_min", "b_max", "edges_before", "edges_after",
                                    "strongly_connected", "clips")}
    meta["candidates"] = {k: v for k, v in r.stats["candidates"].items()}
    return {
        "edges": digest(*(getattr(E, k) for k in ints)),
        "unpruned": digest(*(getattr(U, k) for k in ints)),
        "tables": digest(g.default_next, g.next_edge_table),
        "cost": E.cost.tolist(),
        "c_d": E.c_d.tolist(),
        "unpruned_cost_sum": float(U.cost.sum()),
        "dist_finite": digest(np.isfinite(g.dist_to_motion)),
        "alpha": g.alpha,
        "meta": json.loads(json.dumps(meta, default=lambda x: x.item())),  # numpy scalars
    }


@pytest.fixture(scope="module")
def sample_builds(low_res_sample) -> dict[str, BuildResult]:
    return {name: build_graph(open_input(low_res_sample), p) for name, p in CASES.items()}


def _assert_close(got: object, want: object, where: str) -> None:
    """Equal structure and integers; floats (statistics summed in float32, whose last bits
    depend on the BLAS and its threads) within a relative 1e-4."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), where
        for k in want:
            _assert_close(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_close(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(got, bool):
        assert isinstance(got, int | float), where
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-9, err_msg=where)
    else:
        assert got == want, where


@pytest.mark.parametrize("case", list(CASES))
def test_same_graph_as_before_the_stages_were_split(sample_builds, case):
    """GOLDEN was written by `fingerprint` from the build as it was before this refactor
    (commit d0fc081: one 151-line build_graph, DTWResult, the cost at six sites). The
    similarity is a float32 GEMM whose last bits depend on the BLAS thread count, so costs are
    compared to 1e-5 (a real change moves them by far more); the edges themselves exactly."""
    want = json.loads(GOLDEN.read_text())[case]
    got = fingerprint(sample_builds[case])
    for k in ("edges", "unpruned", "tables", "dist_finite"):
        assert got[k] == want[k], k
    _assert_close(got["meta"], want["meta"], "meta")
    for k in ("cost", "c_d"):
        np.testing.assert_allclose(got[k], want[k], rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(got["unpruned_cost_sum"], want["unpruned_cost_sum"], rtol=1e-5)
    np.testing.assert_allclose(got["alpha"], want["alpha"], rtol=1e-5)


@pytest.mark.slow
def test_the_stages_by_hand_are_build_graph(low_res_sample, sample_builds):
    """build_graph is only the pipeline: calling its stages in order gives the same graph."""
    src = open_input(low_res_sample)
    params = GraphParams()
    windows = params.window_frames(src.fps)
    feats, k = motion_features_of(src, params)
    sim = measure_similarity(feats, k)
    index = FrameIndex.of(src.frames)
    alpha = choose_alpha(sim.matrix, index, params)
    cand = find_candidates(sim.matrix, index, params, windows[0])
    tr = evaluate_transitions(sim.matrix, index, cand, alpha, windows)
    ends = clip_endings(sim.matrix, index, tr.edges, alpha, windows, params.cyclic_factor)
    edges, protect = collect_edges(index, alpha, tr.edges, ends)
    pruned, _ = prune(edges, index.num_frames, protect=protect)
    tables = query_tables(pruned, index, ends.defaults)
    g = sample_builds["default"].graph
    for f in ("src", "dst", "kind", "cost", "c_d", "c_l", "b_u", "b_v", "warp_offsets",
              "warp_u", "warp_v"):
        np.testing.assert_array_equal(getattr(pruned, f), getattr(g.edges, f))
    np.testing.assert_array_equal(tables.default_next, g.default_next)
    np.testing.assert_array_equal(tables.next_edge, g.next_edge_table)
    assert len(tr.edges) == g.meta["candidates"]["kept"] and tables.components == g.meta[
        "strongly_connected"]


def test_every_edge_costs_edge_cost(sample_builds):
    """Steps, transitions, loops, exits and holds all cost C_d + alpha * C_l, exactly."""
    for r in sample_builds.values():
        for E in (r.graph.edges, r.unpruned):
            np.testing.assert_array_equal(E.cost, edge_cost(E.c_d, E.c_l, r.graph.alpha))
            step = E.kind == EdgeKind.STEP
            assert step.any() and (E.cost[step] == r.graph.alpha).all()


def test_edge_kinds_are_public_with_the_stored_codes(sample_builds):
    assert PublicEdgeKind is EdgeKind
    assert [int(k) for k in EdgeKind] == [0, 1, 2]
    assert KINDS == ("step", "loop", "transition")
    g = sample_builds["default"].graph
    codes = set(np.unique(g.edges.kind).tolist())
    assert codes == {EdgeKind.STEP, EdgeKind.LOOP, EdgeKind.TRANSITION}
    for e in range(len(g.edges)):
        assert g.edge(e).kind == EdgeKind(int(g.edges.kind[e])).label


def test_dtw_returns_edges_that_select_and_concat_like_one_record(sample_builds):
    r = sample_builds["default"]
    S = r.similarity
    index = FrameIndex.of(r.graph.frames)
    u = np.array([0, 5, 60, index.num_frames - 1])  # the last frame: no window fits
    v = np.array([70, 90, 20, 30])
    res = best_transitions(S, u, v, index.seq_start, index.seq_end, r.graph.alpha, (4, 8),
                           (4, 8))
    assert isinstance(res, EdgeArrays) and len(res) == 4
    np.testing.assert_array_equal(res.src, u)
    np.testing.assert_array_equal(res.dst, v)
    assert (res.kind == EdgeKind.TRANSITION).all()
    assert not np.isfinite(res.cost[3]) and res.c_l[3] == 0 and len(res.warp(3)[0]) == 0
    np.testing.assert_array_equal(res.warp_offsets[1:], np.cumsum(res.c_l))
    parts = [res.select([2]), res.select([0, 3]), res.select([])]
    joined = EdgeArrays.concat(parts)
    direct = res.select([2, 0, 3])
    for f in ("src", "dst", "kind", "cost", "c_d", "c_l", "b_u", "b_v", "warp_offsets",
              "warp_u", "warp_v"):
        a, b = getattr(joined, f), getattr(direct, f)
        assert a.dtype == b.dtype, f
        np.testing.assert_array_equal(a, b)
    for k in range(3):
        np.testing.assert_array_equal(joined.warp(k)[0], direct.warp(k)[0])
    assert (res.with_kind(EdgeKind.LOOP).kind == EdgeKind.LOOP).all()
    assert len(EdgeArrays.concat([])) == 0


def _function_level_graph_imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    found = []
    for fn in ast.walk(tree):
        if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for node in ast.walk(fn):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                    "dynsurf.graph"):
                found.append(f"{path.name}:{node.lineno} {node.module}")
    return found


def test_graph_modules_have_no_lazy_imports() -> None:
    """No module of dynsurf.graph imports another inside a function (a lazy import dodging
    a cycle). That the imports form no cycle is the `no-cycles` contract's, checked by
    lint-imports; it does not tell a lazy import from a module-level one."""
    modules = sorted(GRAPH_SRC.glob("*.py"))
    lazy = [hit for p in modules for hit in _function_level_graph_imports(p)]
    assert lazy == []


@pytest.mark.slow
def test_loading_a_graph_needs_no_higher_module(sample_builds, tmp_path):
    """MotionGraph.load reads the file through the module below it, never through store."""
    path = sample_builds["default"].graph.save(tmp_path / "g")
    code = (
        "import sys\n"
        "from dynsurf.graph.motion_graph import MotionGraph\n"
        f"g = MotionGraph.load({str(path)!r})\n"
        "assert g.num_nodes > 0\n"
        "print(sorted(m for m in sys.modules if m.startswith('dynsurf.graph')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    loaded = set(json.loads(out.replace("'", '"')))
    assert loaded == {"dynsurf.graph", "dynsurf.graph.edges", "dynsurf.graph.families",
                      "dynsurf.graph.graph_file", "dynsurf.graph.motion_graph"}
