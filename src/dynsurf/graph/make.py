"""`make_graph`: the graph stage as one library call, from a Model or Dataset directory to a
graph directory (`dynsurf graph` and `dynsurf demo` both call it). It owns the stage's
policy: the output is checked before anything is read, the report may not go inside the
graph, the work directory is chosen once (graph/workdir.py), the tasks run where `workers` /
`scheduler` say (dynsurf.cluster), and the graph is written atomically."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from dynsurf.atomic import check_parent, prepare_output
from dynsurf.cluster import TaskRunner, check_runner_args, open_runner
from dynsurf.errors import OutputError
from dynsurf.graph.build import BuildResult, Progress, build_graph
from dynsurf.graph.graph_file import KIND
from dynsurf.graph.motion_graph import MotionGraph
from dynsurf.graph.params import GraphParams
from dynsurf.graph.report import write_report
from dynsurf.graph.source import GraphInput, open_input
from dynsurf.graph.stats import GraphStats
from dynsurf.graph.store import save_graph
from dynsurf.graph.workdir import work_directory

__all__ = ["GraphResult", "make_graph"]


@dataclass(frozen=True)
class GraphResult:
    """What `make_graph` wrote and measured: the graph directory, the graph, its figures,
    the report files (none without a report) and the whole build result (for reports and
    checks)."""

    path: Path
    graph: MotionGraph
    stats: GraphStats
    report: tuple[Path, ...]
    build: BuildResult


def check_report_path(report: Path, output: Path) -> None:
    """A report folder must be writable and outside the graph it reports on (it would alter
    the graph); one OutputError otherwise."""
    check_parent(report)
    if Path(os.path.realpath(report)).is_relative_to(os.path.realpath(output)):
        raise OutputError("cannot be written inside the graph it reports on (it "
                          f"would alter {output}): choose a path outside it", path=report)


def make_graph(
    source: str | Path | GraphInput,
    output: str | Path,
    params: GraphParams | None = None,
    *,
    overwrite: bool = False,
    report: str | Path | None = None,
    work_dir: str | Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
    on_input: Callable[[GraphInput], None] | None = None,
    on_runner: Callable[[TaskRunner], None] | None = None,
) -> GraphResult:
    """Build the motion graph of `source` (a model or dataset directory, or an opened
    `GraphInput`) and write it to `output`; with `report`, also the pictures and tables
    there (graph/report.py).

    The output (and the report's place) is checked before the input is read; a tiled build
    works in `work_dir` (default: the system's temporary folder, or `.GRAPH.work` beside the
    output when a `scheduler`'s workers run it) and runs on `workers` local processes or the
    `scheduler`'s. `on_input(src)` hears the input once it is open, `on_runner(runner)` the
    runner once it is up (the verb prints both); `progress(stage, done, total)` the stages."""
    output = Path(output)
    params = params or GraphParams()
    prepare_output(output, overwrite=overwrite, kind=KIND)  # before the build
    report_dir = None if report is None else Path(report)
    if report_dir is not None:
        check_report_path(report_dir, output)
    check_runner_args(workers, scheduler)
    params.check()
    src = source if isinstance(source, GraphInput) else open_input(source)
    if on_input is not None:
        on_input(src)
    with (work_directory(None if work_dir is None else Path(work_dir), output,
                         remote=scheduler is not None) as work,
          open_runner(workers=workers, scheduler=scheduler) as runner):
        if on_runner is not None:
            on_runner(runner)
        result = build_graph(src, params, progress, runner=runner, work_dir=work)
    path = save_graph(result.graph, output, overwrite=overwrite)
    files: tuple[Path, ...] = ()
    if report_dir is not None:
        files = tuple(write_report(result, report_dir))
    return GraphResult(path, result.graph, result.figures, files, result)
