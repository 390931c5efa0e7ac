"""The motion graph: its build (build.py the pipeline; source.py, params.py, workdir.py,
stats.py its other jobs; make.py the stage from directory to directory), the graph itself
(motion_graph.py) and its file (graph_file.py, store.py)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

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


def __getattr__(name: str) -> Any:
    """An exported name, from its module on first use (then cached here)."""
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
