"""The dynsurf codec (the default): a skinning decomposition with a linear latent.

A mesh sequence is explained by K affine bones with at most J sparse weights per vertex
(the structure of skinning decomposition, fitted by alternating least squares, see
`dynsurf_skin`); the per-frame bone parameters are then compressed by a PCA that is weighted so
it is optimal in vertex error, and the latent is the PCA coefficient vector (`dynsurf_linear`).
Per-vertex data is a few bytes (rest pose + J bone indices + J-1 weights), so the decoder is
~10x smaller than a PCA basis of the same latent size while the decoder stays linear: smooth,
exact interpolation, exact least-squares encoding and PCA-speed decoding.

Options (`--opt key=value`):
  bones=N        number of bones (default: from the vertex and frame counts, 16..64)
  weights=J      bones per vertex (default 4)
  fit_frames=N   frames used for the skin fit (farthest-point sampled from the training and
                 validation frames alike; default 256)
  target=F       RMS-error target as a fraction of the bounding-box diagonal used to pick the
                 latent size up to `latent_dim` (default 0.00025); 0 = use `latent_dim` exactly
  slack=S        ...or stop once within S times the skin's own floor (default 2)
  candidates=C   bones tried per vertex in the weight update (default 8)
  max_error=F    worst-case target that holds: the largest vertex error on the training and
                 validation frames is <= F times the bounding-box diagonal (default 0.01;
                 0 = off): the latent grows beyond what `target`/`slack` pick, and where that
                 costs more than storing the residuals of the few vertex-frames still above
                 it, those are stored (the corrective, `dynsurf_corrective.py`)
  min_ratio=R    the compression ratio over the training and validation frames (raw float32
                 over decoder + float32 latents) preferred (default 100; 0 = none): the
                 latent grows past it only where max_error needs it and the corrective is
                 dearer; a fit that cannot keep both keeps max_error and says so once
  corrective=C   0 (default) = the latent alone (up to `latent_dim`); 1 = the sparse
                 corrective may close the max-error gap (opt-in: the glTF skin and the web
                 player cannot carry it, so they would differ from Python at those frames)
  grow=G         bones the max-error target may add after the sweeps where the skin's worst
                 vertices (fit frames, free bones) are above 0.8 x max_error (default: as many
                 as `bones`; 0 = none); with it, the latent may take directions past the
                 given frames' span (an independent-bones prior), which frames outside it
                 (never given to the fit) need
  chunk=C        frames per task of the passes over all training and validation frames when
                 they run on a task runner or from disk (default 256; results do not depend
                 on it beyond float rounding)
`epochs` counts skin sweeps (default 8), `minutes` bounds their wall time; `deadline` (a
`time.monotonic()` value) is also read inside a sweep (a cut sweep is dropped, the best one
kept) and in the max-error scan (cut: the largest latent size checked), so that only
quantising, the bone PCA, encoding and errors follow it."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dynsurf.atomic import atomic_file, interrupt_handled
from dynsurf.cluster import SerialRunner
from dynsurf.codec.base import (
    CHUNK,
    FitConfig,
    FitInfo,
    Option,
    ProgressFn,
    parse_options,
    resume_checkpoint,
)
from dynsurf.codec.frames import FrameView
from dynsurf.codec.skin.decompose import (
    Skin,
    init_skin,
    skin_error,
    solve_bones,
    update_rest,
    update_weights,
)
from dynsurf.codec.skin.grow import bones_progress, grow_bones
from dynsurf.codec.skin.latent_skin import LatentSkin
from dynsurf.codec.skin.linear import (
    StoredSkin,
    bone_features,
    moments_of,
    pca_from_moments,
    pca_metric,
    quantise_weights,
    quantised_skin,
)
from dynsurf.codec.skin.max_error import (
    close_with_corrective,
    cut_message,
    kept_message,
    max_error_dim,
    past,
)
from dynsurf.codec.skin.passes import FitFrames, LocalFrames, MappedFrames
from dynsurf.codec.skin.reserve import FinishReserve, deadline_threads
from dynsurf.errors import FormatError, InputError
from dynsurf.progress import warn

DEFAULT_SWEEPS = 8
#: `--opt` settings (the module docstring says what each does)
_OPTIONS: tuple[Option, ...] = (
    Option("bones", int, None, "number of bones (default: from the vertex and frame counts, "
           "16..64)", low=1, high=65535, auto=True),
    Option("weights", int, 4, "bones per vertex", low=1),
    Option("fit_frames", int, 256, "frames used for the skin fit (farthest-point sampled "
           "from the training and validation frames)", low=2),
    Option("target", float, 0.00025, "RMS-error target as a fraction of the bounding-box "
           "diagonal that picks the latent size up to latent_dim; 0 = latent_dim exactly",
           low=0.0),
    Option("slack", float, 2.0, "...or stop once within this many times the skin's own floor",
           low=1.0),
    Option("candidates", int, 8, "bones tried per vertex in the weight update (clamped to "
           "weights..bones)"),
    Option("max_error", float, 0.01, "worst vertex error over the training and validation "
           "frames, as a fraction of the diagonal, that the latent size grows to meet; 0 = off",
           low=0.0, high=0.999),
    Option("min_ratio", float, 100.0, "the compression ratio preferred while meeting "
           "max_error: the latent grows past it, or the corrective closes the rest, only "
           "where max_error needs it; 0 = no preference", low=0.0),
    Option("corrective", int, 0, "1 = residuals of the few vertices and frames above "
           "max_error are stored (dynsurf_corrective.py) where that is cheaper than a larger "
           "latent (opt-in: glTF and the web player show the skin alone there); 0 = the "
           "latent alone", low=0, high=1),
    Option("grow", int, None, "bones the fit may add where the skin's worst vertices are "
           "above max_error (default: as many as it has; 0 = none)", low=0, auto=True),
    Option("chunk", int, CHUNK, "frames per task of the passes over all training and "
           "validation frames (with a task runner, or frames read from disk)", low=1),
)
#: stop sweeping when the monitored error improved by less than this fraction twice in a row
_MIN_GAIN = 0.005


def auto_bones(num_vertices: int, num_frames: int = 0) -> int:
    """Bones for an unknown capture, 16..64 (at most N/8): grows with the surface's size
    (sqrt(N)/3) and with the frame count (T/12), since a latent component costs 4T bytes of
    latents plus 24K bytes of bone basis, and longer captures usually hold more motion."""
    k = int(round(max(math.sqrt(num_vertices) / 3, num_frames / 12)))
    return int(max(min(16, num_vertices // 8), min(64, k, num_vertices // 8)))


class DynsurfCodec(LatentSkin):
    """The default codec: `LatentSkin` fitted (skin sweeps, bone insertion, the bone PCA's
    latent, the max-error target) from centred frames."""

    name: ClassVar[str] = "dynsurf"
    keeps_deadline: ClassVar[bool] = True

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(
        cls,
        train: np.ndarray | FrameView,
        val: np.ndarray | FrameView | None,
        faces: np.ndarray,
        config: FitConfig,
        progress: ProgressFn | None = None,
    ) -> DynsurfCodec:
        """Fit the skin on centred frames `train (F, N, 3)` float32 and `val (V, N, 3)`: the
        fit frames are sampled from both (`fit_info["fit_includes_validation"]`: the
        validation frames are then not out-of-sample), `val` also picks the best sweep and
        joins the max-error check; then compress every given frame's bones to the latent;
        see `Codec.fit`.

        Arrays and no `config.runner`: every pass in this process over the arrays. A
        `config.runner`, or frames given as `FrameView`s (read from disk, chunk by chunk):
        the passes over all training and validation frames run as tasks over frame chunks
        of `--opt chunk` frames (`dynsurf_mapped.py`); only the fit frames are held."""
        with deadline_threads(config.deadline):
            if config.runner is not None or isinstance(train, FrameView) or isinstance(
                    val, FrameView):
                return cls._fit(MappedFrames(train, val, config.runner or SerialRunner()),
                                config, progress)
            return cls._fit(LocalFrames(train, val), config, progress)

    @classmethod
    def fit_view(
        cls,
        train: FrameView,
        val: FrameView | None,
        faces: np.ndarray,
        config: FitConfig,
        progress: ProgressFn | None = None,
    ) -> DynsurfCodec:
        """`fit` on frames read from disk chunk by chunk: `train (F, N, 3)` and `val (V, N,
        3)` views; memory is bounded by the fit frames and the chunk (not by F or V)."""
        return cls.fit(train, val, faces, config, progress)

    @classmethod
    def _fit(cls, data: FitFrames, config: FitConfig, progress: ProgressFn | None
             ) -> DynsurfCodec:
        F, N, _ = data.shape
        opts = _parse_options(config.options, N, F)
        if config.latent_dim < 1:
            raise InputError(f"latent dim must be >= 1, got {config.latent_dim}")
        sweeps = DEFAULT_SWEEPS if config.epochs is None else int(config.epochs)
        deadline = None if config.minutes is None else float(config.minutes) * 60.0
        until = config.deadline  # read inside the sweeps and the max-error scan too

        T = F + data.val_frames
        reserve = FinishReserve(until, train_frames=F, val_frames=data.val_frames,
                                all_frames=T, fit_frames=min(T, opts["fit_frames"]))
        t_read = time.monotonic()
        # the fit frames come from the training and validation frames alike: the model
        # stores every one's latent and the max-error target covers them all
        fit_idx = data.select(opts["fit_frames"], config.seed, opts["chunk"])
        reserve.read_per_frame = (time.monotonic() - t_read) / T  # the scan read every frame
        frames = data.take(fit_idx)
        fingerprint = {
            "frames": F, "val_frames": data.val_frames, "vertices": N,
            "seed": int(config.seed), "fit_frames": len(fit_idx),
            "bones": opts["bones"], "weights": opts["weights"], "candidates": opts["candidates"],
        }
        t0 = time.monotonic()
        state = _load_checkpoint(config, fingerprint) if config.resume else None
        if state is not None:
            skin, best, best_err, done, elapsed0, history = state
        else:
            with reserve.timed("init"):
                skin = init_skin(frames, opts["bones"], opts["weights"], config.seed)
            best, best_err, done, elapsed0, history = skin, math.inf, 0, 0.0, []
        stopped = "epochs"
        grown: FitInfo = {}
        try:
            stalls = 0
            while done < sweeps:
                if not reserve.may_start("solve") or (
                        deadline is not None and elapsed0 + time.monotonic() - t0 >= deadline):
                    stopped = "minutes"
                    break
                # a step starts only when it and the finishing work after it end by the
                # deadline (`FinishReserve`, from this run's measured durations): a sweep it
                # cuts is dropped (`best` is the last finished one, or the initial skin)
                with reserve.timed("solve"):
                    X = solve_bones(skin, frames)
                if until is not None and not reserve.rehearsed:
                    _rehearse_finish(reserve, skin, frames, X, config.latent_dim)
                if not reserve.may_start("weights"):
                    stopped = "minutes"
                    break
                with reserve.timed("weights"):
                    skin = update_weights(skin, frames, X, opts["candidates"])
                if not reserve.may_start("solve", "rest"):
                    stopped = "minutes"
                    break
                with reserve.timed("solve"):
                    X = solve_bones(skin, frames)
                with reserve.timed("rest"):
                    skin = Skin(update_rest(skin, frames, X), skin.index, skin.weight,
                                skin.num_bones)
                if not reserve.may_start("solve", "val"):
                    stopped = "minutes"
                    break
                with reserve.timed("solve"):
                    X = solve_bones(skin, frames)
                done += 1
                train_err = float(skin_error(skin, frames, X).mean())
                with reserve.timed("val"):
                    val_err = data.val_skin_error(skin, opts["chunk"])
                monitored = train_err if val_err is None else val_err
                # errors of the skin with per-frame free bones (the floor the latent then
                # approaches); the codec's own errors come with the final record
                rec = {
                    "epoch": done, "epochs": sweeps,
                    "elapsed_s": elapsed0 + time.monotonic() - t0,
                    "train_error": train_err, "val_error": None, "skin_val_error": val_err,
                    "stage": "skin",
                }
                history.append(rec)
                gain = (best_err - monitored) / best_err if math.isfinite(best_err) else 1.0
                if monitored < best_err:
                    best, best_err = skin, monitored
                stalls = stalls + 1 if gain < _MIN_GAIN else 0
                if config.checkpoint is not None:
                    _save_checkpoint(config.checkpoint, fingerprint, best, best_err, done,
                                     rec["elapsed_s"], history)
                if progress is not None:
                    progress(rec)
                if stalls >= 2:
                    stopped = "early_stopping"
                    break
            # with the max-error target on (as in `_finalise`); grow=0: the check alone
            if opts["max_error"] > 0 and opts["target"] > 0:
                best, grown = grow_bones(best, frames, data, opts, reserve,
                                          bones_progress(progress, done, sweeps, t0, elapsed0))
        except KeyboardInterrupt:
            stopped = "interrupted"
            interrupt_handled()  # it ends here: the best model is still written
        codec = cls._finalise(best, frames, data, opts, config.latent_dim, reserve)
        codec.fit_info.update(grown)
        train_error, val_error = data.round_trip_errors(codec, opts["chunk"])
        final = {
            "epoch": done, "epochs": sweeps, "elapsed_s": elapsed0 + time.monotonic() - t0,
            "train_error": train_error, "val_error": val_error, "stage": "final",
        }
        codec.fit_info = {
            "sweeps": done, "stopped": stopped, "fit_frames": int(len(fit_idx)),
            "fit_includes_validation": bool((fit_idx >= F).any()),
            "target": opts["target"], "slack": opts["slack"],
            "max_error": opts["max_error"], "min_ratio": opts["min_ratio"],
            **codec.fit_info,
            "elapsed_s": final["elapsed_s"], "history": [*history, final],
        }
        if progress is not None:
            progress(final)
        if codec.fit_info.get("max_error_cut"):
            warn(cut_message(codec.fit_info, codec.latent_dim))
        elif codec.fit_info.get("kept") not in (None, "both"):
            warn(kept_message(codec.fit_info))
        return codec

    @classmethod
    def _finalise(cls, skin: Skin, frames: np.ndarray, data: FitFrames, opts: dict[str, Any],
                  latent_dim: int, reserve: FinishReserve | None = None) -> DynsurfCodec:
        """Quantise the skin, solve every training and validation frame's bones, compress
        them to the latent;
        the latent size from the RMS target, then grown toward the max-error target (checked
        on the training and validation frames) within the `min_ratio` byte budget, that
        growth cut where the fit's deadline less the errors' and encoding's estimate is
        (`reserve.post_deadline()`; None: no deadline)."""
        # the rest pose refitted to the quantised weights (a bone solve and a rest update over
        # the fit frames), unless the deadline leaves no time for it and what follows
        refit = reserve is None or reserve.may_start()
        stored = (quantised_skin(skin, frames) if refit
                  else StoredSkin.from_skin(skin, quantise_weights(skin.weight)))
        skin_q = stored.to_skin(skin.num_bones)
        F, N, _ = data.shape
        T = F + data.val_frames  # the bone PCA is of every training and validation frame
        # with the max-error target, latent directions past the frames' T - 1 (the
        # independent-bones prior): frames outside their span (never given to the fit) need
        # them
        prior = bool(opts["max_error"] > 0 and opts["target"] > 0)
        K12 = 4 * skin.num_bones * 3
        max_dim = max(1, min(int(latent_dim), K12 if prior else T - 1, K12))
        x0, basis, sv, floor = data.bone_pca(skin_q, max_dim, opts["chunk"], prior)
        d = len(basis)
        if opts["target"] > 0:
            tail = np.concatenate([np.cumsum((sv**2)[::-1])[::-1], [0.0]])  # tail[j] = sum_{>=j}
            rms = np.sqrt((floor + tail) / (T * N))  # rms[j]: error with j components
            lo, hi = data.bounds()
            # the target, unless the skin cannot get there: then near its own floor
            goal = max(opts["target"] * float(np.linalg.norm(hi - lo)),
                       opts["slack"] * float(np.sqrt(floor / (T * N))))
            ok = np.nonzero(rms[1:] <= goal)[0]
            d = int(ok[0]) + 1 if len(ok) else d
        full = cls(stored, skin.num_bones, x0.astype(np.float32), basis.astype(np.float16))
        deadline = None if reserve is None else reserve.post_deadline()
        info: FitInfo = {"latent_dim_rms": d}
        corr = False
        if opts["max_error"] > 0 and opts["target"] > 0:
            d, corr, info = max_error_dim(full, data, d, opts, deadline)
        codec = full if d == full.latent_dim else cls(
            stored, skin.num_bones, x0.astype(np.float32), basis[:d].astype(np.float16))
        if corr and past(deadline):  # the residual pass would run past it: the latent alone
            corr = False
            info["max_error_cut"] = True
        if corr:
            codec = close_with_corrective(codec, data, info, opts)
        if "max_error_met" in info:
            T = F + data.val_frames
            total = codec.nbytes() + 4 * T * codec.latent_dim
            info["ratio_fit"] = T * N * 12 / total
            info["ratio_floor_met"] = bool(opts["min_ratio"] <= 0
                                           or info["ratio_fit"] >= opts["min_ratio"])
            met, floor = info["max_error_met"], info["ratio_floor_met"]
            info["kept"] = ("both" if met and floor else "max_error" if met
                            else "min_ratio" if floor else "neither")
            c = codec.corrective
            info["corrective_frames"] = 0 if c is None else c.frames
            info["corrective_entries"] = 0 if c is None else c.entries
            info["corrective_bytes"] = 0 if c is None else c.nbytes()
        if not refit:
            info["refit_cut"] = True
        codec.fit_info = info
        return codec


def _rehearse_finish(reserve: FinishReserve, skin: Skin, frames: np.ndarray, X: np.ndarray,
                     latent_dim: int) -> None:
    """Time the finishing work's fixed costs and per-frame rates once, on the fit frames
    `frames (n, N, 3)` with their bones `X (n, 4K, 3)` (`FinishReserve`): the bone PCA, and
    a provisional codec of the largest latent size the fit may keep (its encoder's set-up,
    encoding and decoding a few frames). The decoder's compiled kernels are loaded here on
    their first use (the real passes need them anyway), outside the timings."""
    n = len(frames)
    t = time.monotonic()
    M = skin.matrix()
    L = pca_metric(M)
    max_dim = max(1, min(int(latent_dim), n - 1, 4 * skin.num_bones * 3))
    x0, basis, _ = pca_from_moments(L, moments_of(bone_features(L, X)), max_dim)
    reserve.pca_s = time.monotonic() - t
    stored = StoredSkin.from_skin(skin, quantise_weights(skin.weight))
    codec = DynsurfCodec(stored, skin.num_bones, x0.astype(np.float32),
                         basis.astype(np.float16))
    t = time.monotonic()
    codec._projection()
    reserve.projection_s = time.monotonic() - t
    few = frames[: min(n, 16)]
    codec.decode(np.zeros((1, codec.latent_dim), np.float32))  # the kernels' first call
    t = time.monotonic()
    z = codec.encode(few)
    reserve.encode_per_frame = (time.monotonic() - t) / len(few)
    t = time.monotonic()
    codec.decode(z)
    reserve.decode_per_frame = (time.monotonic() - t) / len(few)
    reserve.rehearsed = True


def _parse_options(options: dict[str, Any], num_vertices: int, num_frames: int) -> dict[str, Any]:
    """`_OPTIONS` parsed (`base.parse_options`), bones resolved, the limits that depend on
    the data checked."""
    out: dict[str, Any] = parse_options("dynsurf", _OPTIONS, options)
    if out["bones"] is None:
        out["bones"] = auto_bones(num_vertices, num_frames)
    most = min(65535, num_vertices)
    if not 1 <= out["bones"] <= most:
        raise InputError(f"dynsurf: option bones must be between 1 and {most} (at most one "
                         f"per vertex), got {out['bones']}")
    if out["weights"] > out["bones"]:
        raise InputError(f"dynsurf: option weights must be between 1 and bones "
                         f"({out['bones']}), got {out['weights']}")
    out["candidates"] = max(out["weights"], min(out["candidates"], out["bones"]))
    if out["grow"] is None:
        out["grow"] = out["bones"]
    return out


def _save_checkpoint(path: Path, fingerprint: dict[str, Any], skin: Skin, best_err: float,
                     done: int, elapsed: float, history: list[dict[str, Any]]) -> None:
    import json

    with atomic_file(Path(path), "wb") as fh:
        np.savez(
            fh, rest=skin.rest, index=skin.index, weight=skin.weight,
            meta=np.array(json.dumps({
                "fingerprint": fingerprint, "best_error": best_err, "sweeps": done,
                "elapsed_s": elapsed, "history": history, "bones": skin.num_bones,
            })),
        )


def _load_checkpoint(config: FitConfig, fingerprint: dict[str, Any]):
    """Resume state from `config.checkpoint` (an untrusted file: arrays and JSON only, no
    pickles); one clear error when there is none or it is truncated or corrupt."""
    import json

    path = resume_checkpoint(config)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            skin = Skin(z["rest"], z["index"].astype(np.int64), z["weight"], int(meta["bones"]))
        if not isinstance(meta, dict):
            raise ValueError("meta is not a JSON object")
        state = (skin, skin, float(meta["best_error"]), int(meta["sweeps"]),
                 float(meta["elapsed_s"]), list(meta["history"]))
    except Exception as e:  # zipfile, numpy and json raise many kinds on a corrupt file
        raise FormatError(f"{path}: unreadable dynsurf checkpoint, truncated or corrupt "
                          f"({type(e).__name__}: {e})") from e
    if meta.get("fingerprint") != fingerprint:
        raise InputError(
            f"checkpoint was made for a different run ({meta.get('fingerprint')}, now "
            f"{fingerprint})",
            path=path,
        )
    return state
