"""`dynsurf demo`: build the sample character end to end (cached) and show it."""

from __future__ import annotations

import contextlib
from pathlib import Path

import typer

from dynsurf.commands._options import check_number
from dynsurf.demo import DEMO_SCRIPT, MINUTES, QUICK_MINUTES, Reporter, StageResult
from dynsurf.progress import Task, bars, console, is_quiet, quiet_option


class CliReporter(Reporter):
    """One line per stage on stdout (silenced by --quiet), with a progress bar on stderr while
    it builds (only on a terminal, see dynsurf.progress)."""

    def __init__(self) -> None:
        from dynsurf.progress import console

        self.console = console()
        self._stack: contextlib.ExitStack | None = None
        self._task: Task | None = None

    def print(self, markup: str, *, soft_wrap: bool = False) -> None:
        if not is_quiet():
            self.console.print(markup, soft_wrap=soft_wrap)

    def stage_start(self, index: int, total: int, name: str, what: str) -> None:
        self.print(f"[bold][{index}/{total}] {name}[/bold]  {what}")
        self._stack = contextlib.ExitStack()
        self._task = self._stack.enter_context(bars()).add("checking")

    def stage_progress(self, done: float, total: float, note: str = "") -> None:
        if self._task is not None:
            self._task.update(completed=done, total=total, description=note)

    def _stop_bar(self) -> None:
        if self._stack is not None:
            self._stack.close()
            self._stack, self._task = None, None

    def stage_failed(self, name: str, error: BaseException) -> None:
        self._stop_bar()
        what = "interrupted" if isinstance(error, KeyboardInterrupt) else "failed"
        console(stderr=True).print(f"      [red]{what}[/red]: {name} (the stages before it "
                                   "stay cached)")

    def stage_end(self, result: StageResult) -> None:
        self._stop_bar()
        if result.status == "cached":
            self.print(f"      [green]cached[/green]  {result.path}")
        else:
            self.print(
                f"      [cyan]built[/cyan] in {result.seconds:.1f} s, CPU "
                f"{result.cpu_seconds:.1f} s ({result.reason})  {result.path}"
            )
        if result.over_budget:
            console(stderr=True).print(
                f"      [yellow]warning[/yellow]: {result.seconds:.0f} s, past its "
                f"{result.budget_s:.0f} s budget: the machine is loaded (this process got "
                f"{result.cpu_seconds:.0f} s of CPU in that time); the bone PCA, encoding and "
                "writing after the budget's end cannot be cut short",
                soft_wrap=True)


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo(
        quick: bool = typer.Option(
            False, "--quick", help="Low-resolution sample (walk, run, jump, dance_a), short "
            "training: about half a minute, plus the video with --headless."
        ),
        headless: bool = typer.Option(
            False, "--headless", help="Render DIR/demo.mp4 instead of opening the viewer."
        ),
        out: Path = typer.Option(Path("dynsurf-demo"), "--out", help="Working directory."),
        minutes: float = typer.Option(
            None, "--minutes", help="Budget of the model stage in minutes, more than 0: the "
            f"training stops in time to end within it (default {MINUTES:g}; {QUICK_MINUTES:g} "
            "with --quick)."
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
        quiet: bool = quiet_option(),
    ) -> None:
        """Sample a character, train, build its motion graph and bundle, then play it in the
        browser (or render demo.mp4). Every stage is cached in --out."""
        from dynsurf.commands._options import parse_size
        from dynsurf.demo import DemoConfig, run_demo

        check_number("--minutes", minutes, low=0, low_open=True)
        import time

        t0 = time.perf_counter()
        reporter = CliReporter()
        cfg = DemoConfig(
            out=out, quick=quick, headless=headless, minutes=minutes, codec=codec,
            clips=clips, script=script,
            video_size=parse_size(video_size) if video_size else None,
            rebuild=tuple(rebuild),
        )
        result = run_demo(cfg, reporter)
        reporter.print(f"[bold]ready[/bold] in {time.perf_counter() - t0:.1f} s: "
                       f"{result.character}")
        if result.site is not None:
            from dynsurf.commands._options import open_hint

            reporter.print(f"web page ({result.site_status}): {result.site}; "
                                   f"{open_hint(result.site)}", soft_wrap=True)
        else:
            reporter.print(result.site_status, soft_wrap=True)
        if headless:
            reporter.print(f"video: {result.video}")
            return
        from dynsurf.view.viewer import serve_until_interrupted
        from dynsurf.view.viewer_source import open_source

        serve_until_interrupted(
            open_source(result.character), host=host, port=port, title="dynsurf demo"
        )
