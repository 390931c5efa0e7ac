"""`dynsurf demo` as a library call: sample → train → graph → bundle (→ video), cached.

Layout of the demo directory (default ``./dynsurf-demo``)::

    DIR/demo.json     what each stage was built from (parameters, inputs' fingerprints)
    DIR/dataset/      the sample character's motions        (dynsurf sample)
    DIR/model/        the trained codec and latents         (dynsurf train)
    DIR/graph/        the motion graph                      (dynsurf graph)
    DIR/character/    the character bundle                  (dynsurf bundle)
    DIR/demo.mp4      with --headless: a scripted animation (dynsurf render)
    DIR/site/         the static web player of the character    (dynsurf web)

A stage is reused when its output is still the one recorded (same files, sizes and
modification times), its manifest opens, its parameters are unchanged and each of its inputs is
still the output it was built from; otherwise it is rebuilt, and so is everything after it.
The web site is written after the stages whenever it is missing or was made from another
character or dynsurf version (`write_demo_site`; skipped, with the reason, for a codec that
cannot be exported).
Each stage's library writes atomically and `demo.json` is rewritten after every stage, so an
interrupted demo resumes at the stage it was in."""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from dynsurf.atomic import atomic_write_json
from dynsurf.codec.structure import NotExportableError
from dynsurf.errors import FormatError, InputError
from dynsurf.version import __version__

FORMAT_NAME = "dynsurf.demo"
FORMAT_VERSION = 1
STAGES = ("dataset", "model", "graph", "character", "video")

#: full demo: the four motions of the paper's figures plus two that show off transitions
FULL_CLIPS = "walk,run,jump,dance_a,kick,spin"
QUICK_CLIPS = "walk,run,jump,dance_a"
DEMO_SCRIPT = "walk 3s, run 3s, jump, walk 2s, dance_a 3s, walk 2s"
QUICK_SCRIPT = "walk 2s, run 2s, jump, walk 1s, dance_a 2s, walk 1s"
VIDEO_SIZE = (640, 480)
QUICK_VIDEO_SIZE = (480, 360)
#: the graph measures similarity on this many (seeded, random) vertices: the full mesh takes
#: minutes on two cores for the same transitions
GRAPH_VERTICES = 2000
#: the model stage's budget in minutes (whole stage: fit, finalisation, encoding, writing)
MINUTES = 0.75
QUICK_MINUTES = 0.25
#: the work after the last sweep (bones of every frame, the latent's PCA and size search,
#: encoding, writing) costs about this many sweeps: measured on the full demo, 18-20.5 s of
#: CPU after sweeps of 10.5-11.5 s (1.7-1.8 sweeps), taken as 2
TAIL_SWEEPS = 2.0


@dataclass
class DemoConfig:
    """What the demo builds. `None` fields take the mode's default (see `resolved`)."""

    out: Path = Path("dynsurf-demo")
    quick: bool = False  # low-resolution sample, short training
    headless: bool = False  # render DIR/demo.mp4 instead of serving the viewer
    minutes: float | None = None  # model stage budget (default MINUTES, or QUICK_MINUTES)
    codec: str | None = None  # default: the registry's default codec
    clips: str | None = None
    seed: int = 0
    script: str | None = None  # default DEMO_SCRIPT, or QUICK_SCRIPT with quick
    video_size: tuple[int, int] | None = None  # default VIDEO_SIZE, or QUICK_VIDEO_SIZE
    rebuild: tuple[str, ...] = ()  # stages to rebuild even if cached

    def resolved(self) -> DemoConfig:
        """The config with every default filled in, checked before any stage runs."""
        from dynsurf.codec.registry import DEFAULT_CODEC

        if not self.headless and (self.script is not None or self.video_size is not None):
            raise InputError("--script and --size shape the --headless video: add --headless "
                             "(the viewer plays whatever you click)")
        c = DemoConfig(**asdict(self))
        c.out = Path(self.out)
        c.minutes = self.minutes if self.minutes is not None else (
            QUICK_MINUTES if self.quick else MINUTES)
        c.codec = self.codec or DEFAULT_CODEC
        c.clips = self.clips or (QUICK_CLIPS if self.quick else FULL_CLIPS)
        c.script = self.script or (QUICK_SCRIPT if self.quick else DEMO_SCRIPT)
        size = self.video_size or (QUICK_VIDEO_SIZE if self.quick else VIDEO_SIZE)
        c.video_size = (int(size[0]), int(size[1]))
        c.rebuild = tuple(self.rebuild)
        for s in c.rebuild:
            if s not in STAGES:
                raise InputError(f"--rebuild {s!r}: stages are {', '.join(STAGES)}")
        if c.minutes <= 0:
            raise InputError(f"--minutes must be positive, got {c.minutes}")
        if c.headless:
            _check_video_script(c.script, c.clips)
        return c

    @property
    def resolution(self) -> str:
        return "low" if self.quick else "full"


def _check_video_script(script: str, clips: str) -> None:
    """Refuse, before any stage runs, a --headless script the video stage could not render:
    bad syntax, a motion the sampled clips lack (the sample names each motion after its clip),
    or more than one render's length."""
    from dynsurf.data.sample.clips import resolve_clip_names
    from dynsurf.synth.drivers import MAX_SECONDS
    from dynsurf.synth.script import parse_script

    try:
        actions = parse_script(script, resolve_clip_names(clips))
    except InputError as e:
        raise InputError(f"--script {script!r}: {e}") from None
    seconds = sum(a.duration_frames(30.0) or 0 for a in actions) / 30.0
    if seconds > MAX_SECONDS:
        raise InputError(f"--script lasts {seconds:g} s, more than the {MAX_SECONDS:g} s one "
                         "render makes")


@dataclass
class StageResult:
    name: str
    path: Path
    status: str  # "built" | "cached"
    seconds: float
    reason: str = ""  # why it was (re)built
    cpu_seconds: float = 0.0  # CPU time of this process (all its threads) in the stage
    budget_s: float | None = None  # the model stage's budget

    @property
    def over_budget(self) -> bool:
        """Built past its budget: on a machine so loaded that one sweep and the finalisation
        (codec work that cannot stop part way) alone take longer."""
        return (self.status == "built" and self.budget_s is not None
                and self.seconds > 1.05 * self.budget_s)


@dataclass
class DemoResult:
    out: Path
    stages: dict[str, StageResult] = field(default_factory=dict)
    site: Path | None = None  # DIR/site, the static web player (None: not exportable)
    site_status: str = ""  # "written" | "up to date" | why it was skipped

    @property
    def character(self) -> Path:
        return self.stages["character"].path

    @property
    def video(self) -> Path | None:
        r = self.stages.get("video")
        return r.path if r else None


class Reporter:
    """Progress hooks; the default is silent. `dynsurf demo` passes a rich one."""

    def stage_start(self, index: int, total: int, name: str, what: str) -> None: ...

    def stage_progress(self, done: float, total: float, note: str = "") -> None: ...

    def stage_end(self, result: StageResult) -> None: ...

    def stage_failed(self, name: str, error: BaseException) -> None: ...


# ------------------------------------------------------------------ fingerprints & records


def fingerprint(path: Path) -> str | None:
    """Identity of a stage's output: every file's relative path, size and mtime (cheap, and
    changes whenever anything rewrites it). None if it does not exist."""
    if not path.exists():
        return None
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for p in files:
        st = p.stat()
        rel = p.name if p == path else str(p.relative_to(path))
        h.update(f"{rel}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:20]


def _read_records(out: Path) -> dict[str, Any]:
    f = out / "demo.json"
    if not f.is_file():
        return {}
    try:
        d = json.loads(f.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise FormatError(f"{f}: unreadable demo record ({e}); delete it to rebuild") from e
    if d.get("format") != FORMAT_NAME or d.get("version") != FORMAT_VERSION:
        return {}  # another version's record: rebuild everything
    return dict(d.get("stages", {}))


def _write_records(out: Path, records: dict[str, Any]) -> None:
    atomic_write_json(
        out / "demo.json", {"format": FORMAT_NAME, "version": FORMAT_VERSION, "stages": records}
    )


def _check_out_dir(out: Path) -> None:
    """Refuse to take over a non-empty directory that is not a demo directory."""
    if out.exists() and not out.is_dir():
        raise InputError("the demo output must be a directory", path=out)
    if out.is_dir() and not (out / "demo.json").exists():
        ours = {*STAGE_PATHS.values(), SITE_PATH}
        stray = [p.name for p in out.iterdir() if p.name not in ours]
        if stray:
            raise InputError(
                f"not a dynsurf demo directory and not empty (has {', '.join(sorted(stray)[:3])}"
                "); choose another --out",
                path=out,
            )


STAGE_PATHS = {
    "dataset": "dataset",
    "model": "model",
    "graph": "graph",
    "character": "character",
    "video": "demo.mp4",
}
#: the web player's folder (written after the stages, see write_demo_site)
SITE_PATH = "site"
STAGE_INPUTS = {
    "dataset": (),
    "model": ("dataset",),
    "graph": ("model",),
    "character": ("model", "graph"),
    "video": ("character",),
}


# ------------------------------------------------------------------ the stages


def _validate(name: str, path: Path) -> None:
    """Open the output's manifest (cheaply): raises if it is not a valid artifact."""
    if name == "dataset":
        from dynsurf.data.dataset import Dataset

        Dataset.open(path)
    elif name == "model":
        from dynsurf.model.store import read_model_json

        read_model_json(path)
    elif name == "graph":
        from dynsurf.graph.graph_file import read_manifest

        read_manifest(path)
    elif name == "character":
        from dynsurf.bundle import read_manifest as read_character_manifest

        read_character_manifest(path)
    elif not (path.is_file() and path.stat().st_size > 0):
        raise FormatError(f"{path}: missing or empty")


def stage_params(name: str, c: DemoConfig) -> dict[str, Any]:
    """The parameters a stage's output depends on (besides its inputs), with the version of
    dynsurf that built it (a new release rebuilds; edits to the code in between do not)."""
    return {"dynsurf": __version__, **_own_params(name, c)}


def _own_params(name: str, c: DemoConfig) -> dict[str, Any]:
    if name == "dataset":
        return {"clips": c.clips, "resolution": c.resolution, "fps": 30.0, "seed": c.seed}
    if name == "model":
        return {"codec": c.codec, "minutes": c.minutes, "seed": c.seed}
    if name == "graph":
        return {"vertices": GRAPH_VERTICES, "seed": c.seed}
    if name == "character":
        return {}
    return {"script": c.script, "size": list(c.video_size or VIDEO_SIZE)}


def _build(name: str, c: DemoConfig, path: Path, report: Reporter) -> None:
    out = c.out
    if name == "dataset":
        from dynsurf.data.sample.generate import build_sample

        def posing(done: int, total: int, seq: str) -> None:
            report.stage_progress(done, total, f"posing {seq}" if seq else "writing")

        build_sample(
            path, clips=str(c.clips), resolution=c.resolution, seed=c.seed, overwrite=True,
            progress=posing,
        )
    elif name == "model":
        train_in_budget(out / "dataset", path, c, report)
    elif name == "graph":
        from dynsurf.graph.make import make_graph
        from dynsurf.graph.params import GraphParams

        def graphed(stage: str, done: int, total: int) -> None:
            report.stage_progress(done, max(total, 1), stage)

        # at most GRAPH_VERTICES: a smaller mesh is measured on all its vertices
        make_graph(out / "model", path, GraphParams(vertices=GRAPH_VERTICES, seed=c.seed),
                   overwrite=True, progress=graphed)
    elif name == "character":
        from dynsurf.bundle import make_bundle

        make_bundle(out / "model", out / "graph", path, overwrite=True)
    else:
        assert c.script is not None and c.video_size is not None
        render_demo_video(out / "character", path, c.script, c.video_size, report)


class _BudgetReached(KeyboardInterrupt):
    """Raised from the fit's progress callback: the codec turns a KeyboardInterrupt into
    "stop here, finalise the best sweep so far" (its Ctrl-C contract), which is what a budget
    needs. A subclass, so the demo tells it from a real Ctrl-C."""


class StageBudget:
    """Keeps a training stage within `seconds` of wall time, whatever the machine's load:
    after each sweep (epoch) it measures how long a sweep takes *now* and stops the fit once
    the next sweep plus the work after the last one (`tail_sweeps` sweeps' worth) would end
    past the budget. The first sweep always runs (a model needs one)."""

    def __init__(self, seconds: float, tail_sweeps: float = TAIL_SWEEPS,
                 clock: Any = time.perf_counter) -> None:
        self.seconds = seconds
        self.tail_sweeps = tail_sweeps
        self.clock = clock
        self.start = clock()
        self.last = self.start
        self.sweeps: list[float] = []  # wall seconds of each sweep (the first with the setup)
        self.stopped = False

    def elapsed(self) -> float:
        return float(self.clock() - self.start)

    def after_sweep(self) -> None:
        """Call after each sweep; raises `_BudgetReached` when the next would not fit."""
        now = self.clock()
        self.sweeps.append(float(now - self.last))
        self.last = now
        sweep = max(self.sweeps[-2:])  # the load may have grown: the slower of the last two
        if self.elapsed() + sweep * (1.0 + self.tail_sweeps) > self.seconds:
            self.stopped = True
            raise _BudgetReached


def train_in_budget(dataset: Path, path: Path, c: DemoConfig, report: Reporter,
                    tail_sweeps: float | None = None) -> None:
    """`train` (the call behind `dynsurf train`) with the demo's codec and seed, the whole
    stage (imports, fit, finalisation, encoding, writing) kept within `c.minutes`: the end of
    the budget is the codec's deadline (`FitConfig.deadline`), which the default codec keeps
    itself, reserving its finishing work from its own measured durations (`keeps_deadline`,
    codec/skin/reserve.py); for other codecs, or with an explicit `tail_sweeps`,
    `StageBudget` stops the fit after a sweep too (docs/demo.md). A stop at the budget is
    recorded in model.json as the codec records its own (`training.stopped: "minutes"`), with
    `budget_s` and `stopped_by: "dynsurf demo"`; a real Ctrl-C stays an interruption."""
    seconds = 60.0 * float(c.minutes or MINUTES)
    deadline = time.monotonic() + seconds  # first: the imports below count too
    budget = StageBudget(seconds, TAIL_SWEEPS if tail_sweeps is None else tail_sweeps)

    from dynsurf.atomic import atomic_write_json
    from dynsurf.codec.base import FitConfig
    from dynsurf.codec.registry import get_codec_class
    from dynsurf.model.store import read_model_json
    from dynsurf.model.train import TrainParams, train

    # a codec that keeps the deadline itself reserves its finishing work from its own
    # measured durations (codec/skin/reserve.py); the sweep-count estimate is for the others
    watch = tail_sweeps is not None or not get_codec_class(str(c.codec)).keeps_deadline

    def trained(rec: dict[str, Any]) -> None:
        err = rec.get("val_error") or rec.get("train_error")
        note = f"epoch {rec.get('epoch')}" + (f", error {err:.3g}" if err else "")
        report.stage_progress(min(budget.elapsed(), seconds), seconds, note)
        if watch and rec.get("stage") != "final":
            budget.after_sweep()

    fit = FitConfig(minutes=c.minutes, seed=c.seed, deadline=deadline)
    train(dataset, path, TrainParams(codec=str(c.codec), fit=fit), overwrite=True,
          progress=trained)
    if budget.stopped:
        meta = read_model_json(path)
        training = dict(meta.get("training", {}))
        if training.get("stopped") == "interrupted":
            training.update(stopped="minutes", interrupted=False, budget_s=seconds,
                            stopped_by="dynsurf demo")
            atomic_write_json(path / "model.json", {**meta, "training": training})
    elif budget.elapsed() >= seconds:  # the codec's deadline stopped it: say whose it was
        meta = read_model_json(path)
        training = dict(meta.get("training", {}))
        if training.get("stopped") == "minutes":
            training.update(budget_s=seconds, stopped_by="dynsurf demo")
            atomic_write_json(path / "model.json", {**meta, "training": training})


def render_demo_video(
    character: Path, path: Path, script: str, size: tuple[int, int], report: Reporter
) -> int:
    """Render the scripted animation to `path` (mp4) through `render_request`, the call
    behind `dynsurf render`; returns the number of frames."""
    from dynsurf.view.render_job import RenderOptions, RenderRequest, RenderResult, render_request

    def staged(stage: str, total: int | None = None) -> Callable[[int], None]:
        if stage != "render":  # the first pass (the camera's survey) shows no bar
            return lambda n: None
        done = [0]

        def rendered(n: int) -> None:
            done[0] += n
            report.stage_progress(done[0], total or 1, "rendering")

        return rendered

    result = render_request(character, RenderRequest(script=script),
                            RenderOptions(output=path, size=size, overwrite=True), staged)
    assert isinstance(result, RenderResult)  # a script run, not a strip
    return result.frames


STAGE_TITLES = {
    "dataset": "sample the character",
    "model": "train the codec",
    "graph": "build the motion graph",
    "character": "bundle the character",
    "video": "render demo.mp4",
}


def _describe(name: str, c: DemoConfig) -> str:
    if name == "dataset":
        return f"{c.resolution} resolution, clips {c.clips}"
    if name == "model":
        return f"codec {c.codec}, budget {60 * float(c.minutes or MINUTES):g} s"
    if name == "video":
        w, h = c.video_size or VIDEO_SIZE
        return f'{w}x{h}, script "{c.script}"'
    if name == "graph":
        return f"similarity on {GRAPH_VERTICES} vertices at most"
    return ""


def run_demo(config: DemoConfig, report: Reporter | None = None) -> DemoResult:
    """Build (or reuse) every stage of the demo in `config.out`; returns what was done."""
    c = config.resolved()
    report = report or Reporter()
    out = c.out
    _check_out_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    records = _read_records(out)
    stages = [s for s in STAGES if s != "video" or c.headless]
    result = DemoResult(out=out)
    for i, name in enumerate(stages, start=1):
        path = out / STAGE_PATHS[name]
        params = stage_params(name, c)
        inputs = {up: fingerprint(out / STAGE_PATHS[up]) for up in STAGE_INPUTS[name]}
        detail = _describe(name, c)
        what = STAGE_TITLES[name] + (f" ({detail})" if detail else "")
        report.stage_start(i, len(stages), name, what)
        t0, cpu0 = time.perf_counter(), time.process_time()
        reason = _stale(name, path, params, inputs, records.get(name), name in c.rebuild)
        if reason:
            records.pop(name, None)
            _write_records(out, records)  # forget the old output before replacing it
            report.stage_progress(0, 1, reason)
            try:
                _build(name, c, path, report)
                _validate(name, path)
            except BaseException as e:  # Ctrl-C included: earlier stages stay cached
                report.stage_failed(name, e)
                raise
            records[name] = {
                "params": params,
                "inputs": inputs,
                "output": fingerprint(path),
                "seconds": round(time.perf_counter() - t0, 3),
                "cpu_seconds": round(time.process_time() - cpu0, 3),
                "built_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            }
            interrupted = name == "model" and _training_interrupted(path)
            if interrupted:
                records[name]["interrupted"] = True
            _write_records(out, records)
            if interrupted:
                # the trainer turns Ctrl-C into "keep the best model so far"; the demo stops
                # there, and the next run trains again
                err = KeyboardInterrupt()
                report.stage_failed(name, err)
                raise err
        status = "built" if reason else "cached"
        res = StageResult(name, path, status, time.perf_counter() - t0, reason,
                          time.process_time() - cpu0,
                          60.0 * float(c.minutes or MINUTES) if name == "model" else None)
        result.stages[name] = res
        report.stage_end(res)
    result.site, result.site_status = write_demo_site(out)
    return result


def write_demo_site(out: Path) -> tuple[Path | None, str]:
    """Write DIR/site/ (`dynsurf web`) from DIR/character unless it is already the site of
    that very character; returns (site or None, "written" / "up to date" / why not)."""
    from dynsurf.deploy.site import read_site_marker, write_site

    site = out / SITE_PATH
    note: dict[str, object] = {"demo_character": fingerprint(out / "character"),
                               "dynsurf": __version__}
    if read_site_marker(site).get("note") == note:
        return site, "up to date"
    try:
        write_site(out / "character", site, overwrite=True, note=note)
    except (NotExportableError, InputError) as e:  # a dense codec; a DIR/site that is not ours
        return None, f"no web page: {e}"
    return site, "written"


def _stale(
    name: str,
    path: Path,
    params: dict[str, Any],
    inputs: dict[str, str | None],
    record: dict[str, Any] | None,
    forced: bool,
) -> str:
    """Why the stage must be (re)built, or "" if its output can be reused."""
    if forced:
        return "--rebuild"
    if record is None:
        return "not built yet" if not path.exists() else "no record of how it was built"
    if record.get("interrupted"):
        return "its training was interrupted"
    if record.get("params") != params:
        changed = sorted(
            k for k in set(params) | set(record.get("params", {}))
            if params.get(k) != record.get("params", {}).get(k)
        )
        return f"parameters changed ({', '.join(changed)})"
    if record.get("inputs") != inputs:
        return "its input changed"
    if record.get("output") != fingerprint(path):
        return "its output was modified or removed"
    try:
        _validate(name, path)
    except Exception as e:  # noqa: BLE001 - any failure to open means rebuild
        return f"its output does not open ({e})"
    return ""


def _training_interrupted(model: Path) -> bool:
    from dynsurf.model.store import read_model_json

    training = read_model_json(model).get("training", {})
    return bool(training.get("interrupted")) or training.get("stopped") == "interrupted"
