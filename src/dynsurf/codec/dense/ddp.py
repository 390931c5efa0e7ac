"""Data-parallel training of the torch codecs (`paper`, `ae`) under `torchrun` (PyTorch DDP).

`torchrun --standalone --nproc-per-node P -m dynsurf.cli train ...` starts P copies of
`dynsurf train`; each finds its place from torchrun's environment (`torchrun_env`), and
`train_model` opens the process group once (`process_group`: gloo on CPU, NCCL on GPUs with
each rank on `cuda:LOCAL_RANK`) and closes it at the end, on an error or Ctrl-C too. Without
that environment (or with WORLD_SIZE 1) nothing here is used and training is one process.

How one update stays the one-process update (`torch_fit.fit_torch_model`): every rank draws
the same shuffled order (same seed), cuts each *global* batch (the one-process batch size)
into P contiguous shares (`share`), computes the mean loss of its share weighted by the
share's size, and DDP averages the gradients: the sum is the gradient of the global batch's
mean loss, up to float summation order. Epoch errors are sums gathered from every rank and
added in rank order (`Group.sum`), so every rank holds the same bits and takes the same
early-stopping, best-epoch and time-budget decisions (`Group.decide` sends rank 0's).

Rank 0 alone writes (checkpoints, the model, progress, info lines and warnings: see
`dynsurf.progress.secondary_rank`); the other ranks wait at a barrier. Setup that only
rank 0 does (the output claim and checks) ends in `Group.agree`, so a refusal there stops
every rank at once: rank 0 raises its error, the others a quiet `PeerRankError`.

Ctrl-C and SIGTERM reach every rank at different moments (and twice: from the terminal and
again from torchrun), so while the group is open they only set `Group.interrupted`; the
training loop asks `Group.any` after every batch and all ranks stop at the same batch, as
one process stops on Ctrl-C (rank 0 then writes the best model so far; torchrun allows its
workers 30 s to exit after it forwards a signal, then kills them)."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import timedelta
from types import FrameType

import torch
import torch.distributed as dist

from dynsurf.errors import DynsurfError, InputError, PeerRankError

#: how long a collective waits for a rank that stopped answering (torchrun ends the group
#: long before when a rank exits with an error)
TIMEOUT = timedelta(minutes=60)
_ENV = ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


@dataclass(frozen=True)
class TorchrunEnv:
    """This process's place in a torchrun group (from its environment variables)."""

    world_size: int
    rank: int
    local_rank: int
    local_world_size: int


def torchrun_env() -> TorchrunEnv | None:
    """The torchrun group this process belongs to, or None: run as one process (no torchrun
    environment, or a group of one)."""
    if any(k not in os.environ for k in _ENV):
        return None
    try:
        world = int(os.environ["WORLD_SIZE"])
        rank = int(os.environ["RANK"])
        local = int(os.environ["LOCAL_RANK"])
        local_world = int(os.environ.get("LOCAL_WORLD_SIZE", world))
    except ValueError:
        raise InputError("torchrun environment: WORLD_SIZE, RANK and LOCAL_RANK must be "
                         "integers") from None
    if world <= 1:
        return None
    if not 0 <= rank < world or not 0 <= local < local_world:
        raise InputError(f"torchrun environment: RANK {rank} / LOCAL_RANK {local} outside "
                         f"WORLD_SIZE {world} / LOCAL_WORLD_SIZE {local_world}")
    return TorchrunEnv(world, rank, local, local_world)


def share(n: int, world: int, rank: int) -> tuple[int, int]:
    """Rows `[lo, hi)` of an `n`-row global batch that `rank` of `world` takes: contiguous,
    sizes differing by at most one (the first `n % world` ranks one more; empty when
    `rank >= n`)."""
    base, extra = divmod(n, world)
    lo = rank * base + min(rank, extra)
    return lo, lo + base + (1 if rank < extra else 0)


class Group:
    """The open process group: collectives on small float64 tensors on `device`."""

    def __init__(self, env: TorchrunEnv, device: torch.device) -> None:
        self.env = env
        self.device = device  # where this rank trains (and where NCCL's tensors must be)
        self.interrupted = threading.Event()  # Ctrl-C or SIGTERM reached this rank

    @property
    def rank(self) -> int:
        return self.env.rank

    @property
    def world_size(self) -> int:
        return self.env.world_size

    @property
    def is_main(self) -> bool:
        return self.env.rank == 0

    def sum(self, values: list[float]) -> list[float]:
        """Element-wise sums over the ranks of `values` (the same length on every rank),
        added in rank order in float64: every rank gets the same bits."""
        mine = torch.tensor(values, dtype=torch.float64, device=self.device)
        parts = [torch.empty_like(mine) for _ in range(self.world_size)]
        dist.all_gather(parts, mine)
        total = parts[0].clone()
        for p in parts[1:]:
            total += p
        return [float(v) for v in total.cpu()]

    def any(self, flag: bool) -> bool:
        """True on every rank when `flag` is true on any rank."""
        t = torch.tensor([1.0 if flag else 0.0], dtype=torch.float64, device=self.device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return bool(t.item() != 0.0)

    def decide(self, flag: bool) -> bool:
        """Rank 0's `flag` on every rank (a decision that rests on a rank's own clock)."""
        t = torch.tensor([1.0 if flag else 0.0], dtype=torch.float64, device=self.device)
        dist.broadcast(t, src=0)
        return bool(t.item() != 0.0)

    def agree(self, error: DynsurfError | None) -> None:
        """End of a step only rank 0 does (its `error`, None on the others): if rank 0
        failed, it raises its error and every other rank raises `PeerRankError`."""
        if self.decide(error is not None):
            if error is not None:
                raise error
            raise PeerRankError("rank 0 of the torchrun group failed (it printed why)")

    def barrier(self) -> None:
        if self.device.type == "cuda":
            dist.barrier(device_ids=[self.device.index or 0])
        else:
            dist.barrier()


_current: Group | None = None


def current_group() -> Group | None:
    """The group `process_group` opened in this process (None: one process)."""
    return _current


def _rank_device(env: TorchrunEnv, device: str) -> torch.device:
    """`cuda:LOCAL_RANK` when `device` (auto | cpu | cuda) resolves to CUDA, else the CPU."""
    if device == "cpu" or (device == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if device not in ("auto", "cuda"):
        raise InputError(f"device must be auto, cpu or cuda, got {device!r}")
    count = torch.cuda.device_count()
    if count == 0:
        raise InputError("--device cuda: no CUDA device is available")
    if env.local_world_size > count:
        raise InputError(f"torchrun: {env.local_world_size} processes on this node but only "
                         f"{count} CUDA device(s): pass --nproc-per-node {count} (one process "
                         "per GPU), or --device cpu")
    return torch.device("cuda", env.local_rank)


@contextmanager
def _deferred_interrupts(event: threading.Event) -> Iterator[None]:
    """SIGINT and SIGTERM set `event` instead of raising (main thread only; elsewhere
    signals cannot be caught and nothing changes); the previous handlers come back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def note(signum: int, frame: FrameType | None) -> None:
        event.set()

    previous = {s: signal.signal(s, note) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@contextmanager
def process_group(env: TorchrunEnv | None, device: str) -> Iterator[Group | None]:
    """Open the torchrun group once (`env` None: yields None, one process): NCCL when
    `device` resolves to CUDA (this rank on `cuda:LOCAL_RANK`), else gloo. While it is open
    Ctrl-C and SIGTERM set `Group.interrupted` (see the module docstring). The group is
    destroyed on the way out, whatever ends the block."""
    global _current
    if env is None:
        yield None
        return
    if _current is not None or dist.is_initialized():
        raise InputError("torch.distributed is already initialised in this process")
    rank_device = _rank_device(env, device)
    if rank_device.type == "cuda":
        torch.cuda.set_device(rank_device)
    dist.init_process_group("nccl" if rank_device.type == "cuda" else "gloo",
                            rank=env.rank, world_size=env.world_size, timeout=TIMEOUT)
    group = _current = Group(env, rank_device)
    try:
        with _deferred_interrupts(group.interrupted):
            yield group
    finally:
        _current = None
        dist.destroy_process_group()
