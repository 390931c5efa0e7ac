"""The Codec interface: every compact representation (paper VAE, AE, PCA, dynsurf) speaks it.

Frames given to and returned by a codec are *centred* vertices `(T, N, 3)` float32 in dataset
units; latents are `(T, d)` float32. `nbytes()` accounts honestly for what must ship to
decode: the decoder's parameters as stored (at their stored precision). The latents' bytes
are counted by the model that holds them, not by the codec.

What every codec shares is defined here once: `FitInfo` (what `fit` reports, recorded in
model.json), `Option` and `parse_options` (the `--opt key=value` spec and its one parser),
`resume_checkpoint` (the one resume rule), and the chunked loops (`iter_chunks`,
`encode_chunked`, `decode_chunked`, `decode_chunks`, `reconstruction_error`)."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, TypedDict

import numpy as np

from dynsurf.cluster import TaskRunner
from dynsurf.codec.frames import FrameView
from dynsurf.errors import InputError


@dataclass
class FitConfig:
    """What `dynsurf train` passes to `Codec.fit`. Stop at `epochs` or `minutes`, whichever
    comes first (both None: the codec's own default)."""

    latent_dim: int = 128
    epochs: int | None = None
    minutes: float | None = None
    seed: int = 0
    device: str = "auto"  # "auto" = cuda when available, else cpu
    batch_size: int | None = None
    checkpoint: Path | None = None  # file to checkpoint to (and resume from with resume=True)
    resume: bool = False
    options: dict[str, Any] = field(default_factory=dict)  # codec-specific (--opt key=value)
    # a wall-clock deadline, a `time.monotonic()` value (None: none), that the dynsurf codec
    # keeps inside its long work too (mid-sweep, the max-error scan), so that only encoding
    # and writing follow it; `train_model` sets it from `minutes`, the demo from its budget.
    # Not a setting of the result: never in a fingerprint, checkpoint or model.json
    deadline: float | None = field(default=None, compare=False)
    # where a codec that splits its fit into tasks runs them (`dynsurf.cluster`; None: in this
    # process); `dynsurf train --workers/--scheduler`. Not a setting of the result: never in
    # a fingerprint, checkpoint or model.json
    runner: TaskRunner | None = field(default=None, compare=False, repr=False)


def resume_checkpoint(config: FitConfig) -> Path:
    """The checkpoint a resumed fit continues from; one clear error, the same for every codec,
    when there is none. Every codec's `fit` calls it when `config.resume` (the torch codecs
    through `fit_torch_model`); a codec that fits in one exact pass has nothing to continue,
    but refuses a resume without a checkpoint alike."""
    if config.checkpoint is None:
        raise InputError("cannot resume: no checkpoint file was given")
    path = Path(config.checkpoint)
    if not path.is_file():
        raise InputError("cannot resume: there is no checkpoint from an earlier run here",
                         path=path)
    return path


#: why a fit stopped (`FitInfo.stopped`): its epoch (sweep) budget, its time budget, no more
#: improvement, Ctrl-C, or a training error that stopped being finite
STOP_REASONS = ("epochs", "minutes", "early_stopping", "interrupted", "diverged")


class FitInfo(TypedDict, total=False):
    """What `Codec.fit` reports about the run (`codec.fit_info`), spread into model.json's
    `training` section by `train_model` (`history` replaces the loop's own record).

    Every codec's `fit` fills `stopped`, `elapsed_s` and `history`; the other keys are
    filled by the codecs named beside them."""

    stopped: str  # one of STOP_REASONS
    elapsed_s: float  # wall time of the fit (a resumed fit: the earlier runs' time included)
    history: list[dict[str, Any]]  # progress records (`ProgressFn`), resumed epochs included
    # torch codecs (paper, ae: `torch_fit.TorchFitResult.info`)
    best_epoch: int
    best_error: float | None
    interrupted: bool
    device: str
    resumed_from_epoch: int | None
    # dynsurf
    sweeps: int
    fit_frames: int
    fit_includes_validation: bool  # some fit frames are validation frames: not held out
    target: float
    slack: float
    max_error: float
    min_ratio: float
    latent_dim_rms: int  # the latent size the RMS target chose
    latent_dim_budget: int  # the largest the ratio floor allows
    max_error_fit: float  # worst vertex error reached, fraction of the diagonal
    max_error_met: bool
    max_error_cut: bool  # the deadline (`FitConfig.deadline`) cut the max-error scan short
    refit_cut: bool  # the deadline left no time to refit the rest pose to quantised weights
    ratio_fit: float  # raw float32 / (decoder + float32 latents) over the train + val frames
    ratio_floor_met: bool  # ratio_fit >= min_ratio
    kept: str  # "both", "max_error" or "min_ratio": which target held when not both could
    corrective: bool  # whether the option allowed the sparse corrective
    corrective_frames: int  # frames with stored residuals (codec/corrective.py)
    corrective_entries: int  # vertex residuals stored
    corrective_bytes: int
    bones_start: int  # bones before the max-error insertion (codec/skin/codec.py)
    bones_added: int  # bones it added where the skin's worst vertices were
    skin_max_error: float  # the skin's worst vertex after it (fit frames, free bones)
    bones_cut: bool  # the deadline left the next insertion round out


#: a `--opt` value as given (the CLI reads int, float, bool or str) and as parsed
OptionValue = int | float | str | bool | None


@dataclass(frozen=True)
class Option:
    """One `--opt key=value` setting of a codec: its name, type, default, range and help.

    `kind` is int, float or str; `low`/`high` bound a number (inclusive), `choices` a string;
    `auto` also accepts "auto" (and None), parsed as None: the codec decides from the data;
    `convert` (str options) normalises or refuses a value (raising ValueError), and `expects`
    says what it takes ("two positive widths like 300,128") for the error message."""

    name: str
    kind: type[int] | type[float] | type[str]
    default: OptionValue
    help: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    auto: bool = False
    convert: Callable[[str], str] | None = None
    expects: str = ""

    def parse(self, codec: str, value: object) -> OptionValue:
        """`value` as this option's type, or one InputError naming codec, option and value."""
        if self.auto and (value is None or value == "auto"):
            return None
        bad = InputError(f"{codec}: option {self.name} must be {self._expects()}, "
                         f"got {value!r}")
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise bad
        out: int | float | str
        try:
            if self.kind is int:
                f = float(value)
                if not f.is_integer():
                    raise bad
                out = int(f)
            elif self.kind is float:
                out = float(value)
                if not math.isfinite(out):
                    raise bad
            else:
                out = self.convert(str(value)) if self.convert is not None else str(value)
        except (TypeError, ValueError, OverflowError):
            raise bad from None
        if isinstance(out, str):
            if self.choices is not None and out not in self.choices:
                raise bad
        elif (self.low is not None and out < self.low) or (
                self.high is not None and out > self.high):
            raise bad
        return out

    def _expects(self) -> str:
        if self.choices is not None:
            what = "one of " + ", ".join(self.choices)
        elif self.expects:
            what = self.expects
        elif self.kind is str:
            what = "a string"
        else:
            what = "an integer" if self.kind is int else "a number"
            if self.low is not None and self.high is not None:
                what += f" between {self.low:g} and {self.high:g}"
            elif self.low is not None:
                what += f" >= {self.low:g}"
            elif self.high is not None:
                what += f" <= {self.high:g}"
        return what + (" or auto" if self.auto else "")


def parse_options(codec: str, spec: Sequence[Option], given: Mapping[str, object]
                  ) -> dict[str, OptionValue]:
    """Every option of `spec`: `given[name]` parsed (`Option.parse`), else its default. An
    unknown key is one error listing the known ones:
    "dynsurf: unknown option(s) colour (known: bones, weights, ...)"."""
    known = [o.name for o in spec]
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise InputError(f"{codec}: unknown option(s) {', '.join(unknown)} "
                         f"(known: {', '.join(known)})")
    return {o.name: o.parse(codec, given[o.name]) if o.name in given else o.default
            for o in spec}


#: frames per block of the chunked loops below, unless a caller asks for another size
CHUNK = 256


def iter_chunks(total: int, size: int = CHUNK) -> Iterator[slice]:
    """Consecutive slices covering `range(total)`, each at most `size` long."""
    if size < 1:
        raise InputError(f"chunk size must be >= 1, got {size}")
    for a in range(0, total, size):
        yield slice(a, min(a + size, total))


def decode_chunks(codec: Codec, latents: np.ndarray, size: int = CHUNK
                  ) -> Iterator[np.ndarray]:
    """Latents `(T, d)` decoded `size` at a time: centred frames `(<= size, N, 3)` float32
    per block, so a caller that reduces them (bounds, errors) holds one block at a time."""
    z = np.asarray(latents, np.float32)
    for sl in iter_chunks(len(z), size):
        yield np.asarray(codec.decode(z[sl]), np.float32)


def decode_chunked(codec: Codec, latents: np.ndarray, size: int = CHUNK) -> np.ndarray:
    """Latents `(T, d)` -> centred frames `(T, N, 3)` float32, decoded `size` frames at a time
    (bounded temporaries; the result is what one `decode` call gives)."""
    blocks = list(decode_chunks(codec, latents, size))
    if not blocks:
        return np.zeros((0, codec.num_vertices, 3), np.float32)
    return np.concatenate(blocks, axis=0)


def encode_chunked(codec: Codec, frames: np.ndarray, size: int = CHUNK) -> np.ndarray:
    """Centred frames `(T, N, 3)` (an array or a memory map) -> latents `(T, d)` float32,
    read and encoded `size` frames at a time."""
    blocks = [np.asarray(codec.encode(np.asarray(frames[sl], np.float32)), np.float32)
              for sl in iter_chunks(len(frames), size)]
    if not blocks:
        return np.zeros((0, codec.latent_dim), np.float32)
    return np.concatenate(blocks, axis=0)


def reconstruction_error(codec: Codec, frames: np.ndarray, size: int = CHUNK) -> float:
    """Mean per-vertex Euclidean distance between centred frames `(T, N, 3)` and their
    encode-decode round trip, `size` frames at a time (data units)."""
    errs = []
    for sl in iter_chunks(len(frames), size):
        block = np.asarray(frames[sl], np.float32)
        rec = np.asarray(codec.decode(codec.encode(block)), np.float32)
        errs.append(np.linalg.norm(rec - block, axis=-1).mean(axis=1))
    return float(np.concatenate(errs).mean()) if errs else math.nan


def training_frames(train: np.ndarray, *, min_frames: int = 1) -> np.ndarray:
    """`train` as float32 `(F, N, 3)` with at least `min_frames` frames, or a clear error."""
    train = np.asarray(train, np.float32)
    if train.ndim != 3 or train.shape[2] != 3 or len(train) < min_frames:
        need = "F" if min_frames <= 1 else f"F >= {min_frames}"
        raise InputError(f"training frames must be ({need}, N, 3), got {train.shape}")
    return train


def mix_inputs(latents: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Checked `decode_mix` arguments: latents `(T, M, d)` float32, weights `(T, M)` float64,
    and whether a single frame `(M, d)`, `(M,)` was given; one clear error otherwise."""
    z = np.asarray(latents, np.float32)
    w = np.asarray(weights, np.float64)
    single = z.ndim == 2
    if single:
        z, w = z[None], w[None]
    if z.ndim != 3 or w.shape != z.shape[:2] or z.shape[1] < 1:
        raise InputError(f"decode_mix needs latents (T, M, d) and weights (T, M), got "
                         f"{np.shape(latents)} and {np.shape(weights)}")
    if not (np.isfinite(w).all() and np.allclose(w.sum(axis=1), 1.0, atol=1e-4)):
        raise InputError("decode_mix weights must be finite and each row must sum to 1")
    return z, w, single


#: progress callback: receives {"epoch", "epochs", "elapsed_s", "train_error", "val_error"}
#: (errors = mean per-vertex Euclidean distance in data units)
ProgressFn = Callable[[dict[str, Any]], None]


class Codec(ABC):
    #: registry name used by `--codec`
    name: ClassVar[str]
    #: `fit` trains data-parallel under torchrun (the torch codecs: docs/codecs.md)
    data_parallel: ClassVar[bool] = False
    #: `fit` keeps `FitConfig.deadline` itself, the finishing work after its last step
    #: included (the dynsurf codec: `codec/skin/reserve.py`); the demo's budget watch then
    #: leaves the stopping to it
    keeps_deadline: ClassVar[bool] = False
    #: what the last `fit` reported (empty for a codec loaded from disk). Codecs assign a new
    #: FitInfo (in `__init__` and at the end of `fit`), never change one in place.
    fit_info: FitInfo = {}

    @property
    @abstractmethod
    def latent_dim(self) -> int: ...

    @property
    @abstractmethod
    def num_vertices(self) -> int: ...

    @classmethod
    @abstractmethod
    def fit(
        cls,
        train: np.ndarray,
        val: np.ndarray | None,
        faces: np.ndarray,
        config: FitConfig,
        progress: ProgressFn | None = None,
    ) -> Codec:
        """Learn a codec from centred training frames `(F, N, 3)`; `val` drives early stopping.
        Must be deterministic for `config.seed`, and on KeyboardInterrupt return (or leave in
        the checkpoint) the best model so far rather than nothing."""

    @classmethod
    def fit_view(
        cls,
        train: FrameView,
        val: FrameView | None,
        faces: np.ndarray,
        config: FitConfig,
        progress: ProgressFn | None = None,
    ) -> Codec:
        """`fit` on frames read from the dataset's memory-mapped motions (`train_model`):
        `train (F, N, 3)`, `val (V, N, 3)` views. By default they are gathered into arrays;
        a codec that reads its frames chunk by chunk (the default codec) overrides it."""
        return cls.fit(np.asarray(train), None if val is None else np.asarray(val), faces,
                       config, progress)

    @abstractmethod
    def encode(self, frames: np.ndarray) -> np.ndarray:
        """Centred frames `(T, N, 3)` -> latents `(T, d)` (the posterior mean for a VAE)."""

    @abstractmethod
    def decode(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` (or `(d,)`) -> centred frames `(T, N, 3)` (or `(N, 3)`)."""

    def decode_mix(self, latents: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """The blend operator: frames that mix M captured latents each.

        latents `(T, M, d)` (or `(M, d)`), weights `(T, M)` (or `(M,)`), rows summing to one
        -> centred frames `(T, N, 3)` (or `(N, 3)`). Default: decode of the weighted latent
        sum (a vertex blend for a linear codec); a codec with rotating parts overrides it (the
        skinning codec mixes bones on SO(3), see `codec/bone_blend.py`). A weight of one on a
        single entry gives that latent's decode."""
        z, w, single = mix_inputs(latents, weights)
        mixed = np.einsum("tm,tmd->td", w.astype(np.float64), z).astype(np.float32)
        out = self.decode(mixed)
        return out[0] if single else out

    @abstractmethod
    def nbytes(self) -> int:
        """Bytes of the decoder as it is stored: what a player must load besides latents."""

    @abstractmethod
    def save(self, directory: Path) -> None:
        """Write the codec's parameters into `directory` (which exists)."""

    @classmethod
    @abstractmethod
    def load(cls, directory: Path) -> Codec: ...

    def config(self) -> dict[str, Any]:
        """Hyper-parameters worth recording in model.json."""
        return {}
