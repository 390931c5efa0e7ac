"""Building graphs from real frames: known transitions, loops, pruning, parameters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from dynsurf.data.dataset import Dataset
from dynsurf.errors import InputError
from dynsurf.graph.build import GraphParams, build_graph, open_input
from dynsurf.graph.motion_graph import LOOP, TRANSITION
from dynsurf.graph.prune import adjacency
from tests.conftest import load_capture


def _dataset(path: Path, seqs: dict[str, np.ndarray], faces: np.ndarray, fps: float = 30.0):
    with Dataset.build(path, faces, next(iter(seqs.values())).shape[1], fps=fps) as ds:
        for name, v in seqs.items():
            ds.append_motion(name, v - v.mean(1, keepdims=True))
    return path


@pytest.fixture(scope="module")
def copy_case(tmp_path_factory, shared_data):
    """A = samba 0..79; B = samba 110..139, then a copy of A's frames 30..54, then 150..174:
    the best A -> B transition must land on the copy."""
    v, f = load_capture("samba")
    v = v[:, ::4].copy()  # a quarter of the vertices keeps the test fast
    f = f[np.all(f % 4 == 0, axis=1)] // 4  # faces are irrelevant to the graph
    B = np.concatenate([v[110:140], v[30:55], v[150:175]])
    path = _dataset(tmp_path_factory.mktemp("copy") / "ds", {"A": v[:80], "B": B}, f)
    return build_graph(open_input(path), GraphParams(blend_min=0.2, blend_max=0.6))


def test_best_transition_lands_on_the_copy(copy_case):
    g = copy_case.graph
    E = g.edges
    oA, oB = g.offsets["A"], g.offsets["B"]
    a2b = np.nonzero((E.kind != 0) & (E.src < oB) & (E.dst >= oB))[0]
    e = g.edge(int(a2b[np.argmin(E.cost[a2b])]))
    # source frames u + warp_u are A's frames 30..54, aligned with their copies in B (30..54)
    src = e.src - oA + e.warp_u
    tgt = e.dst - e.b_v + 1 + e.warp_v - oB
    assert (src >= 30).all() and (src <= 54).all()
    np.testing.assert_array_equal(tgt, src - 30 + 30)  # B's copy starts at local frame 30
    assert e.c_d <= 1e-3 * e.c_l  # identical positions; only a boundary velocity differs
    # ... and it is what a route from the start of A into B uses
    route = g.transition(oA, "B")
    assert route[-1].kind == "transition" and g.motion_of(route[-1].dst) == "B"
    assert route[-1].src == e.src and route[-1].dst == e.dst


def test_pruning_changes_no_shortest_path_distance(copy_case):
    g = copy_case.graph
    full = dijkstra(adjacency(copy_case.unpruned, g.num_nodes), directed=True)
    pruned = dijkstra(adjacency(g.edges, g.num_nodes), directed=True)
    np.testing.assert_allclose(pruned, full, rtol=1e-12, atol=0)
    before, after = copy_case.stats["edges_before"], copy_case.stats["edges_after"]
    assert after["transition"] < before["transition"]  # it does remove something
    assert after["step"] == before["step"] == g.num_nodes - 2


@pytest.mark.slow
def test_windowed_loop_returns_one_period_back(low_res_sample, tmp_path):
    """walk repeated twice: the loop jumps back exactly one walk cycle (38 frames)."""
    ds = Dataset.open(low_res_sample)
    walk = np.asarray(ds.motion("walk").vertices)
    jump = np.asarray(ds.motion("jump").vertices)
    P = len(walk)
    path = _dataset(tmp_path / "ds", {"walk2": np.concatenate([walk, walk]), "jump": jump},
                    ds.faces)
    r = build_graph(open_input(path))
    clip = r.stats["clips"][0]
    assert clip["cyclic"]
    u, v = clip["loop"]
    loop = next(e for e in r.graph.out_edges(u) if e.kind == "loop")
    assert loop.dst == v
    src = u + loop.warp_u
    tgt = v - loop.b_v + 1 + loop.warp_v
    np.testing.assert_array_equal(src - tgt, P)  # each blend frame pairs a frame with its twin
    assert clip["loop_ratio"] < 0.5  # near-identical frames: far below ordinary playback


@pytest.mark.slow
def test_walk_loops_on_the_sample(low_res_sample):
    r = build_graph(open_input(low_res_sample))
    g = r.graph
    clip = next(c for c in r.stats["clips"] if c["motion"] == "walk")
    assert clip["cyclic"]
    start, end = g.offsets["walk"], g.offsets["walk"] + g.frames[0] - 1
    e = g.next_frame(clip["exit_node"])
    assert e.kind == "loop" and g.motion_of(e.dst) == "walk" and e.dst < e.src
    # the frame played after the loop continues the cycle: its similarity to the loop's source
    # frame is as small as that of an ordinary step
    S = r.similarity
    after = e.dst + 1
    typical = clip["step_similarity"]
    assert S[e.src + e.warp_u[-1], after - 1] <= 2 * typical
    # default playback from the first frame cycles forever inside walk
    n, seen = start, set()
    for _ in range(3 * g.frames[0]):
        e = g.next_frame(n)
        n = e.dst
        assert g.motion_of(n) == "walk"
        seen.add(n)
    assert len(seen) >= g.frames[0] - 1 and end in seen | {e.src}
    assert r.stats["reachability"]["all_reachable"]


def test_non_cyclic_clip_exits(copy_case):
    clips = {c["motion"]: c for c in copy_case.stats["clips"]}
    g = copy_case.graph
    for m, c in clips.items():
        if c["cyclic"]:
            continue
        e = g.next_frame(c["exit_node"])
        assert e.kind == "transition"
        end = g.offsets[m] + g.frames[g.motions.index(m)] - 1
        assert end - c["exit_node"] < copy_case.stats["b_max"]
        last = g.next_frame(end)  # the hold edge makes next_frame total
        assert last.src == end and last.b_u == 1 and last.c_l == last.b_v
    assert not all(c["cyclic"] for c in clips.values())


def test_every_node_has_a_default_and_kinds_are_consistent(copy_case):
    g = copy_case.graph
    for n in range(g.num_nodes):
        e = g.next_frame(n)
        assert e.src == n
        if e.kind == "step":
            assert e.dst == n + 1 and g.motion_of(e.dst) == g.motion_of(n)
    jumps = g.edges.kind != 0
    assert set(np.unique(g.edges.kind[jumps])) <= {LOOP, TRANSITION}


@pytest.mark.parametrize(
    "params, message",
    [
        (GraphParams(blend_min=1.0, blend_max=0.5), "larger than the maximum"),
        (GraphParams(alpha=-1.0), "alpha must be positive"),
        (GraphParams(blend_min=0.0), "minimum blend length must be positive"),
        (GraphParams(blend_min=5.0, blend_max=6.0), "fewer than the shortest blend window"),
        (GraphParams(vertices=0), "vertex count must be at least 1"),
    ],
)
def test_bad_parameters_are_clear_errors(low_res_sample, params, message):
    with pytest.raises(InputError, match=message):
        build_graph(open_input(low_res_sample), params)


def test_not_a_model_or_dataset(tmp_path):
    from dynsurf.errors import FormatError

    with pytest.raises(FormatError, match="not a dynsurf model or dataset"):
        open_input(tmp_path)


@pytest.mark.slow
def test_stranded_motions_are_reported(low_res_sample, tmp_path):
    """With a cost bound nothing passes, the (cyclic) clips only loop: every motion is
    unreachable from the others, and the build says so, and why."""
    from typer.testing import CliRunner

    from dynsurf.cli import app
    from dynsurf.graph.motion_graph import UnreachableError
    from dynsurf.graph.store import describe, save_graph

    r = build_graph(open_input(low_res_sample), GraphParams(max_cost=1e-9))
    rep = r.stats["reachability"]
    assert not rep["all_reachable"]
    walk = next(p for p in rep["problems"] if p["motion"] == "walk" and "unreachable_from" in p)
    assert set(walk["unreachable_from"]) == {"run", "jump", "dance_a"}
    assert "cost bound" in walk["why"]
    with pytest.raises(UnreachableError, match="'run' cannot be reached"):
        r.graph.transition(0, "run")
    out = save_graph(r.graph, tmp_path / "g")
    assert any("walk" in w and "cannot be reached" in w for w in describe(out)["warnings"])
    res = CliRunner().invoke(app, ["graph", str(low_res_sample), "-o", str(tmp_path / "g2"),
                                   "--max-cost", "1e-9"])
    assert res.exit_code == 0 and "warning: motion 'walk'" in res.output
