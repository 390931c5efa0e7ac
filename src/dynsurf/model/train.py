"""`dynsurf train` as a library call: split the dataset, fit a codec, encode every frame,
write the model directory.

Validation frames are sampled at random from the training motions (as the paper does);
`holdout` motions are kept out of training entirely. After fitting, *all* frames of all
motions (validation and held-out included) are encoded, so the model holds a latent for
every global frame index.

The training and validation frames stay memory-mapped (`frame_views`): a codec that reads
them chunk by chunk (the default codec) never holds more than its fit frames and a chunk;
the others get them gathered into arrays (`Codec.fit_view`). With `FitConfig.runner` the
encoding of every motion runs as tasks over (motion, frame range) chunks."""

from __future__ import annotations

import errno
import os
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager, nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dynsurf.atomic import prepare_output
from dynsurf.cluster import TaskRunner, check_runner_args, open_runner, usable_cores
from dynsurf.codec.base import Codec, FitConfig, ProgressFn, encode_chunked, resume_checkpoint
from dynsurf.codec.frames import FrameSource, FrameView
from dynsurf.codec.mapped import encode_mapped
from dynsurf.codec.registry import CODECS, get_codec_class
from dynsurf.codec.skin.reserve import deadline_threads
from dynsurf.data.dataset import Dataset
from dynsurf.errors import DynsurfError, InputError, OutputError
from dynsurf.model.store import KIND as MODEL_KIND
from dynsurf.model.store import ModelFields, describe, save_model
from dynsurf.progress import secondary_rank

if TYPE_CHECKING:
    from dynsurf.codec.dense.ddp import Group, TorchrunEnv

ENCODE_BLOCK = 256  # frames encoded at a time, at most...
ENCODE_FLOATS = 4_000_000  # ...and at most this many coordinates (16 MB of float32 frames)


def encode_block(num_vertices: int) -> int:
    """Frames per encoding block for meshes of `num_vertices` vertices: `ENCODE_BLOCK`, fewer
    for large meshes, so a block of frames (and the codec's copy of it) stays bounded."""
    return max(1, min(ENCODE_BLOCK, ENCODE_FLOATS // max(1, 3 * num_vertices)))


@dataclass
class Split:
    """Which frames train, which validate, which motions are held out."""

    validation: dict[str, list[int]] = field(default_factory=dict)
    holdout: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"validation": {k: list(map(int, v)) for k, v in self.validation.items()},
                "holdout": list(self.holdout)}

    def train_indices(self, name: str, frames: int) -> np.ndarray:
        """Training frame indices `(n,)` int64 of motion `name` (`frames` long): none when held
        out, else all but its validation frames."""
        if name in self.holdout:
            return np.zeros(0, np.int64)
        mask = np.ones(frames, bool)
        mask[np.asarray(self.validation.get(name, []), np.int64)] = False
        return np.nonzero(mask)[0]


def make_split(
    dataset: Dataset, val_fraction: float, holdout: list[str] | tuple[str, ...] = (), seed: int = 0
) -> Split:
    """Random validation frames (a `val_fraction` of each training motion), seeded."""
    if not 0.0 <= val_fraction < 1.0:
        raise InputError(f"validation fraction must be in [0, 1), got {val_fraction}")
    for h in holdout:
        if h not in dataset.motion_names:
            raise InputError(
                f"held-out motion {h!r}: dataset has no such motion "
                f"(it has: {', '.join(dataset.motion_names)})",
                path=dataset.path,
            )
    train_seqs = [s for s in dataset.meta.motions if s.name not in holdout]
    if not train_seqs:
        raise InputError("every motion is held out: nothing left to train on")
    rng = np.random.default_rng(seed)
    val: dict[str, list[int]] = {}
    for s in train_seqs:
        n_val = int(round(val_fraction * s.frames))
        n_val = min(n_val, s.frames - 1)
        val[s.name] = sorted(rng.choice(s.frames, size=n_val, replace=False).tolist())
    return Split(validation=val, holdout=list(holdout))


def _frame_source(vertices: np.ndarray) -> FrameSource:
    """Where a motion's frames `(T, N, 3)` are: its memory-mapped file when it is one (read
    again by range, in whichever process reads it), else the array itself."""
    if isinstance(vertices, np.memmap) and vertices.filename:
        return Path(vertices.filename)
    return vertices


def frame_views(dataset: Dataset, split: Split) -> tuple[FrameView, FrameView]:
    """(training frames, validation frames), centred `(F, N, 3)` / `(V, N, 3)` float32 views
    of the dataset's memory-mapped motions, in dataset order: nothing is read until a codec
    asks for frames (`FrameView`)."""
    tr: list[tuple[FrameSource, np.ndarray | None]] = []
    va: list[tuple[FrameSource, np.ndarray | None]] = []
    for seq in dataset:
        if seq.name in split.holdout:
            continue
        src = _frame_source(seq.vertices)
        tr.append((src, split.train_indices(seq.name, len(seq))))
        vi = np.asarray(split.validation.get(seq.name, []), np.int64)
        if len(vi):
            va.append((src, vi))
    n = dataset.num_vertices
    return FrameView(tr, n), FrameView(va, n)


def gather_frames(dataset: Dataset, split: Split) -> tuple[np.ndarray, np.ndarray]:
    """(training frames, validation frames), centred `(F, N, 3)` float32, in dataset order,
    gathered into memory (`frame_views` without the reading)."""
    train, val = frame_views(dataset, split)
    return np.asarray(train), np.asarray(val)


def encode_motion(codec: Codec, vertices: np.ndarray) -> np.ndarray:
    """Latents `(T, d)` float32 of one motion's centred vertices `(T, N, 3)`, encoded in
    bounded blocks (`encode_block`)."""
    return encode_chunked(codec, vertices, encode_block(int(np.shape(vertices)[1])))


def encode_motions(codec: Codec, dataset: Dataset, runner: TaskRunner | None = None
                   ) -> dict[str, np.ndarray]:
    """Latents `(T, d)` float32 of every motion of `dataset` (name -> latents), encoded
    `encode_block` frames at a time: in this process, or with a runner as one task per
    (motion, frame range), the codec sent to the workers once."""
    if runner is None:
        return {seq.name: encode_motion(codec, seq.vertices) for seq in dataset}
    seqs = list(dataset)
    views = [FrameView([(_frame_source(s.vertices), None)], dataset.num_vertices)
             for s in seqs]
    encoded = encode_mapped(runner, codec, views, encode_block(dataset.num_vertices))
    return {s.name: z for s, z in zip(seqs, encoded, strict=True)}


def default_checkpoint(out: Path) -> Path:
    """Checkpoint file beside the model directory (the model itself is written atomically)."""
    return out.with_name(out.name + ".checkpoint.pt")


@contextmanager
def training_claim(out: Path) -> Iterator[None]:
    """Claim output `out` for one training run: a second run of the same output (which would
    share and delete the first's checkpoint, train in full and then fail on the finished
    model) is refused at once. The claim is a Linux abstract socket named after the output's
    real path: no file is made, and the kernel drops it when the process ends, even by
    `kill -9`. Elsewhere there is no claim."""
    import hashlib
    import socket
    import sys

    if not sys.platform.startswith("linux"):
        yield
        return
    real = os.path.realpath(out)
    key = hashlib.sha256(real.encode("utf-8", "surrogateescape")).hexdigest()[:32]
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        try:
            sock.bind(f"\0dynsurf-train-{key}")
        except OSError as e:
            if e.errno != errno.EADDRINUSE:
                raise
            raise OutputError("another dynsurf process is training this model now: wait for "
                              "it to finish, or choose another output", path=out) from None
        yield
    finally:
        sock.close()


def _torchrun() -> TorchrunEnv | None:
    """This process's torchrun group (`dynsurf.codec.dense.ddp.torchrun_env`), None for one process;
    torch is imported only under torchrun."""
    if "WORLD_SIZE" not in os.environ:
        return None
    from dynsurf.codec.dense.ddp import torchrun_env

    return torchrun_env()


def _process_group(env: TorchrunEnv | None, device: str) -> AbstractContextManager[Group | None]:
    if env is None:
        return nullcontext()
    from dynsurf.codec.dense.ddp import process_group

    return process_group(env, device)


def train_model(
    dataset: Dataset | str | Path,
    out: str | Path,
    *,
    codec_name: str,
    config: FitConfig,
    val_fraction: float = 0.2,
    holdout: list[str] | tuple[str, ...] = (),
    overwrite: bool = False,
    progress: ProgressFn | None = None,
    keep_checkpoint: bool = False,
) -> Path:
    """Fit `codec_name` on `dataset` and write the model directory `out`; returns its path.

    A KeyboardInterrupt during fitting still produces a model (the codec returns its best
    weights so far; model.json records `training.interrupted`).

    Checkpoint (`config.checkpoint`, default `default_checkpoint(out)`): without
    `config.resume` a checkpoint left there by an earlier run is discarded before fitting
    (`stale_checkpoint` tells a caller whether there is one). Once the model is written the
    checkpoint is removed, unless `keep_checkpoint` or the training was interrupted (then it
    is what a resumed run continues from).

    Under torchrun (docs/codecs.md, "Training the torch codecs on several processes / GPUs")
    every rank calls this; they train one model data-parallel in one process group, rank 0
    alone claims and writes the output and the checkpoint, the others wait for it and
    return the same path. Only the torch codecs (`Codec.data_parallel`) train so."""
    ds = dataset if isinstance(dataset, Dataset) else Dataset.open(dataset)
    out = Path(out)
    env = _torchrun()
    if env is not None and not get_codec_class(codec_name).data_parallel:
        torch_codecs = [n for n in CODECS if get_codec_class(n).data_parallel]
        raise InputError(f"codec {codec_name!r} does not train under torchrun (only "
                         f"{', '.join(torch_codecs)} do): run `dynsurf train` as one process")
    with _process_group(env, config.device) as group, ExitStack() as claim:
        main = group is None or group.is_main

        def on_rank_0(step: Callable[[], None]) -> None:
            """`step()` on rank 0 only; every rank stops when it fails there."""
            error: DynsurfError | None = None
            if main:
                try:
                    step()
                except DynsurfError as e:
                    if group is None:
                        raise
                    error = e
            if group is not None:
                group.agree(error)

        overwrite = overwrite or config.resume  # resuming continues the run that wrote `out`

        def claim_output() -> None:
            claim.enter_context(training_claim(out))  # one run per output at a time
            prepare_output(out, overwrite=overwrite, kind=MODEL_KIND)  # before any training

        on_rank_0(claim_output)
        codec_cls = get_codec_class(codec_name)
        split = make_split(ds, val_fraction, holdout, config.seed)
        train, val = frame_views(ds, split)  # memory-mapped: read chunk by chunk
        if len(train) < 2:
            raise InputError(f"only {len(train)} training frame(s) after the split", path=ds.path)
        if config.checkpoint is None:
            config.checkpoint = default_checkpoint(out)
        checkpoint = Path(config.checkpoint)

        def take_checkpoint() -> None:
            if config.resume:
                resume_checkpoint(config)
            elif checkpoint.is_file():
                checkpoint.unlink()  # an earlier run's: this run starts afresh, writes its own

        on_rank_0(take_checkpoint)

        history: list[dict[str, Any]] = []

        def record(rec: dict[str, Any]) -> None:
            history.append({k: rec.get(k) for k in
                            ("epoch", "elapsed_s", "train_error", "val_error")})
            if progress is not None:
                progress(rec)

        t0 = time.perf_counter()
        fit_config = config
        if config.deadline is None and config.minutes is not None:  # --minutes holds inside
            fit_config = replace(config, deadline=time.monotonic() + 60.0 * config.minutes)
        codec = codec_cls.fit_view(train, val if len(val) else None, ds.faces, fit_config,
                                   record)
        elapsed = time.perf_counter() - t0
        fit_info = codec.fit_info.copy()
        interrupted = bool(fit_info.get("interrupted")) or fit_info.get("stopped") == "interrupted"
        if not main:  # rank 0 writes the model; wait for it (not after a Ctrl-C: it may be gone)
            if group is not None and not interrupted:
                group.barrier()
            return out
        # a resumed fit reports the whole history, the epochs before the resume included
        history = [{k: h.get(k) for k in ("epoch", "elapsed_s", "train_error", "val_error")}
                   for h in fit_info.pop("history", None) or history]

        with deadline_threads(fit_config.deadline):  # the budget holds through encoding too
            latents = encode_motions(codec, ds, config.runner)
        roots = {seq.name: np.asarray(seq.root, np.float32) for seq in ds}

        vals = [h["val_error"] for h in history if h.get("val_error") is not None]
        training = {
            "epochs": history[-1]["epoch"] if history else 0,
            "elapsed_s": round(elapsed, 3),
            "train_frames": int(len(train)),
            "validation_frames": int(len(val)),
            "best_val_error": min(vals) if vals else None,
            "final_train_error": history[-1]["train_error"] if history else None,
            "seed": config.seed,
            "options": dict(config.options),
            "history": history,
            **fit_info,
        }
        meta: ModelFields = {
            "topology_hash": ds.topology_hash,
            "dataset": {"name": ds.name, "path": str(Path(ds.path).resolve()),
                        "content_hash": ds.content_hash()},
            "fps": ds.fps,
            "units": ds.meta.units,
            "up_axis": ds.meta.up_axis,
            "sequences": [{"name": s.name, "frames": s.frames} for s in ds.meta.motions],
            "split": split.to_json(),
            "training": training,
        }
        path = save_model(out, codec, latents, roots, ds.faces, meta, overwrite=overwrite)
        if not keep_checkpoint and not interrupted:
            checkpoint.unlink(missing_ok=True)
        if group is not None and not interrupted:
            group.barrier()
        return path


def stale_checkpoint(out: str | Path, config: FitConfig) -> Path | None:
    """The checkpoint of an earlier run that `train_model(out, config)` would discard (None
    when there is none or the run resumes from it)."""
    path = Path(config.checkpoint) if config.checkpoint is not None else default_checkpoint(
        Path(out))
    return path if not config.resume and path.is_file() else None


DEVICES = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class TrainParams:
    """The training stage's settings beside the fit's own (`fit`: latent size, budget,
    seed, device, options): the codec, the split, where the tasks run and how many torch
    threads, and whether the checkpoint outlives the model. `check` holds the stage's
    policy: a known device, no more threads than the machine has, and no Dask runner for a
    codec that trains data-parallel under torchrun instead."""

    codec: str
    fit: FitConfig = field(default_factory=FitConfig)
    val_fraction: float = 0.2
    holdout: tuple[str, ...] = ()
    threads: int | None = None  # torch's CPU threads (None: torch's choice)
    workers: int | None = None  # a local Dask cluster of this many processes
    scheduler: str | None = None  # or a running scheduler
    keep_checkpoint: bool = False

    def check(self) -> None:
        """One InputError for the first setting that cannot run here."""
        if self.threads is not None and self.threads > max(2, usable_cores()):
            raise InputError(f"--threads {self.threads}: this machine has {usable_cores()} "
                             f"core(s); give --threads {max(2, usable_cores())} or fewer")
        check_runner_args(self.workers, self.scheduler)
        spread = (self.workers is not None and self.workers > 1) or self.scheduler is not None
        if spread and get_codec_class(self.codec).data_parallel:
            raise InputError(f"--workers and --scheduler spread the dynsurf codec's fit; the "
                             f"{self.codec} codec trains on several processes or GPUs under "
                             "torchrun instead: torchrun --standalone --nproc-per-node N -m "
                             "dynsurf.cli train ... (docs/codecs.md)")
        if self.fit.device not in DEVICES:
            raise InputError(f"--device must be auto, cpu or cuda, got {self.fit.device!r}")


@dataclass(frozen=True)
class TrainResult:
    """What `train` wrote and measured, read back from model.json: the figures `dynsurf
    train` prints (errors in the dataset's units, as recorded: metres for captures in
    metres), and whether the run was interrupted (then `checkpoint` is the file a resumed
    run continues from, or None when it left none)."""

    path: Path
    codec: str
    latent_dim: int
    decoder_bytes: int
    latent_bytes: int
    epochs: int | None
    elapsed_s: float
    best_val_error: float | None
    interrupted: bool
    checkpoint: Path | None

    @classmethod
    def of(cls, path: Path, checkpoint: Path | None) -> TrainResult:
        """The result recorded in the model directory `path` (`checkpoint`: the run's)."""
        d = describe(path)
        t = d["training"]
        sizes = d["sizes"]
        # codecs record a Ctrl-C as `stopped: interrupted` (older models: `interrupted`)
        interrupted = t.get("stopped") == "interrupted" or bool(t.get("interrupted"))
        kept = checkpoint if checkpoint is not None and checkpoint.is_file() else None
        return cls(path, str(d["codec"]), int(d["latent_dim"]),
                   int(sizes.get("decoder_bytes", 0)), int(sizes.get("latent_bytes", 0)),
                   t.get("epochs"), float(t.get("elapsed_s") or 0), t.get("best_val_error"),
                   interrupted, kept)


def train(
    dataset: Dataset | str | Path,
    out: str | Path,
    params: TrainParams,
    *,
    overwrite: bool = False,
    progress: ProgressFn | None = None,
    on_tasks: Callable[[str, int, int], None] | None = None,
    on_stale: Callable[[Path], None] | None = None,
    on_runner: Callable[[TaskRunner], None] | None = None,
) -> TrainResult | None:
    """The training stage as one call (`dynsurf train`, the library's front door): the
    settings checked (`TrainParams.check`), torch's threads set, a resume's checkpoint
    found, the tasks' runner opened, then `train_model`. `on_stale(path)` hears of an
    earlier run's checkpoint this run discards, `on_runner(runner)` of the runner once up,
    `on_tasks` its maps' progress. None on a secondary torchrun rank (rank 0 writes the
    model and reports it)."""
    params.check()
    out = Path(out)
    if params.threads is not None:
        import torch

        torch.set_num_threads(params.threads)
    ds = dataset if isinstance(dataset, Dataset) else Dataset.open(dataset)
    cfg = replace(params.fit, checkpoint=params.fit.checkpoint or default_checkpoint(out))
    if cfg.resume:
        resume_checkpoint(cfg)
    stale = stale_checkpoint(out, cfg)
    if (stale is not None and (overwrite or not out.exists()) and not secondary_rank()
            and on_stale is not None):
        on_stale(stale)
    with open_runner(workers=params.workers, scheduler=params.scheduler,
                     on_tasks=on_tasks) as runner:
        if on_runner is not None:
            on_runner(runner)
        cfg = replace(cfg, runner=runner)
        path = train_model(ds, out, codec_name=params.codec, config=cfg,
                           val_fraction=params.val_fraction, holdout=list(params.holdout),
                           overwrite=overwrite, progress=progress,
                           keep_checkpoint=params.keep_checkpoint)
    if secondary_rank():
        return None
    return TrainResult.of(path, cfg.checkpoint)
