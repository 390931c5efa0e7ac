"""`dynsurf graph MODEL|DATASET -o GRAPH`: build the motion graph (docs/graph.md)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from dynsurf.commands._options import check_number
from dynsurf.progress import Task, bars, info, quiet_option, warn

if TYPE_CHECKING:
    from dynsurf.cluster import TaskRunner
    from dynsurf.graph.source import GraphInput

def register(app: typer.Typer) -> None:
    @app.command("graph")
    def graph(
        source: Path = typer.Argument(
            ..., help="A model (similarity on decoded meshes) or a dataset (raw vertices)."
        ),
        output: Path = typer.Option(..., "-o", "--output", help="Graph directory to write."),
        alpha: float = typer.Option(
            None, "--alpha", help="Weight of blend duration vs deformation (default: the "
            "median frame-to-frame similarity)."
        ),
        blend_min: float = typer.Option(
            0.33, "--blend-min", help="Shortest blend, seconds (more than 0, at most 60)."
        ),
        blend_max: float = typer.Option(
            2.0, "--blend-max", help="Longest blend, seconds (more than 0, at most 60)."
        ),
        vertices: int = typer.Option(
            None, "--vertices", help="Measure similarity on a random subset of K vertices "
            "(seeded; default all)."
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of the vertex subset."),
        max_cost: float = typer.Option(
            None, "--max-cost", help="Drop transitions whose mean similarity along the blend "
            "(C_d / C_l, normalised units) exceeds this."
        ),
        cyclic_factor: float = typer.Option(
            2.0, "--cyclic-factor", help="A clip loops when its best loop's mean similarity "
            "is at most this times its typical frame-to-frame similarity."
        ),
        family: list[str] = typer.Option(
            None, "--family", help="Declare a motion family NAME=m1,m2 (repeatable): cyclic, "
            "travelling motions of one kind blended for speed (docs/graph.md \"Motion "
            "families\"); default: found automatically."
        ),
        report: Path = typer.Option(None, "--report", help="Write pictures and tables here."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing graph."),
        workers: int = typer.Option(
            None, "--workers", help="Run the build's tasks on a local Dask cluster of N "
            "worker processes (1 thread and 2 GB each; needs the cluster extra: "
            "docs/cluster.md)."
        ),
        scheduler: str = typer.Option(
            None, "--scheduler", help="Run the build's tasks on a running Dask scheduler "
            "(tcp://host:8786, or its scheduler file *.json); its workers must see the "
            "dataset and the work directory at the same paths."
        ),
        tile: int = typer.Option(
            None, "--tile", help="Frames per tile side of the tiled build (0: the whole "
            "similarity matrix in memory; default: in memory for short inputs, else tiles "
            "under 1 GB)."
        ),
        work_dir: Path = typer.Option(
            None, "--work-dir", help="Folder for the tiled build's work files (default: the "
            "system's temporary folder; with --scheduler, .GRAPH.work beside the output)."
        ),
        quiet: bool = quiet_option(),
    ) -> None:
        """Build the motion graph: similarity, loops, DTW transitions, Dijkstra pruning."""
        from dynsurf.cluster import where_tasks_run
        from dynsurf.graph.family_detect import parse_family_spec
        from dynsurf.graph.make import make_graph
        from dynsurf.graph.params import MAX_BLEND_S, GraphParams
        from dynsurf.graph.store import problem_line

        params = GraphParams(alpha=alpha, blend_min=blend_min, blend_max=blend_max,
                             vertices=vertices, seed=seed, max_cost=max_cost,
                             cyclic_factor=cyclic_factor, tile=tile,
                             families=parse_family_spec(family) if family else None)
        check_number("--alpha", alpha, low=0, low_open=True)
        check_number("--blend-min", blend_min, low=0, high=MAX_BLEND_S, low_open=True)
        check_number("--blend-max", blend_max, low=0, high=MAX_BLEND_S, low_open=True)
        check_number("--max-cost", max_cost, low=0, low_open=True)
        check_number("--cyclic-factor", cyclic_factor, low=0, low_open=True)
        check_number("--seed", seed, low=0)
        check_number("--tile", tile, low=0)
        with bars() as shown:
            tasks: dict[str, Task] = {}

            def progress(stage: str, done: int, total: int) -> None:
                if stage not in tasks:
                    tasks[stage] = shown.add(stage, total=total)
                tasks[stage].update(completed=done, total=total)

            def opened(src: GraphInput) -> None:
                info(f"{src.kind} {src.name}: {len(src.motions)} motions, {sum(src.frames)} "
                     f"frames, {src.num_vertices} vertices, {src.fps:g} fps")

            def started(runner: TaskRunner) -> None:
                if runner.workers > 1 or scheduler is not None:
                    info(f"tasks run on {where_tasks_run(runner)}")

            result = make_graph(source, output, params, overwrite=overwrite, report=report,
                                work_dir=work_dir, workers=workers, scheduler=scheduler,
                                progress=progress, on_input=opened, on_runner=started)
        g, st = result.graph, result.stats
        b, a = st.edges_before, st.edges_after
        info(f"alpha {st.alpha:.4g}, blend windows {st.b_min}-{st.b_max} frames, "
             f"{st.evaluated} candidate pairs evaluated")
        info(f"edges per node {b.per_node:.3f} -> {a.per_node:.3f} after pruning "
             f"({b.transition} -> {a.transition} transitions, {a.loop} loops)")
        info(f"cyclic clips: {', '.join(st.cyclic) if st.cyclic else 'none'}")
        for f in g.families:
            info(f"family {f.name}{' (declared)' if f.declared else ''}: " + ", ".join(
                f"{m} {s:.3g} units/s {t:+.3g} deg/s"
                for m, s, t in zip(f.members, f.speeds, f.turns, strict=True)))
        if not g.families:
            info("motion families: none")
        info(f"built in {st.total_s:.1f} s -> {output}")
        for p in st.problems:
            warn(problem_line(p))
        if report is not None:
            info(f"report: {', '.join(str(f) for f in result.report)}")
