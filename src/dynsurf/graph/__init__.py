"""The motion graph: its build (build.py the pipeline; source.py, params.py, workdir.py,
stats.py its other jobs; make.py the stage from directory to directory), the graph itself
(motion_graph.py) and its file (graph_file.py, store.py)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dynsurf.exports import lazy_exports

if TYPE_CHECKING:
    from dynsurf.graph.build import build_graph
    from dynsurf.graph.make import GraphResult, make_graph
    from dynsurf.graph.motion_graph import MotionGraph
    from dynsurf.graph.params import GraphParams
    from dynsurf.graph.source import open_input
    from dynsurf.graph.stats import GraphStats
    from dynsurf.graph.store import load_graph, save_graph

#: exported name -> the module that defines it (imported on first use)
_HOME = {
    "GraphResult": "dynsurf.graph.make",
    "make_graph": "dynsurf.graph.make",
    "GraphParams": "dynsurf.graph.params",
    "GraphStats": "dynsurf.graph.stats",
    "build_graph": "dynsurf.graph.build",
    "open_input": "dynsurf.graph.source",
    "MotionGraph": "dynsurf.graph.motion_graph",
    "load_graph": "dynsurf.graph.store",
    "save_graph": "dynsurf.graph.store",
}

__all__ = [
    "GraphParams", "GraphResult", "GraphStats", "MotionGraph", "build_graph", "load_graph",
    "make_graph", "open_input", "save_graph",
]


#: the names above, each imported from its module on first use (dynsurf/exports.py)
__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)
