"""`dynsurf demo`: build the sample character end to end (cached) and show it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from dynsurf.demo import DEMO_SCRIPT, StageResult


class RichReporter:
    """One line per stage, with a progress bar while it builds."""

    def __init__(self) -> None:
        from rich.console import Console

        self.console = Console()
        self._progress: Any = None
        self._task: Any = None

    def stage_start(self, index: int, total: int, name: str, what: str) -> None:
        from rich.progress import (
            BarColumn,
            Progress,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        self.console.print(f"[bold][{index}/{total}] {name}[/bold]  {what}")
        if not self.console.is_terminal:
            return  # a log file gets the stage lines only, no bars
        self._progress = Progress(
            SpinnerColumn(),
            TextColumn("  {task.description:<28}"),
            BarColumn(),
            TimeElapsedColumn(),
            console=self.console,
            transient=True,
        )
        self._progress.start()
        self._task = self._progress.add_task("checking", total=None)

    def stage_progress(self, done: float, total: float, note: str = "") -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=done, total=total, description=note)

    def _stop_bar(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None

    def stage_failed(self, name: str, error: BaseException) -> None:
        self._stop_bar()
        what = "interrupted" if isinstance(error, KeyboardInterrupt) else "failed"
        self.console.print(f"      [red]{what}[/red]: {name} (the stages before it stay cached)")

    def stage_end(self, result: StageResult) -> None:
        self._stop_bar()
        if result.status == "cached":
            self.console.print(f"      [green]cached[/green]  {result.path}")
        else:
            self.console.print(
                f"      [cyan]built[/cyan] in {result.seconds:.1f} s ({result.reason})  "
                f"{result.path}"
            )


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo(
        quick: bool = typer.Option(
            False, "--quick", help="Low-resolution sample (walk, run, jump, dance_a), short "
            "training: about a minute, plus the video with --headless."
        ),
        headless: bool = typer.Option(
            False, "--headless", help="Render DIR/demo.mp4 instead of opening the viewer."
        ),
        out: Path = typer.Option(Path("dynsurf-demo"), "--out", help="Working directory."),
        minutes: float = typer.Option(
            None, "--minutes", help="Training budget in minutes (default 2; 0.5 with --quick)."
        ),
        codec: str = typer.Option(None, "--codec", help="Codec to train (default: dynsurf)."),
        clips: str = typer.Option(
            None, "--clips", help="Sample clips (default walk,run,jump,dance_a,kick,spin)."
        ),
        script: str = typer.Option(
            None, "--script", help=f'With --headless: what the video shows (default "{DEMO_SCRIPT}"'
            ", shorter with --quick)."
        ),
        video_size: str = typer.Option(
            None, "--size", help="With --headless: video WIDTHxHEIGHT (default 640x480; 480x360 "
            "with --quick)."
        ),
        port: int = typer.Option(8080, "--port", help="Viewer port."),
        host: str = typer.Option("127.0.0.1", "--host", help="Viewer interface."),
        rebuild: list[str] = typer.Option(
            [], "--rebuild", help="Rebuild this stage (and what follows) even if cached: "
            "dataset, model, graph, character, video. Repeatable."
        ),
    ) -> None:
        """Sample a character, train, build its motion graph and bundle, then play it in the
        browser (or render demo.mp4). Every stage is cached in --out."""
        from dynsurf.commands.render import parse_size
        from dynsurf.demo import DemoConfig, run_demo

        reporter = RichReporter()
        cfg = DemoConfig(
            out=out, quick=quick, headless=headless, minutes=minutes, codec=codec,
            clips=clips, script=script,
            video_size=parse_size(video_size) if video_size else None,
            rebuild=tuple(rebuild),
        )
        result = run_demo(cfg, reporter)
        total = sum(r.seconds for r in result.stages.values())
        reporter.console.print(f"[bold]ready[/bold] in {total:.1f} s: {result.character}")
        if result.site is not None:
            from dynsurf.commands.web import open_hint

            reporter.console.print(f"web page ({result.site_status}): {result.site}; "
                                   f"{open_hint(result.site)}", soft_wrap=True)
        else:
            reporter.console.print(result.site_status, soft_wrap=True)
        if headless:
            reporter.console.print(f"video: {result.video}")
            return
        from dynsurf.view.viewer import serve_until_interrupted
        from dynsurf.view.viewer_source import open_source

        serve_until_interrupted(
            open_source(result.character), host=host, port=port, title="dynsurf demo"
        )
