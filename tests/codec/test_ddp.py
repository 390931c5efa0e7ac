"""The torch codecs under torchrun (PyTorch DDP, gloo on the CPU): two processes train the same
curve as one, rank 0 alone writes and prints, `--resume` continues, and a failure on any rank
is one error line and a non-zero exit, not a hang."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from dynsurf.codec.base import FitConfig
from dynsurf.codec.dense.ddp import share, torchrun_env
from dynsurf.data.dataset import Dataset
from dynsurf.errors import InputError
from dynsurf.model.train import default_checkpoint, train_model
from tests.codec._datasets import build_dataset

# batch 7 of 56 training frames: 8 global batches, each split 4 + 3 over two ranks
OPTS = {"optimizer": "adam", "hidden": "16,8"}
EPOCHS, RESUMED_EPOCHS, BATCH, LATENT = 3, 5, 7, 4
RTOL = 1e-4  # float summation order differs between one and two processes (seen: ~1e-7)
TIMEOUT_S = 120  # a hang fails the test instead of the suite

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not torch.distributed.is_available()
                                 or not torch.distributed.is_gloo_available(),
                                 reason="this torch build has no torch.distributed gloo backend")]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Dataset:
    root = tmp_path_factory.mktemp("ddp")
    return build_dataset("synthetic", root / "ds", pieces=(slice(0, 40), slice(40, 70)),
                         names=("a", "b"))


def torchrun(dataset: Dataset, out: Path, *extra: str, codec: str = "paper",
             epochs: int = EPOCHS, launcher: tuple[str, ...] = ()
             ) -> subprocess.CompletedProcess[str]:
    """`torchrun --standalone --nproc-per-node 2 -m dynsurf.cli train ...` (a free port is
    found by the standalone rendezvous)."""
    opts = [a for k, v in OPTS.items() for a in ("--opt", f"{k}={v}")]
    return subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
         *launcher, "-m", "dynsurf.cli", "train", str(dataset.path), "-o", str(out),
         "--codec", codec,
         "--latent", str(LATENT), "--epochs", str(epochs), "--batch-size", str(BATCH),
         "--device", "cpu", *opts, *extra],
        capture_output=True, text=True, timeout=TIMEOUT_S,
        env=dict(os.environ, OMP_NUM_THREADS="1", COLUMNS="200", NO_COLOR="1"),
    )


def one_process(dataset: Dataset, out: Path, *, epochs: int = EPOCHS, resume: bool = False
                ) -> Path:
    torch.set_num_threads(1)
    cfg = FitConfig(latent_dim=LATENT, epochs=epochs, device="cpu", batch_size=BATCH,
                    checkpoint=default_checkpoint(out), resume=resume, options=dict(OPTS))
    return train_model(dataset, out, codec_name="paper", config=cfg, keep_checkpoint=True)


def history(model: Path) -> tuple[list[int], np.ndarray]:
    """(epoch numbers, (E, 2) train and validation errors) recorded in model.json."""
    h = json.loads((model / "model.json").read_text())["training"]["history"]
    return [r["epoch"] for r in h], np.array([[r["train_error"], r["val_error"]] for r in h])


@pytest.fixture(scope="module")
def runs(dataset: Dataset, tmp_path_factory: pytest.TempPathFactory
         ) -> tuple[Path, Path, subprocess.CompletedProcess[str]]:
    """(one-process model, two-process model, the torchrun run), each in its own folder."""
    one = one_process(dataset, tmp_path_factory.mktemp("one") / "model")
    two = tmp_path_factory.mktemp("two") / "model"
    r = torchrun(dataset, two, "--keep-checkpoint")
    assert r.returncode == 0, r.stderr
    return one, two, r


def test_share_cuts_a_batch_into_contiguous_near_equal_parts() -> None:
    for n in (1, 2, 7, 8, 33):
        for world in (1, 2, 3, 5):
            parts = [share(n, world, r) for r in range(world)]
            assert parts[0][0] == 0 and parts[-1][1] == n
            assert all(a[1] == b[0] for a, b in zip(parts, parts[1:], strict=False))
            sizes = [hi - lo for lo, hi in parts]
            assert max(sizes) - min(sizes) <= 1


def test_two_processes_train_the_one_process_curve(runs) -> None:
    one, two, _ = runs
    e1, h1 = history(one)
    e2, h2 = history(two)
    assert e1 == e2 == list(range(1, EPOCHS + 1))
    np.testing.assert_allclose(h2, h1, rtol=RTOL)
    assert not np.array_equal(h1[0], h1[-1])  # it trained: the errors moved


def test_rank_0_alone_writes_and_reports(runs) -> None:
    one, two, r = runs
    # one model, one checkpoint, no temporaries beside them; the same files as one process
    assert sorted(p.name for p in two.parent.iterdir()) == ["model", "model.checkpoint.pt"]
    assert sorted(p.name for p in two.iterdir()) == sorted(p.name for p in one.iterdir())
    wrote = [line for line in r.stdout.splitlines() if line.startswith("wrote ")]
    assert wrote == [f"wrote {two}: " + wrote[0].split(": ", 1)[1]]  # printed once, rank 0
    assert "error" not in r.stderr and "warning" not in r.stderr


def test_resume_under_torchrun_continues_like_one_process(runs, dataset: Dataset) -> None:
    one, two, _ = runs
    r = torchrun(dataset, two, "--resume", epochs=RESUMED_EPOCHS)
    assert r.returncode == 0, r.stderr
    one_process(dataset, one, epochs=RESUMED_EPOCHS, resume=True)
    e1, h1 = history(one)
    e2, h2 = history(two)
    assert e2 == list(range(1, RESUMED_EPOCHS + 1)) == e1
    np.testing.assert_allclose(h2, h1, rtol=RTOL)
    info = json.loads((two / "model.json").read_text())["training"]
    assert info["resumed_from_epoch"] == EPOCHS
    assert not default_checkpoint(two).exists()  # removed once the model is written


@pytest.mark.parametrize("case", ["every rank", "rank 0 only"])
def test_a_failure_is_one_error_line_and_a_non_zero_exit(case: str, dataset: Dataset,
                                                         tmp_path: Path) -> None:
    out = tmp_path / "model"
    # torchrun looks at its workers every 12 s (and kills the rest once one has failed): both
    # have exited on their own by then unless one is stuck (1 s was too short on a loaded
    # machine for the rank that learns of rank 0's failure, and 5 s once in a fresh venv's
    # first run, where each rank also compiles its imports)
    slow = ("--monitor-interval", "12")
    if case == "every rank":  # a bad codec option: every rank refuses it
        r = torchrun(dataset, out, "--opt", "hidden=wide", launcher=slow)
        expected = "option hidden must be"
    else:  # the output exists: only rank 0 checks it, the other rank must stop with it
        out.mkdir()
        (out / "keep.txt").write_text("mine")
        r = torchrun(dataset, out, launcher=slow)
        expected = "already exists"
    assert r.returncode != 0
    errors = [line for line in r.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and expected in errors[0], r.stderr
    assert "interrupted" not in r.stderr
    assert "[rank" not in r.stderr, r.stderr  # no rank's traceback (torchrun prefixes them)
    # both ranks stopped on their own with exit 2: neither had to be killed (SIGTERM)
    assert r.stderr.count("exitcode  : 2 ") == 2 and "SIGTERM" not in r.stderr, r.stderr
    if case == "rank 0 only":
        assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_torchrun_refuses_a_codec_that_is_not_data_parallel_and_a_missing_gpu(
        dataset: Dataset, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for k, v in {"WORLD_SIZE": "2", "RANK": "0", "LOCAL_RANK": "0", "LOCAL_WORLD_SIZE": "2",
                 "MASTER_ADDR": "localhost", "MASTER_PORT": "1"}.items():
        monkeypatch.setenv(k, v)
    assert torchrun_env() is not None
    for codec in ("dynsurf", "pca"):
        with pytest.raises(InputError, match=rf"codec '{codec}' does not train under torchrun "
                           r"\(only paper, ae do\): run `dynsurf train` as one process"):
            train_model(dataset, tmp_path / codec, codec_name=codec, config=FitConfig())
        assert not (tmp_path / codec).exists()
    if not torch.cuda.is_available():  # before the group opens: every rank says the same
        with pytest.raises(InputError, match="--device cuda: no CUDA device is available"):
            train_model(dataset, tmp_path / "ae", codec_name="ae",
                        config=FitConfig(device="cuda", options=dict(OPTS)))
        assert not (tmp_path / "ae").exists()


def worker_pid(launcher: int, rank: int) -> int | None:
    """The pid of torchrun's worker of `rank` (Linux /proc), None while it is not started."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            env = (stat.parent / "environ").read_bytes().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue
        if ppid == launcher and f"RANK={rank}".encode() in env:
            return int(stat.parent.name)
    return None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds the worker in /proc")
def test_a_signal_to_one_rank_stops_every_rank_at_the_same_batch(
        dataset: Dataset, tmp_path: Path) -> None:
    """Ctrl-C or SIGTERM reaches the ranks at different moments (here: rank 1 alone); they
    must stop after the same batch, and rank 0 still write the best model so far (a rank that
    left the loop alone would leave the other waiting in a collective)."""
    out = tmp_path / "model"
    opts = [a for k, v in OPTS.items() for a in ("--opt", f"{k}={v}")]
    p = subprocess.Popen(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
         "-m", "dynsurf.cli", "train", str(dataset.path), "-o", str(out), "--codec", "ae",
         "--latent", str(LATENT), "--epochs", "100000", "--batch-size", str(BATCH),
         "--device", "cpu", "--opt", "checkpoint_every=0", *opts],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        env=dict(os.environ, OMP_NUM_THREADS="1", COLUMNS="200", NO_COLOR="1"),
    )
    try:
        ckpt = default_checkpoint(out)
        deadline = time.monotonic() + TIMEOUT_S
        while not ckpt.exists() and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)  # the first epoch's checkpoint: training is under way
        rank1 = worker_pid(p.pid, 1)
        assert ckpt.exists() and rank1 is not None, "training did not start"
        os.kill(rank1, signal.SIGINT)
        stdout, stderr = p.communicate(timeout=TIMEOUT_S)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    # both ranks stopped cleanly; rank 0 says the run was interrupted and exits 130, as `train`
    # does outside torchrun (issue 16), which torchrun reports as its child's exit code
    assert p.returncode != 0 and "exitcode  : 130" in stderr, stderr
    assert "training interrupted:" in stderr and "--resume" in stderr, stderr
    t = json.loads((out / "model.json").read_text())["training"]
    assert t["interrupted"] is True and t["stopped"] == "interrupted", stderr
    assert 1 <= t["epochs"] < 100000
    assert [h["epoch"] for h in t["history"]] == list(range(1, t["epochs"] + 1))
    assert len([line for line in stdout.splitlines() if line.startswith("wrote ")]) == 1
    assert "[rank" not in stderr and "error:" not in stderr, stderr
    assert ckpt.exists()  # kept: --resume continues the interrupted run


@pytest.mark.parametrize("rank", ["0", "1"])
@pytest.mark.parametrize("args", [["--epochs", "abc"], ["--epochs", "0"]],
                         ids=["usage error", "DynsurfError"])
def test_only_rank_0_prints_an_error_every_rank_has(
        rank: str, args: list[str], dataset: Dataset, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from dynsurf import cli

    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", rank)
    monkeypatch.setattr(sys, "argv", ["dynsurf", "train", str(dataset.path), "-o",
                                      str(tmp_path / "m"), "--codec", "ae", *args])
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 2
    err = capsys.readouterr().err
    if rank == "0":
        assert "--epochs" in err
    else:
        assert err == ""
