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
  fit_frames=N   frames used for the skin fit (farthest-point sampled; default 256)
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
                 training frames' span (an independent-bones prior), which frames outside it
                 (validation) need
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
import warnings
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dynsurf.atomic import atomic_file, interrupt_handled
from dynsurf.cluster import SerialRunner, TaskRunner
from dynsurf.codec.arrays import load_arrays, load_codec_json, save_arrays, save_codec_json
from dynsurf.codec.base import (
    CHUNK,
    Codec,
    FitConfig,
    FitInfo,
    Option,
    ProgressFn,
    mix_inputs,
    parse_options,
    reconstruction_error,
    resume_checkpoint,
    training_frames,
)
from dynsurf.codec.bone_blend import Pivots, bone_pivots, mix_bones
from dynsurf.codec.corrective import Corrective, build_corrective, corrective_bytes
from dynsurf.codec.frames import FrameView
from dynsurf.codec.mapped import reconstruction_errors_mapped
from dynsurf.codec.skin.decompose import (
    BoneSolver,
    Skin,
    bone_seeds,
    farthest_frames,
    feature_columns,
    init_skin,
    insert_bones,
    select_frames,
    skin_error,
    solve_bones,
    update_rest,
    update_weights,
    vertex_max_errors,
)
from dynsurf.codec.skin.kernel import SkinDecoder
from dynsurf.codec.skin.linear import (
    StoredSkin,
    bone_features,
    dense_basis,
    moments_of,
    pca_from_moments,
    pca_metric,
    pca_past_the_frames,
    quantise_weights,
    quantised_skin,
    weighted_pca,
)
from dynsurf.codec.skin.mapped import (
    bone_moments_mapped,
    residual_entries,
    residual_entries_mapped,
    scan_mapped,
    skin_errors_mapped,
    worst_errors_block,
    worst_errors_mapped,
)
from dynsurf.codec.skin.reserve import FinishReserve, deadline_threads
from dynsurf.codec.structure import SkinStructure
from dynsurf.errors import FormatError, InputError
from dynsurf.progress import warn

DEFAULT_SWEEPS = 8
#: `--opt` settings (the module docstring says what each does)
_OPTIONS: tuple[Option, ...] = (
    Option("bones", int, None, "number of bones (default: from the vertex and frame counts, "
           "16..64)", low=1, high=65535, auto=True),
    Option("weights", int, 4, "bones per vertex", low=1),
    Option("fit_frames", int, 256, "frames used for the skin fit (farthest-point sampled)",
           low=2),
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
#: fit settings recorded in config() (model.json)
_RECORDED = ("fit_frames", "target", "slack", "sweeps", "max_error", "min_ratio", "kept",
             "ratio_fit")
#: stop sweeping when the monitored error improved by less than this fraction twice in a row
_MIN_GAIN = 0.005


def auto_bones(num_vertices: int, num_frames: int = 0) -> int:
    """Bones for an unknown capture, 16..64 (at most N/8): grows with the surface's size
    (sqrt(N)/3) and with the frame count (T/12), since a latent component costs 4T bytes of
    latents plus 24K bytes of bone basis, and longer captures usually hold more motion."""
    k = int(round(max(math.sqrt(num_vertices) / 3, num_frames / 12)))
    return int(max(min(16, num_vertices // 8), min(64, k, num_vertices // 8)))


class DynsurfCodec(Codec):
    name: ClassVar[str] = "dynsurf"
    keeps_deadline: ClassVar[bool] = True

    def __init__(self, stored: StoredSkin, num_bones: int, x0: np.ndarray, basis: np.ndarray,
                 corrective: Corrective | None = None):
        self._stored = stored
        self._corrective = corrective
        self._num_bones = int(num_bones)
        self._x0 = np.asarray(x0, np.float32)  # (4K, 3)
        self._basis_stored = np.asarray(basis, np.float16)  # (d, 4K, 3)
        skin = stored.to_skin(self._num_bones)
        K = self._num_bones
        # decode runs through the sparse skin (compiled kernels, see skin_kernel.py); bones
        # as (K, 3, 4) rows [L | t], from the stored X[4k + a, c] = A_k[c, a]
        self._decoder = SkinDecoder(
            skin.rest.astype(np.float32), skin.index, skin.weight.astype(np.float32),
            self._x0.reshape(K, 4, 3).transpose(0, 2, 1),
            self._basis_stored.astype(np.float32).reshape(-1, K, 4, 3).transpose(0, 1, 3, 2),
        )
        if corrective is not None:
            corrective.check(self.num_vertices, self.latent_dim)
        self._encoder: tuple[np.ndarray, np.ndarray] | None = None  # (mean, proj), lazily
        self._pivots: Pivots | None = None  # the blend tree (decode_mix), lazily
        self.fit_info: FitInfo = {}

    # ------------------------------------------------------------------ interface
    @property
    def latent_dim(self) -> int:
        return int(self._basis_stored.shape[0])

    @property
    def num_vertices(self) -> int:
        return int(self._stored.rest_q.shape[0])

    @property
    def num_bones(self) -> int:
        return self._num_bones

    @property
    def corrective(self) -> Corrective | None:
        """The stored residuals of the vertex-frames the skin left above the max-error
        target (`dynsurf_corrective.py`), or None (a pure skin)."""
        return self._corrective

    def _dense_expansion(self) -> tuple[np.ndarray, np.ndarray]:
        """`(mean (3N,), dense (d, 3N))` float32: the skin expanded into a linear basis (for
        the least-squares encoder and the fit's max-error scan; decode never needs it)."""
        skin = self._stored.to_skin(self._num_bones)
        return dense_basis(skin, self._x0.astype(np.float64), self._basis_stored.astype(np.float64))

    def _projection(self) -> tuple[np.ndarray, np.ndarray]:
        """`(mean (3N,), proj (3N, d))` float32 of the least-squares encoder, built on first
        use from the dense expansion of the skin (decode never needs it)."""
        if self._encoder is None:
            mean, dense = self._dense_expansion()
            gram = dense.astype(np.float64) @ dense.T.astype(np.float64)
            proj = np.ascontiguousarray((np.linalg.pinv(gram) @ dense).T, dtype=np.float32)
            self._encoder = (mean, proj)
        return self._encoder

    def encode(self, frames: np.ndarray) -> np.ndarray:
        """Centred frames `(T, N, 3)` (or `(N, 3)`) -> latents `(T, d)` (or `(d,)`) float32,
        least squares through the dense expansion of the skin."""
        f = np.asarray(frames, np.float32)
        single = f.ndim == 2
        x = f.reshape(1 if single else len(f), -1)
        if x.shape[1] != 3 * self.num_vertices:
            raise InputError(
                f"frames have {x.shape[1] // 3} vertices, codec has {self.num_vertices}"
            )
        mean, proj = self._projection()
        z = (x - mean) @ proj
        return z[0] if single else z

    def decode(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` / `(d,)` -> frames `(T, N, 3)` / `(N, 3)` float32: bones
        `x0 + z B`, then linear blend skinning (compiled kernels, no dense basis), plus the
        corrective's residuals near a corrected frame's latent."""
        z = np.asarray(latents, np.float32)
        if z.ndim not in (1, 2) or z.shape[-1] != self.latent_dim:
            raise InputError(f"latents must be (T, {self.latent_dim}) or ({self.latent_dim},), "
                             f"got {z.shape}")
        out = self._decoder.decode(z)
        if self._corrective is not None:
            self._corrective.add_to(z.reshape(-1, self.latent_dim),
                                    out.reshape(-1, *out.shape[-2:]))
        return out

    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in self._arrays().values()))
    # ------------------------------------------------------------------ bone space
    def bones(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` (or `(d,)`) -> affine bones `(T, K, 3, 4)` (or `(K, 3, 4)`) float32,
        `A_k = [L_k | t_k]` mapping rest positions to posed ones: `bones(z) = x0 + z B`."""
        z = np.asarray(latents, np.float32)
        if z.ndim not in (1, 2) or z.shape[-1] != self.latent_dim:
            raise InputError(f"latents must be (T, {self.latent_dim}) or ({self.latent_dim},), "
                             f"got {z.shape}")
        return self._decoder.bones(z)

    def skin(self, bones: np.ndarray) -> np.ndarray:
        """Affine bones `(T, K, 3, 4)` (or `(K, 3, 4)`) -> centred frames `(T, N, 3)` (or
        `(N, 3)`) float32 by linear blend skinning with the stored rest pose and weights
        (the compiled kernel of `decode`); `skin(bones(z)) == decode(z)`."""
        A = np.asarray(bones, np.float32)
        if A.shape[-3:] != (self._num_bones, 3, 4) or A.ndim not in (3, 4):
            raise InputError(f"bones must be (T, {self._num_bones}, 3, 4), got {A.shape}")
        return self._decoder.skin(A)

    @property
    def pivots(self) -> Pivots:
        """The bones' blend hierarchy (parent per bone, joint pivots), computed from the
        stored skin on first use (`codec/bone_blend.py`): fits and decode-only users that
        never blend do not pay for it."""
        if self._pivots is None:
            skin = self._stored.to_skin(self._num_bones)
            self._pivots = bone_pivots(skin.rest, skin.index, skin.weight, self._num_bones)
        return self._pivots

    def decode_mix(self, latents: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Bone-space blend (`codec/bone_blend.py`): latents `(T, M, d)` (or `(M, d)`),
        weights `(T, M)` (or `(M,)`) -> frames `(T, N, 3)` (or `(N, 3)`) float32. Rotations
        are mixed on SO(3), stretch linearly, translation around each bone's pivot; a
        weight of one on a single entry reproduces `decode` of it (to float32 rounding)."""
        z, w, single = mix_inputs(latents, weights)
        T, M, d = z.shape
        if d != self.latent_dim:
            raise InputError(f"latents have {d} components, codec has {self.latent_dim}")
        if T and np.all(np.count_nonzero(w, axis=1) == 1) and np.all(w.max(axis=1) == 1.0):
            # every row is one captured frame, weight exactly one: plain decode, no blend
            out = self.decode(z[np.arange(T), np.argmax(w, axis=1)])
            return out[0] if single else out
        A = self.bones(z.reshape(T * M, d)).reshape(T, M, self._num_bones, 3, 4)
        out = self.skin(mix_bones(A, w, self.pivots).astype(np.float32))
        if self._corrective is not None:  # each entry's residuals times its blend weight
            for m in range(M):
                self._corrective.add_to(z[:, m], out, w[:, m])
        return out[0] if single else out


    def decoder_structure(self) -> SkinStructure:
        """The skin as stored: rest pose, bone indices and weights, bones(z) = x0 + z B.
        A sparse corrective (`--opt corrective=1`) is not part of it: a glTF skin and the web
        player's shader cannot carry it, so exporters are told once that the corrected
        vertex-frames show the skin alone."""
        if self._corrective is not None:
            warnings.warn(
                f"this model's sparse max-error corrective ({self._corrective.frames} frames, "
                f"{self._corrective.entries} vertex-frames) is not carried by the glTF skin or "
                "the web player: those vertex-frames show the skin alone there (fit with "
                "--opt corrective=0, the default, for outputs that agree everywhere)",
                stacklevel=2)
        skin = self._stored.to_skin(self._num_bones)
        K = self._num_bones
        x0 = self._x0.reshape(K, 4, 3).transpose(0, 2, 1)
        basis = self._basis_stored.astype(np.float32).reshape(-1, K, 4, 3).transpose(0, 1, 3, 2)
        return SkinStructure(
            rest=skin.rest.astype(np.float32),
            index=skin.index.astype(np.int64),
            weight=skin.weight.astype(np.float32),
            x0=np.ascontiguousarray(x0, np.float32),
            basis=np.ascontiguousarray(basis, np.float32),
            pivots=self.pivots,
            corrective=self._corrective,
        )

    def config(self) -> dict[str, Any]:
        return {
            "latent_dim": self.latent_dim,
            "bones": self._num_bones,
            "weights": int(self._stored.index.shape[1]),
            "corrective_frames": 0 if self._corrective is None else self._corrective.frames,
            **{k: v for k, v in self.fit_info.items() if k in _RECORDED},
        }

    def _arrays(self) -> dict[str, np.ndarray]:
        corr = {} if self._corrective is None else self._corrective.arrays()
        return {**self._stored.arrays(), "bones_mean": self._x0,
                "bones_basis": self._basis_stored, **corr}

    def save(self, directory: Path) -> None:
        directory = Path(directory)
        save_arrays(directory / "decoder.npz", self._arrays())
        save_codec_json(directory, self.name, self.config())

    @classmethod
    def load(cls, directory: Path) -> DynsurfCodec:
        directory = Path(directory)
        cfg = load_codec_json(directory, cls.name)
        a = load_arrays(directory / "decoder.npz")
        try:
            stored = StoredSkin(
                a["rest_q"], a["rest_lo"], a["rest_step"], a["bone_index"], a["bone_weight_q"]
            )
            # decoders written before the corrective have none (a pure skin)
            corr = Corrective.from_arrays(a) if "corr_keys" in a else None
            codec = cls(stored, int(cfg["bones"]), a["bones_mean"], a["bones_basis"], corr)
        except (KeyError, ValueError, IndexError) as e:
            raise FormatError(f"{directory / 'decoder.npz'}: not a dynsurf decoder ({e})") from e
        return codec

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
        """Fit the skin on centred frames `train (F, N, 3)` float32 (`val (V, N, 3)` picks the
        best sweep and joins the max-error check), then compress the bones to the latent; see
        `Codec.fit`.

        Arrays and no `config.runner`: every pass in this process over the arrays. A
        `config.runner`, or frames given as `FrameView`s (read from disk, chunk by chunk):
        the passes over all training and validation frames run as tasks over frame chunks
        of `--opt chunk` frames (`dynsurf_mapped.py`); only the fit frames are held."""
        with deadline_threads(config.deadline):
            if config.runner is not None or isinstance(train, FrameView) or isinstance(
                    val, FrameView):
                return cls._fit(_Mapped(train, val, config.runner or SerialRunner()),
                                config, progress)
            return cls._fit(_Local(train, val), config, progress)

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
    def _fit(cls, data: _Frames, config: FitConfig, progress: ProgressFn | None
             ) -> DynsurfCodec:
        F, N, _ = data.shape
        opts = _parse_options(config.options, N, F)
        if config.latent_dim < 1:
            raise InputError(f"latent dim must be >= 1, got {config.latent_dim}")
        sweeps = DEFAULT_SWEEPS if config.epochs is None else int(config.epochs)
        deadline = None if config.minutes is None else float(config.minutes) * 60.0
        until = config.deadline  # read inside the sweeps and the max-error scan too

        reserve = FinishReserve(until, train_frames=F, val_frames=data.val_frames,
                                all_frames=F + data.val_frames,
                                fit_frames=min(F, opts["fit_frames"]))
        t_read = time.monotonic()
        fit_idx = data.select(opts["fit_frames"], config.seed, opts["chunk"])
        reserve.read_per_frame = (time.monotonic() - t_read) / F  # the scan read every frame
        frames = data.take(fit_idx)
        fingerprint = {
            "frames": F, "vertices": N, "seed": int(config.seed), "fit_frames": len(fit_idx),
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
                best, grown = _grow_bones(best, frames, data, opts, reserve,
                                          _bones_progress(progress, done, sweeps, t0, elapsed0))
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
            "target": opts["target"], "slack": opts["slack"],
            "max_error": opts["max_error"], "min_ratio": opts["min_ratio"],
            **codec.fit_info,
            "elapsed_s": final["elapsed_s"], "history": [*history, final],
        }
        if progress is not None:
            progress(final)
        if codec.fit_info.get("max_error_cut"):
            warn(_cut_message(codec.fit_info, codec.latent_dim))
        elif codec.fit_info.get("kept") not in (None, "both"):
            warn(_kept_message(codec.fit_info))
        return codec

    @classmethod
    def _finalise(cls, skin: Skin, frames: np.ndarray, data: _Frames, opts: dict[str, Any],
                  latent_dim: int, reserve: FinishReserve | None = None) -> DynsurfCodec:
        """Quantise the skin, solve every training frame's bones, compress them to the latent;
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
        # with the max-error target, latent directions past the training frames' F - 1 (the
        # independent-bones prior): frames outside their span (validation) need them
        prior = bool(opts["max_error"] > 0 and opts["target"] > 0)
        K12 = 4 * skin.num_bones * 3
        max_dim = max(1, min(int(latent_dim), K12 if prior else F - 1, K12))
        x0, basis, sv, floor = data.bone_pca(skin_q, max_dim, opts["chunk"], prior)
        d = len(basis)
        if opts["target"] > 0:
            tail = np.concatenate([np.cumsum((sv**2)[::-1])[::-1], [0.0]])  # tail[j] = sum_{>=j}
            rms = np.sqrt((floor + tail) / (F * N))  # rms[j]: error with j components
            lo, hi = data.bounds()
            # the target, unless the skin cannot get there: then near its own floor
            goal = max(opts["target"] * float(np.linalg.norm(hi - lo)),
                       opts["slack"] * float(np.sqrt(floor / (F * N))))
            ok = np.nonzero(rms[1:] <= goal)[0]
            d = int(ok[0]) + 1 if len(ok) else d
        full = cls(stored, skin.num_bones, x0.astype(np.float32), basis.astype(np.float16))
        deadline = None if reserve is None else reserve.post_deadline()
        info: FitInfo = {"latent_dim_rms": d}
        corr = False
        if opts["max_error"] > 0 and opts["target"] > 0:
            d, corr, info = _max_error_dim(full, data, d, opts, deadline)
        codec = full if d == full.latent_dim else cls(
            stored, skin.num_bones, x0.astype(np.float32), basis[:d].astype(np.float16))
        if corr and _past(deadline):  # the residual pass would run past it: the latent alone
            corr = False
            info["max_error_cut"] = True
        if corr:
            codec = _close_with_corrective(codec, data, info, opts)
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


class _Frames(ABC):
    """Where the fit's passes over all training and validation frames run: in this process
    over arrays (`_Local`, the fit as it always was), or as tasks over frame chunks on a
    runner (`_Mapped`)."""

    shape: tuple[int, int, int]  # of the training frames
    val_frames: int

    @abstractmethod
    def take(self, idx: np.ndarray) -> np.ndarray:
        """The training frames `idx (k,)` as an array `(k, N, 3)` float32."""

    @abstractmethod
    def select(self, count: int, seed: int, chunk: int) -> np.ndarray:
        """The fit frames' indices `(count,)` (`select_frames`), the frames checked finite."""

    @abstractmethod
    def val_skin_error(self, skin: Skin, chunk: int) -> float | None:
        """Mean skin error with free per-frame bones over the validation frames."""

    @abstractmethod
    def bone_pca(self, skin: Skin, max_dim: int, chunk: int, prior: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Every training frame's bones for `skin` compressed by `weighted_pca` (`prior`:
        `pca_past_the_frames`, directions past the frames' span too): `(x0 (4K,
        3), basis (d, 4K, 3), singular values (d,), skin floor)`, the floor the sum over
        the frames of their squared vertex error with their own bones."""

    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """`(lo (3,), hi (3,))` float32 of every vertex of every training frame."""

    @abstractmethod
    def worst_errors(self, codec: DynsurfCodec, dims: np.ndarray, chunk: int,
                     tau: float) -> np.ndarray:
        """`worst_errors_block` over the training and validation frames, `(3, len(dims))`:
        the largest error, the vertex-frames above `tau` and the frames with any."""

    @abstractmethod
    def residuals(self, codec: DynsurfCodec, tau: float, chunk: int
                  ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], float]:
        """`residual_entries` of the training then validation frames: their latents `(T,
        d)`, the residuals above `tau` per frame, the largest error left at or below tau."""

    @abstractmethod
    def round_trip_errors(self, codec: DynsurfCodec, chunk: int
                          ) -> tuple[float, float | None]:
        """(train, validation) `reconstruction_error` of the codec."""


class _Local(_Frames):
    def __init__(self, train: np.ndarray, val: np.ndarray | None):
        self.train = training_frames(train, min_frames=2)
        if not np.isfinite(self.train).all():
            bad = int(np.argwhere(~np.isfinite(self.train).all(axis=(1, 2)))[0, 0])
            raise InputError("training frames contain NaN or infinite values", frame=bad)
        self.shape = self.train.shape
        v = _checked_val(val, self.shape)
        self.val = None if v is None else np.asarray(v, np.float32)
        self.val_frames = 0 if self.val is None else len(self.val)
        self._worst_basis: tuple[DynsurfCodec, np.ndarray, np.ndarray] | None = None

    def take(self, idx: np.ndarray) -> np.ndarray:
        return self.train[idx]

    def select(self, count: int, seed: int, chunk: int) -> np.ndarray:
        return select_frames(self.train, count, seed)

    def val_skin_error(self, skin: Skin, chunk: int) -> float | None:
        if self.val is None:
            return None
        return float(skin_error(skin, self.val, solve_bones(skin, self.val)).mean())

    def bone_pca(self, skin: Skin, max_dim: int, chunk: int, prior: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        train = self.train
        X = solve_bones(skin, train)
        M = skin.matrix()
        if prior:
            L = pca_metric(M)
            x0, basis, sv = pca_past_the_frames(L, moments_of(bone_features(L, X)), max_dim)
        else:
            x0, basis, sv = weighted_pca(M, X, max_dim)
        floor = sum(float(np.sum((M @ X[t] - train[t]) ** 2)) for t in range(len(train)))
        return x0, basis, sv, floor

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        pts = self.train.reshape(-1, 3)
        return pts.min(0), pts.max(0)

    def _all(self) -> np.ndarray:
        return self.train if self.val is None else np.concatenate([self.train, self.val])

    def worst_errors(self, codec: DynsurfCodec, dims: np.ndarray, chunk: int,
                     tau: float) -> np.ndarray:
        if self._worst_basis is None or self._worst_basis[0] is not codec:
            self._worst_basis = (codec, *_worst_basis(codec))  # one QR for every step
        _, mean, q = self._worst_basis
        return worst_errors_block(mean, q, self._all(), dims, tau)

    def residuals(self, codec: DynsurfCodec, tau: float, chunk: int
                  ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], float]:
        return residual_entries(codec, self._all(), tau)

    def round_trip_errors(self, codec: DynsurfCodec, chunk: int
                          ) -> tuple[float, float | None]:
        return (reconstruction_error(codec, self.train),
                None if self.val is None else reconstruction_error(codec, self.val))


class _Mapped(_Frames):
    def __init__(self, train: np.ndarray | FrameView, val: np.ndarray | FrameView | None,
                 runner: TaskRunner):
        self.runner = runner
        self.train = FrameView.of(train)
        if len(self.train) < 2:
            raise InputError(f"training frames must be (F >= 2, N, 3), got {self.train.shape}")
        self.shape = self.train.shape
        v = _checked_val(val, self.shape)
        self.val = None if v is None else FrameView.of(v)
        self.val_frames = 0 if self.val is None else len(self.val)
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None
        self._worst_basis: tuple[DynsurfCodec, np.ndarray, np.ndarray] | None = None

    def take(self, idx: np.ndarray) -> np.ndarray:
        return self.train[idx]

    def select(self, count: int, seed: int, chunk: int) -> np.ndarray:
        F, N, _ = self.shape
        cols = feature_columns(N, seed) if count < F else None
        scan = scan_mapped(self.runner, self.train, cols, chunk)  # checks finite, too
        self._bounds = (scan.lo, scan.hi)
        if scan.features is None:
            return np.arange(F)
        return farthest_frames(scan.features, count)

    def val_skin_error(self, skin: Skin, chunk: int) -> float | None:
        if self.val is None:
            return None
        return float(skin_errors_mapped(self.runner, BoneSolver.of(skin), self.val,
                                        chunk).mean())

    def bone_pca(self, skin: Skin, max_dim: int, chunk: int, prior: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        solver = BoneSolver.of(skin)
        L = pca_metric(solver.M)
        moments, floors = bone_moments_mapped(self.runner, solver, L, self.train, chunk)
        x0, basis, sv = (pca_past_the_frames(L, moments, max_dim) if prior
                         else pca_from_moments(L, moments, max_dim))
        return x0, basis, sv, sum(floors.tolist())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self._bounds is None:
            scan = scan_mapped(self.runner, self.train, None, CHUNK)
            self._bounds = (scan.lo, scan.hi)
        return self._bounds

    def worst_errors(self, codec: DynsurfCodec, dims: np.ndarray, chunk: int,
                     tau: float) -> np.ndarray:
        if self._worst_basis is None or self._worst_basis[0] is not codec:
            self._worst_basis = (codec, *_worst_basis(codec))
        _, mean, q = self._worst_basis
        views = [self.train] if self.val is None else [self.train, self.val]
        return worst_errors_mapped(self.runner, mean, q, views, dims, chunk, tau)

    def residuals(self, codec: DynsurfCodec, tau: float, chunk: int
                  ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]], float]:
        codec._projection()  # built once here, not on every worker
        views = [self.train] if self.val is None else [self.train, self.val]
        return residual_entries_mapped(self.runner, codec, views, chunk, tau)

    def round_trip_errors(self, codec: DynsurfCodec, chunk: int
                          ) -> tuple[float, float | None]:
        codec._projection()  # built once here, not on every worker
        errs = [reconstruction_errors_mapped(self.runner, codec, v, chunk)
                for v in ([self.train] if self.val is None else [self.train, self.val])]
        means = [float(e.mean()) if len(e) else math.nan for e in errs]
        return means[0], (means[1] if len(means) > 1 else None)


def _checked_val(val: np.ndarray | FrameView | None, shape: tuple[int, int, int]
                 ) -> np.ndarray | FrameView | None:
    """`val` (None when empty), or an InputError when its frames do not match `shape`."""
    if val is None or len(val) == 0:
        return None
    if tuple(val.shape[1:]) != tuple(shape[1:]):
        raise InputError(f"validation frames {tuple(val.shape)} do not match training "
                         f"{tuple(shape)}")
    return val


def _worst_basis(codec: DynsurfCodec) -> tuple[np.ndarray, np.ndarray]:
    """`(mean (3N,), q (3N, d))` float64: the dense expansion's mean and an orthonormal basis
    of its span, `q[:, :j]` spanning the first j components (one QR gives every size)."""
    mean32, dense32 = codec._dense_expansion()
    q, _ = np.linalg.qr(dense32.astype(np.float64).T)
    return mean32.astype(np.float64), q


#: the corrective stores the residuals above this fraction of the max-error limit (a margin
#: for the float rounding between the fit's encoding and a later one)
_TAU = 0.95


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


def _past(deadline: float | None, ahead: float = 0.0) -> bool:
    """Whether `deadline` (a `time.monotonic()` value; None: none) has passed, or will have
    after `ahead` more seconds (the step about to start)."""
    return deadline is not None and time.monotonic() + ahead >= deadline


def _max_error_dim(codec: DynsurfCodec, data: _Frames, d_rms: int, opts: dict[str, Any],
                   deadline: float | None = None) -> tuple[int, bool, FitInfo]:
    """Latent size for the worst-case target, and whether the sparse corrective
    (`dynsurf_corrective.py`) closes the rest: `(d, corrective, record for fit_info)`.

    The error target holds; the ratio floor is a preference. The smallest d >= `d_rms` whose
    largest vertex error over the training and validation frames is <= `max_error` x
    diagonal, when it fits the `min_ratio` byte budget (raw float32 / (decoder + float32
    latents) over those frames). Otherwise, of that d (beyond the budget) and each scanned d
    with a corrective for the vertex-frames still above the limit (`_TAU` of it): the largest
    d inside the budget (the budget spent on the latent, which also serves frames the fit
    never saw), or when none fits, the fewest bytes. Without the corrective (`--opt
    corrective=0`) and no d meeting the target: the largest d (`--latent`, the frame count
    and 12K bound it).

    With a `deadline` the scan runs in a few steps, smallest sizes first, and stops once it
    has passed (`max_error_cut` in the record): the smallest passing size checked, else the
    largest checked (`d_rms` when none was), no corrective. The errors of each size do not
    depend on the steps, so a scan the deadline does not cut chooses as without one."""
    max_error, min_ratio, chunk = opts["max_error"], opts["min_ratio"], opts["chunk"]
    F, N, _ = data.shape
    T = F + data.val_frames  # the frames whose latents a model stores
    d_max = codec.latent_dim
    fixed = codec.nbytes() - d_max * codec._basis_stored[0].nbytes
    per_d = codec._basis_stored[0].nbytes + 4 * T
    raw = T * N * 12

    def bytes_at(d: int) -> int:
        return fixed + d * per_d

    d_budget = d_max
    if min_ratio > 0:
        affordable = int((raw / min_ratio - fixed) // per_d)
        d_budget = max(d_rms, min(d_max, affordable))
    lo, hi = data.bounds()
    diagonal = max(float(np.linalg.norm(hi.astype(np.float64) - lo)), 1e-30)
    limit = max_error * diagonal
    tau = _TAU * limit
    dims = np.arange(d_rms, d_max + 1)
    # coarse-to-fine scan: errors at a few sizes, then every size in the first passing bracket
    coarse = np.unique(np.r_[dims[:: max(1, len(dims) // 8)], d_budget, d_max])
    per_size = 0.0  # measured seconds of the scan per latent size (the first step's)
    if deadline is None:
        stats = data.worst_errors(codec, coarse, chunk, tau)
    else:
        # the first step checks one size, which times a step: a later step starts only
        # when, at that rate per size (an upper bound: sizes share a pass), it ends in time
        parts: list[np.ndarray] = []
        steps = [coarse[:1], *np.array_split(coarse[1:], min(len(coarse) - 1, 2))]
        for step in (s for s in steps if len(s)):
            if _past(deadline, per_size * len(step)):
                break
            t = time.monotonic()
            parts.append(data.worst_errors(codec, step, chunk, tau))
            per_size = max(per_size, (time.monotonic() - t) / len(step))
        stats = np.concatenate(parts, axis=1) if parts else np.zeros((3, 0))
        if stats.shape[1] < len(coarse):
            return _cut_dim(coarse[: stats.shape[1]], stats, d_rms, d_budget, limit,
                            diagonal, raw, bytes_at)
    worst = dict(zip(coarse.tolist(), stats[0].tolist(), strict=True))
    over = {d: (int(stats[1, i]), int(stats[2, i])) for i, d in enumerate(coarse.tolist())}
    passing = [d for d in coarse.tolist() if worst[d] <= limit]
    d_pure = passing[0] if passing else None
    cut = False
    if passing:
        below = [c for c in coarse.tolist() if c < passing[0]]
        fine = np.arange(below[-1] + 1 if below else d_rms, passing[0])
        if len(fine) and _past(deadline, per_size * len(fine)):  # no time for a fine scan:
            # the first passing coarse size
            cut = True
        elif len(fine):
            worst.update(zip(fine.tolist(), data.worst_errors(codec, fine, chunk, tau)[0]
                             .tolist(), strict=True))
            ok = [f for f in fine.tolist() if worst[f] <= limit]
            d_pure = ok[0] if ok else d_pure
    # (bytes, d, corrective) of every way to meet the target; the pure latent first on ties
    options: list[tuple[int, int, bool]] = []
    if d_pure is not None:
        options.append((bytes_at(d_pure), d_pure, False))
    if opts["corrective"] and (d_pure is None or d_pure > d_budget) and _past(
            deadline, 7 * per_size):
        cut = True  # no time for the residual pass: the latent alone
    elif opts["corrective"] and (d_pure is None or d_pure > d_budget):
        # the sizes just inside the budget too: there a small corrective may keep both
        near = np.setdiff1d(np.arange(max(d_rms, d_budget - 6), d_budget + 1), coarse)
        if len(near):
            more = data.worst_errors(codec, near, chunk, tau)
            for i, d in enumerate(near.tolist()):
                worst[d], over[d] = float(more[0, i]), (int(more[1, i]), int(more[2, i]))
        options += [(bytes_at(d) + corrective_bytes(e, f, d, N), d, True)
                    for d, (e, f) in over.items() if worst[d] > limit]
    # within the ratio floor: the largest latent (lowest mean error, and the best on frames
    # the fit never saw, which the corrective cannot help); else the fewest bytes
    within = [o for o in options if min_ratio <= 0 or o[0] <= raw / min_ratio]
    if within:
        total, d, corr = max(within, key=lambda o: (o[1], -o[0], not o[2]))
    elif options:
        total, d, corr = min(options, key=lambda o: (o[0], o[2], o[1]))
    else:  # the target is out of reach: the most the latent can do
        d, corr = d_max, False
        total = bytes_at(d)
    info: FitInfo = {
        "latent_dim_rms": int(d_rms), "latent_dim_budget": int(d_budget),
        "max_error_fit": worst[d] / diagonal, "max_error_met": bool(worst[d] <= limit),
        "ratio_fit": raw / total, "corrective": bool(opts["corrective"]),
    }
    if cut:
        info["max_error_cut"] = True
    return int(d), corr, info


def _cut_dim(checked: np.ndarray, stats: np.ndarray, d_rms: int, d_budget: int, limit: float,
             diagonal: float, raw: int, bytes_at: Any) -> tuple[int, bool, FitInfo]:
    """`_max_error_dim`'s choice when the deadline cut its scan after the sizes `checked
    (k,)` with `stats (3, k)`: the smallest checked size that meets the limit, else the
    largest checked, else (none checked) `d_rms`; never a corrective."""
    info: FitInfo = {"latent_dim_rms": int(d_rms), "latent_dim_budget": int(d_budget),
                     "max_error_cut": True}
    if not len(checked):
        return int(d_rms), False, info
    ok = np.nonzero(stats[0] <= limit)[0]
    i = int(ok[0]) if len(ok) else len(checked) - 1
    d = int(checked[i])
    info["max_error_fit"] = float(stats[0, i]) / diagonal
    info["max_error_met"] = bool(stats[0, i] <= limit)
    info["ratio_fit"] = raw / bytes_at(d)
    info["corrective"] = False
    return d, False, info


def _kept_message(info: FitInfo) -> str:
    """The one line a fit prints when it could not meet both the max-error target and the
    ratio floor: which one it kept, with both figures."""
    err = f"max error {100 * info['max_error_fit']:.3f} % of the diagonal"
    ratio = f"ratio {info['ratio_fit']:.1f}:1"
    target = f"max_error {100 * info['max_error']:g} %"
    floor = f"min_ratio {info['min_ratio']:g}"
    if info["kept"] == "max_error":
        return f"dynsurf: kept {target} ({err}) at {ratio}, below {floor}"
    if info["kept"] == "min_ratio":
        return f"dynsurf: kept {floor} ({ratio}); {err}, above {target}"
    return f"dynsurf: met neither {target} ({err}) nor {floor} ({ratio})"


def _cut_message(info: FitInfo, d: int) -> str:
    """The one line a fit prints when its deadline cut the max-error scan."""
    if "max_error_fit" not in info:
        return (f"dynsurf: the time budget cut the max-error check (target "
                f"{100 * info['max_error']:g} % of the diagonal): latent {d} from the RMS "
                "target, its max error unchecked")
    return (f"dynsurf: the time budget cut the max-error scan at latent {d}: max error "
            f"{100 * info['max_error_fit']:.3f} % of the diagonal (target "
            f"{100 * info['max_error']:g} %)")


def _close_with_corrective(codec: DynsurfCodec, data: _Frames, info: FitInfo,
                           opts: dict[str, Any]) -> DynsurfCodec:
    """`codec` with the corrective of the training and validation frames' residuals above
    `_TAU` x the limit (none needed: `codec` itself); the record updated with what it
    reaches and costs."""
    lo, hi = data.bounds()
    diagonal = max(float(np.linalg.norm(hi.astype(np.float64) - lo)), 1e-30)
    tau = _TAU * opts["max_error"] * diagonal
    latents, entries, kept = data.residuals(codec, tau, opts["chunk"])
    corr = build_corrective(latents, entries)
    if corr is None:
        info["max_error_fit"] = kept / diagonal
        info["max_error_met"] = bool(kept <= opts["max_error"] * diagonal)
        return codec
    out = DynsurfCodec(codec._stored, codec.num_bones, codec._x0, codec._basis_stored, corr)
    # what is left: the errors at or below tau, and the int16 rounding of the residuals
    left = max(kept, corr.step * math.sqrt(3) / 2)
    info["max_error_fit"] = left / diagonal
    info["max_error_met"] = bool(left <= opts["max_error"] * diagonal)
    return out


#: bones are added while the skin's worst vertex (free per-frame bones, fit frames) is above
#: this fraction of the max-error limit: the latent adds its truncation on top
_SKIN_MARGIN = 0.8
#: rounds of bone insertion (each one weight update and two bone solves)
_GROW_ROUNDS = 6
#: vertices a new bone starts from (its seed's rest-pose neighbours): measured on samba[:48]
#: and chickenCrossing, 16 lowered the worst vertex each round where ~N/2K (150) did not
_SEED_VERTICES = 16


def _grow_bones(skin: Skin, frames: np.ndarray, data: _Frames, opts: dict[str, Any],
                reserve: FinishReserve, progress: ProgressFn | None
                ) -> tuple[Skin, FitInfo]:
    """Bones added where the worst vertices are (SSDR's iterative bone insertion, Le & Deng
    2012, driven by the largest vertex error instead of the total): while the skin's
    largest vertex error over the fit frames `(F, N, 3)` with free per-frame bones is above
    `_SKIN_MARGIN` x the max-error limit, a new bone at each of the worst regions (a
    quarter of the bones so far a round, at most `grow` in all; each takes the
    `_SEED_VERTICES` around its worst vertex), then a weight update and
    the rest pose; a round that does not lower the worst vertex is dropped, and the rounds
    after it add one bone each (at the worst vertex) until one of those does not pay.
    A round starts only when it and the finishing work after it end by the fit's deadline
    (`reserve`; its solves are timed as the sweeps' are); a round the deadline leaves out is
    recorded as `bones_cut`. Returns the skin and the record (`bones_added`,
    `skin_max_error` as a fraction of the diagonal)."""
    lo, hi = data.bounds()
    diagonal = max(float(np.linalg.norm(hi.astype(np.float64) - lo)), 1e-30)
    above = _SKIN_MARGIN * opts["max_error"] * diagonal
    N = skin.rest.shape[0]
    X = solve_bones(skin, frames)
    err = vertex_max_errors(skin.matrix(), frames, X)
    start, added, single, cut = skin.num_bones, 0, False, False
    for _ in range(_GROW_ROUNDS):
        room = min(opts["grow"] - added, 65535 - skin.num_bones, N - skin.num_bones)
        if err.max() <= above or room <= 0:
            break
        if not reserve.may_start("solve", "weights", "solve", "rest", "solve", "solve"):
            cut = True
            break
        count = 1 if single else min(room, max(1, skin.num_bones // 4))
        clusters = bone_seeds(skin.rest, err, count, above, min(_SEED_VERTICES, N))
        cand = insert_bones(skin, clusters)
        with reserve.timed("solve"):
            Xc = solve_bones(cand, frames)
        with reserve.timed("weights"):
            cand = update_weights(cand, frames, Xc, opts["candidates"])
        with reserve.timed("solve"):
            Xc = solve_bones(cand, frames)
        with reserve.timed("rest"):
            cand = Skin(update_rest(cand, frames, Xc), cand.index, cand.weight, cand.num_bones)
        with reserve.timed("solve"):
            Xc = solve_bones(cand, frames)
        err_c = vertex_max_errors(cand.matrix(), frames, Xc)
        if err_c.max() >= err.max():
            if single or len(clusters) == 1:
                break
            single = True  # a round of several that did not pay: one bone at the worst vertex
            continue
        skin, X, err, added = cand, Xc, err_c, added + len(clusters)
        if progress is not None:
            progress({"bones": skin.num_bones, "bones_added": added,
                      "skin_max_error": float(err.max()) / diagonal})
    info: FitInfo = {"bones_start": start, "bones_added": added,
                     "skin_max_error": float(err.max()) / diagonal}
    if cut:
        info["bones_cut"] = True
    return skin, info


def _bones_progress(progress: ProgressFn | None, done: int, sweeps: int, t0: float,
                    elapsed0: float) -> ProgressFn | None:
    """The fit's progress callback for the bone-insertion rounds: records of `stage: bones`
    (each costs about one sweep) at the last sweep's epoch."""
    if progress is None:
        return None

    def report(rec: dict[str, Any]) -> None:
        progress({"epoch": done, "epochs": sweeps, "stage": "bones",
                  "elapsed_s": elapsed0 + time.monotonic() - t0, "train_error": None,
                  "val_error": None, **rec})

    return report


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
