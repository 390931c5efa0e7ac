"""The tiled graph build on a real Dask cluster (issue 12): two local workers give the
in-memory graph, also when one of them is killed in the middle of the build."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from dynsurf.cluster import open_runner
from dynsurf.graph.build import GraphParams, build_graph, open_input
from dynsurf.graph.similarity import EAGER_TILE
from tests.graph.test_tiled_build import assert_same_graph

pytestmark = pytest.mark.slow

pytest.importorskip("distributed", reason="the cluster extra (dask[distributed]) is needed")
psutil = pytest.importorskip("psutil")  # a dependency of distributed


def test_a_graph_built_on_two_workers_survives_a_killed_worker(low_res_sample: Path) -> None:
    src = open_input(low_res_sample)
    kw = {"vertices": 200}
    memory = build_graph(src, GraphParams(tile=0, **kw))
    killed: list[int] = []
    seen: list[tuple[str, int, int]] = []
    with open_runner(workers=2) as runner:
        assert runner.workers == 2
        client = runner._client  # type: ignore[attr-defined]  # the test looks inside
        pids = client.run(os.getpid)  # worker address -> its process

        def progress(stage: str, done: int, total: int) -> None:
            seen.append((stage, done, total))
            # part of the tiles pass is back: SIGKILL a worker that is running a task of it
            # (no clean-up of any kind, as when a node is lost)
            if stage == "tiles" and 0 < done < total and not killed:
                busy = [w for w, keys in client.processing().items() if keys]
                if busy:
                    pid = pids[busy[0]]
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)

        tiled = build_graph(src, GraphParams(tile=EAGER_TILE, **kw), progress, runner=runner)
    assert killed, f"no worker was busy while the tiles pass ran: {seen[-5:]}"
    assert not psutil.pid_exists(killed[0]) or psutil.Process(killed[0]).status() == "zombie"
    tiles = [x for x in seen if x[0] == "tiles"]
    assert tiles[-1][1] == tiles[-1][2], tiles  # the pass finished: every tile done
    assert_same_graph(tiled, memory)


def test_several_workers_tile_a_short_input_by_default(low_res_sample: Path) -> None:
    """`--workers 2` on an input short enough for the in-memory build still spreads the work:
    the default tile then gives the workers several tasks each, and the same graph."""
    src = open_input(low_res_sample)
    memory = build_graph(src, GraphParams(vertices=200))
    assert memory.stats["tiling"]["mode"] == "memory"
    with open_runner(workers=2) as runner:
        spread = build_graph(src, GraphParams(vertices=200), runner=runner)
    assert spread.stats["tiling"]["mode"] == "tiled"
    assert spread.stats["tiling"]["tasks"]["tiles"] >= 4 * 2
    assert_same_graph(spread, memory)
