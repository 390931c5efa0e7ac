"""The training loop every torch codec shares: budgets, validation-driven early stopping,
atomic checkpoints, resume, and Ctrl-C that still returns a usable model.

Usage (any codec)::

    result = fit_torch_model(
        module,                      # nn.Module, already built (seed torch before building it)
        loss_fn,                     # (module, batch (b, D), share) -> (loss, frame error (b,))
        train_x, val_x,              # float32 tensors (F, D) / (V, D) or None (any device)
        config,                      # FitConfig: epochs / minutes / seed / device / checkpoint
        progress,                    # ProgressFn or None; raising KeyboardInterrupt stops cleanly
        error_fn=val_error_fn,       # (module, batch) -> per-frame mean vertex error (data units)
    )
    # `module` now holds the best weights (lowest validation error; training error without
    # validation data). `result` is a TorchFitResult (history, best epoch, why it stopped).

The per-frame error is the mean per-vertex Euclidean distance in data units (what the
progress bar shows). Determinism: the loop seeds torch with `config.seed` and shuffles with
its own generator; with `config.resume` the checkpoint restores weights, optimizer, best
weights, epoch count, elapsed time and both RNG states, so E epochs + resume to 2E gives the
same weights as 2E straight (on the same device and thread count). A checkpoint refuses to
resume a run whose `fingerprint` (shapes, seed, codec settings) differs.

Under torchrun (`dynsurf.codec.dense.ddp.process_group` is open) the module trains as
DistributedDataParallel: each rank takes its `Share` of every global batch, so `loss_fn`
must return the *mean* loss over the rows it is given (the loop weights it by the share's
size), and any noise it draws must be drawn for the whole global batch (`share.total` rows,
the same on every rank) and sliced to `share.lo:share.hi`, so that the ranks together draw
what one process draws. The per-epoch errors then equal the one-process ones up to float
summation order; only rank 0 writes checkpoints and calls `progress`."""

from __future__ import annotations

import copy
import math
import pickle
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import torch
from torch import nn

from dynsurf.atomic import atomic_file, interrupt_handled
from dynsurf.codec.base import (
    FitConfig,
    FitInfo,
    ProgressFn,
    iter_chunks,
    resume_checkpoint,
)
from dynsurf.codec.dense.ddp import Group, current_group, share
from dynsurf.errors import FormatError, InputError

M = TypeVar("M", bound=nn.Module)


@dataclass(frozen=True)
class Share:
    """The rows `[lo, hi)` of a global batch of `total` rows that this rank computes (one
    process: all of them)."""

    lo: int
    hi: int
    total: int


#: (module, batch (b, D), share) -> (mean loss over the b rows, per-frame error (b,))
LossFn = Callable[[M, torch.Tensor, Share], tuple[torch.Tensor, torch.Tensor]]
#: (module, batch (B, D)) -> per-frame mean vertex error (B,) in data units
ErrorFn = Callable[[M, torch.Tensor], torch.Tensor]

CHECKPOINT_VERSION = 1
EVAL_BLOCK = 512


@dataclass
class TorchFitResult:
    history: list[dict[str, Any]] = field(default_factory=list)
    epochs: int = 0
    best_epoch: int = 0
    best_error: float | None = None
    elapsed_s: float = 0.0
    stopped: str = "epochs"  # one of base.STOP_REASONS
    interrupted: bool = False
    device: str = "cpu"
    resumed_from_epoch: int | None = None

    def info(self) -> FitInfo:
        """Summary for model.json's `training` section (history includes resumed epochs)."""
        return FitInfo(history=[dict(h) for h in self.history], best_epoch=self.best_epoch,
                       best_error=self.best_error, elapsed_s=self.elapsed_s,
                       stopped=self.stopped, interrupted=self.interrupted, device=self.device,
                       resumed_from_epoch=self.resumed_from_epoch)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA device is available")
    if name not in ("cpu", "cuda"):
        raise InputError(f"device must be auto, cpu or cuda, got {name!r}")
    return torch.device(name)


def make_optimizer(params: Iterable[nn.Parameter], name: str, lr: float, momentum: float
                   ) -> torch.optim.Optimizer:
    if name == "sgd":
        return torch.optim.SGD(params, lr=lr, momentum=momentum)
    if name == "adam":
        return torch.optim.Adam(params, lr=lr)
    raise InputError(f"optimizer must be sgd or adam, got {name!r}")


@torch.no_grad()
def error_sum(module: M, x: torch.Tensor, error_fn: ErrorFn[M]) -> float:
    """Sum over the frames `x (V, D)` of `error_fn`, in bounded blocks, in eval mode."""
    was_training = module.training
    module.eval()
    total = 0.0
    for sl in iter_chunks(len(x), EVAL_BLOCK):
        total += float(error_fn(module, x[sl]).sum())
    module.train(was_training)
    return total


def evaluate_error(module: M, x: torch.Tensor, error_fn: ErrorFn[M]) -> float:
    """Mean over the frames `x (V, D)` of `error_fn`, in bounded blocks, in eval mode."""
    return error_sum(module, x, error_fn) / max(1, len(x))


class _LossModule(nn.Module):
    """`loss_fn` over `module` as one forward, what DistributedDataParallel wraps (its
    gradient hooks need the forward to go through the wrapper)."""

    def __init__(self, module: nn.Module, loss_fn: LossFn[Any]) -> None:
        super().__init__()
        self.module = module
        self.loss_fn = loss_fn

    def forward(self, batch: torch.Tensor, part: Share) -> tuple[torch.Tensor, torch.Tensor]:
        return self.loss_fn(self.module, batch, part)


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    with atomic_file(path, "wb") as fh:
        torch.save(state, fh)


_STATE_KEYS = ("version", "fingerprint", "module", "optimizer", "best_state", "best_error",
               "best_epoch", "epoch", "elapsed_s", "history", "gen_state", "torch_rng")


def _load_checkpoint(path: Path, fingerprint: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint is an untrusted file: torch's weights-only unpickler reads tensors and plain
    data (dict, list, str, numbers) and refuses anything else, so loading one runs no code."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        raise FormatError(
            f"{path}: refused: the checkpoint holds Python objects besides tensors and plain "
            "data (loading it could run code); nothing was loaded"
        ) from e
    except Exception as e:  # torch raises many kinds on a truncated or corrupt file
        raise FormatError(f"{path}: unreadable checkpoint, truncated or not a dynsurf "
                          f"checkpoint ({type(e).__name__})") from e
    if not isinstance(state, dict) or any(k not in state for k in _STATE_KEYS):
        raise FormatError(f"{path}: not a dynsurf training checkpoint")
    if state.get("version") != CHECKPOINT_VERSION:
        raise FormatError(f"{path}: checkpoint version {state.get('version')} not supported")
    if state.get("fingerprint") != fingerprint:
        raise InputError(
            "cannot resume: the checkpoint was made by a different run "
            f"(checkpoint {state.get('fingerprint')}, now {fingerprint})",
            path=path,
        )
    return state


def fit_torch_model(
    module: M,
    loss_fn: LossFn[M],
    train: torch.Tensor,
    val: torch.Tensor | None,
    config: FitConfig,
    progress: ProgressFn | None = None,
    *,
    error_fn: ErrorFn[M],
    optimizer: str = "sgd",
    lr: float = 1e-3,
    momentum: float = 0.9,
    batch_size: int = 32,
    default_epochs: int = 10_000,
    patience: int | None = 1000,
    checkpoint_every_s: float = 60.0,
    fingerprint: dict[str, Any] | None = None,
) -> TorchFitResult:
    """Train `module` in place and leave it holding its best weights (see module docstring).

    Stops at the first of: `config.epochs` (else `default_epochs`), `config.minutes`,
    `patience` epochs without improvement, or KeyboardInterrupt (from anywhere inside the
    loop, the progress callback included), which returns normally with `interrupted=True`."""
    group = current_group()
    device = resolve_device(config.device) if group is None else group.device
    module.to(device)
    module.train()
    train = train.to(device)
    val = None if val is None or len(val) == 0 else val.to(device)
    F = len(train)
    bs = max(1, min(int(batch_size), F))
    max_epochs = int(config.epochs) if config.epochs is not None else int(default_epochs)
    budget_s = None if config.minutes is None else float(config.minutes) * 60.0
    fp = {"train": list(train.shape), "val": None if val is None else list(val.shape),
          "seed": int(config.seed), **(fingerprint or {})}
    opt = make_optimizer(module.parameters(), optimizer, lr, momentum)
    torch.manual_seed(config.seed)
    gen = torch.Generator().manual_seed(int(config.seed))
    writes = group is None or group.is_main  # checkpoints and progress: rank 0 only

    result = TorchFitResult(device=str(device))
    best_state = copy.deepcopy(module.state_dict())
    best_error = math.inf
    epoch = 0
    elapsed_before = 0.0
    ckpt = Path(config.checkpoint) if config.checkpoint is not None else None

    if config.resume:  # every rank loads the same checkpoint (one file system)
        ckpt = resume_checkpoint(config)
        st = _load_checkpoint(ckpt, fp)
        try:
            module.load_state_dict(st["module"])
            opt.load_state_dict(st["optimizer"])
            best_state = st["best_state"]
            best_error = float(st["best_error"])
            result.best_epoch = int(st["best_epoch"])
            epoch = int(st["epoch"])
            elapsed_before = float(st["elapsed_s"])
            result.history = list(st["history"])
            gen.set_state(st["gen_state"])
            torch.set_rng_state(st["torch_rng"])
            if device.type == "cuda" and st.get("cuda_rng") is not None:
                torch.cuda.set_rng_state(st["cuda_rng"], device)
        except (RuntimeError, ValueError, TypeError, KeyError) as e:
            raise FormatError(f"{ckpt}: checkpoint does not fit this run ({e})") from e
        result.resumed_from_epoch = epoch

    def checkpoint() -> None:
        if ckpt is None or not writes:
            return
        _save_checkpoint(ckpt, {
            "version": CHECKPOINT_VERSION, "fingerprint": fp,
            "module": module.state_dict(), "optimizer": opt.state_dict(),
            "best_state": best_state, "best_error": best_error, "best_epoch": result.best_epoch,
            "epoch": epoch, "elapsed_s": elapsed_before + (time.perf_counter() - t0),
            "history": result.history, "gen_state": gen.get_state(),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state(device) if device.type == "cuda" else None,
        })

    step = _stepper(module, loss_fn, group)
    vlo, vhi = (0, 0) if val is None else (
        (0, len(val)) if group is None else share(len(val), group.world_size, group.rank))
    t0 = time.perf_counter()
    last_ckpt = t0
    result.stopped = "epochs"
    try:
        while epoch < max_epochs:
            over = budget_s is not None and elapsed_before + time.perf_counter() - t0 >= budget_s
            if group is not None:
                over = group.decide(over)  # rank 0's clock decides for every rank
            if over:
                result.stopped = "minutes"
                break
            perm = torch.randperm(F, generator=gen).to(device)
            err_sum = 0.0
            for a in range(0, F, bs):
                rows = perm[a : a + bs]
                loss, err = step(train, rows)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                err_sum += err
                if group is not None and group.any(group.interrupted.is_set()):
                    raise KeyboardInterrupt  # every rank stops after the same batch
            epoch += 1
            val_sum = 0.0 if val is None else error_sum(module, val[vlo:vhi], error_fn)
            if group is not None:  # the same sums, to the bit, on every rank
                err_sum, val_sum = group.sum([err_sum, val_sum])
            train_err = err_sum / F
            val_err = None if val is None else val_sum / max(1, len(val))
            score = val_err if val_err is not None else train_err
            if not math.isfinite(train_err):
                result.stopped = "diverged"
                break
            if score < best_error:
                best_error = score
                result.best_epoch = epoch
                best_state = copy.deepcopy(module.state_dict())
            elapsed = elapsed_before + time.perf_counter() - t0
            rec = {"epoch": epoch, "epochs": max_epochs, "elapsed_s": round(elapsed, 3),
                   "train_error": train_err, "val_error": val_err}
            result.history.append(rec)
            if time.perf_counter() - last_ckpt >= checkpoint_every_s:
                checkpoint()
                last_ckpt = time.perf_counter()
            if progress is not None and writes:
                progress(dict(rec))
            if patience is not None and epoch - result.best_epoch >= patience:
                result.stopped = "early_stopping"
                break
    except KeyboardInterrupt:
        result.interrupted = True
        interrupt_handled()  # it ends here: the best model is still written
        result.stopped = "interrupted"
    checkpoint()
    module.load_state_dict(best_state)
    module.eval()
    result.epochs = epoch
    result.best_error = None if not math.isfinite(best_error) else float(best_error)
    result.elapsed_s = round(elapsed_before + time.perf_counter() - t0, 3)
    return result


#: (all training rows (F, D), this global batch's row indices (B,)) -> (loss to
#: backpropagate, sum of this rank's per-frame errors)
_Step = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, float]]


def _stepper(module: M, loss_fn: LossFn[M], group: Group | None) -> _Step:
    """The forward of one global batch: the whole batch in one process; under torchrun this
    rank's share through DistributedDataParallel, its mean loss weighted by
    `share size x world / batch size`, so DDP's average of the gradients is the gradient of
    the global batch's mean loss."""
    if group is None:
        def whole(train: torch.Tensor, rows: torch.Tensor) -> tuple[torch.Tensor, float]:
            loss, frame_err = loss_fn(module, train[rows], Share(0, len(rows), len(rows)))
            return loss, float(frame_err.detach().sum())

        return whole

    from torch.nn.parallel import DistributedDataParallel

    wrapped = _LossModule(module, loss_fn)
    ddp = DistributedDataParallel(
        wrapped, device_ids=None if group.device.type != "cuda" else [group.device.index or 0])
    world, rank = group.world_size, group.rank

    def part(train: torch.Tensor, rows: torch.Tensor) -> tuple[torch.Tensor, float]:
        n = len(rows)
        lo, hi = share(n, world, rank)
        if hi == lo:  # fewer rows than ranks: a zero-weight row keeps DDP's gradient hooks
            loss, _ = ddp(train[rows[:1]], Share(0, 1, n))
            return loss * 0.0, 0.0
        loss, frame_err = ddp(train[rows[lo:hi]], Share(lo, hi, n))
        return loss * ((hi - lo) * world / n), float(frame_err.detach().sum())

    return part
