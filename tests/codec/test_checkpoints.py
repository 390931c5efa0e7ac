"""Training checkpoints are untrusted files: a pickle payload is refused and runs nothing, a
truncated one is one clear error naming it, resuming without one says so the same way for
every codec, and `dynsurf train` says what it does with an earlier run's checkpoint and
removes its own once the model is written (unless --keep-checkpoint or interrupted)."""

from __future__ import annotations

import builtins
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.codec.base import FitConfig
from dynsurf.codec.dense.paper import PaperVAECodec
from dynsurf.codec.skin.codec import DynsurfCodec
from dynsurf.errors import FormatError, InputError
from dynsurf.model.train import default_checkpoint, train_model
from tests.codec._datasets import build_dataset
from tests.synthetic import synthetic_capture

pytestmark = pytest.mark.slow

AE_OPTS = {"optimizer": "adam", "hidden": "16,8", "batch_size": 8}
OURS_OPTS = {"bones": 8, "target": 0}
NO_CHECKPOINT = "cannot resume: there is no checkpoint from an earlier run here"


@pytest.fixture(scope="module")
def frames() -> tuple[np.ndarray, np.ndarray]:
    torch.set_num_threads(1)
    v, f = synthetic_capture("chickenCrossing", slice(0, 16))
    return v - v.mean(axis=1, keepdims=True), f


def fit_ae(frames, ck: Path, *, resume: bool = False, epochs: int = 2) -> PaperVAECodec:
    v, f = frames
    cfg = FitConfig(latent_dim=4, epochs=epochs, device="cpu", checkpoint=ck, resume=resume,
                    options=AE_OPTS)
    return PaperVAECodec.fit(v, None, f, cfg)


def fit_dynsurf(frames, ck: Path, *, resume: bool = False, epochs: int = 1) -> DynsurfCodec:
    v, f = frames
    cfg = FitConfig(latent_dim=4, epochs=epochs, checkpoint=ck, resume=resume,
                    options=OURS_OPTS)
    return DynsurfCodec.fit(v, None, f, cfg)


class WriteFile:
    """Unpickling this calls builtins.exec, which writes `marker`: what a hostile
    checkpoint would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Callable[..., object], tuple[str]]:
        return (builtins.exec, (f"open({str(self.marker)!r}, 'w').write('ran')",))


def test_a_torch_checkpoint_carrying_a_pickle_payload_is_refused_and_runs_nothing(
        frames, tmp_path: Path) -> None:
    ck = tmp_path / "model.checkpoint.pt"
    fit_ae(frames, ck)
    state = torch.load(ck, weights_only=True)  # a genuine checkpoint, plain data only
    marker = tmp_path / "pwned"
    state["history"].append({"epoch": WriteFile(marker)})
    torch.save(state, ck)
    with pytest.raises(FormatError, match=r"model\.checkpoint\.pt: refused: .*could run code"):
        fit_ae(frames, ck, resume=True, epochs=3)
    assert not marker.exists()


def test_an_ours_checkpoint_carrying_a_pickle_payload_is_refused_and_runs_nothing(
        frames, tmp_path: Path) -> None:
    ck = tmp_path / "ck.npz"
    fit_dynsurf(frames, ck)
    marker = tmp_path / "pwned"
    with np.load(ck) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["meta"] = np.array([WriteFile(marker)], dtype=object)
    with open(ck, "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(FormatError, match=r"ck\.npz: unreadable dynsurf checkpoint"):
        fit_dynsurf(frames, ck, resume=True, epochs=2)
    assert not marker.exists()


@pytest.mark.parametrize("codec", ["ae", "dynsurf"])
def test_a_truncated_checkpoint_is_a_format_error_naming_it(codec: str, frames,
                                                            tmp_path: Path) -> None:
    fit = fit_ae if codec == "ae" else fit_dynsurf
    ck = tmp_path / "ck.bin"
    fit(frames, ck)
    data = ck.read_bytes()
    for cut in (len(data) // 2, 10, 0):
        ck.write_bytes(data[:cut])
        with pytest.raises(FormatError, match=rf"{ck}: unreadable .*checkpoint"):
            fit(frames, ck, resume=True, epochs=3)


@pytest.mark.parametrize("codec", ["ae", "dynsurf"])
def test_resume_without_a_checkpoint_says_so_the_same_way_for_every_codec(
        codec: str, frames, tmp_path: Path) -> None:
    fit = fit_ae if codec == "ae" else fit_dynsurf
    ck = tmp_path / "none.ckpt"
    with pytest.raises(InputError, match=rf"{ck}: {NO_CHECKPOINT}"):
        fit(frames, ck, resume=True)
    assert not ck.exists()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return build_dataset("synthetic", tmp_path_factory.mktemp("ds") / "tube",
                         pieces=(slice(0, 12), slice(12, 20)), names=("walk", "turn"))


def train_cli(dataset, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dynsurf.cli", "train", str(dataset.path), "-o", str(out),
         "--codec", "ae", "--latent", "3", "--epochs", "2", "--device", "cpu", "--threads", "1",
         "--opt", "optimizer=adam", "--opt", "hidden=16,8", *extra],
        capture_output=True, text=True, timeout=300, env=dict(os.environ, COLUMNS="200"),
    )


def test_train_cli_truncated_checkpoint_is_one_line_naming_the_file(dataset,
                                                                     tmp_path: Path) -> None:
    out = tmp_path / "model"
    r = train_cli(dataset, out, "--keep-checkpoint")
    assert r.returncode == 0, r.stderr
    ck = default_checkpoint(out)
    ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 3])
    r = train_cli(dataset, out, "--resume")
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert f"error: {ck}: unreadable checkpoint" in r.stderr


def test_train_removes_its_checkpoint_unless_asked_to_keep_it(dataset, tmp_path: Path) -> None:
    runner = CliRunner()
    base = ["train", str(dataset.path), "--codec", "ae", "--latent", "3", "--epochs", "2",
            "--device", "cpu", "--opt", "hidden=16,8"]
    kept = tmp_path / "kept"
    r = runner.invoke(app, [*base, "-o", str(kept), "--keep-checkpoint"])
    assert r.exit_code == 0, r.output
    assert default_checkpoint(kept).is_file()
    gone = tmp_path / "gone"
    r = runner.invoke(app, [*base, "-o", str(gone)])
    assert r.exit_code == 0, r.output
    assert not default_checkpoint(gone).exists() and (gone / "model.json").is_file()


def test_train_without_resume_says_it_discards_an_earlier_checkpoint(dataset,
                                                                     tmp_path: Path) -> None:
    out = tmp_path / "model"
    ck = default_checkpoint(out)
    cfg = FitConfig(latent_dim=3, epochs=1, device="cpu", options={"hidden": "16,8"})
    train_model(dataset, out, codec_name="ae", config=cfg, keep_checkpoint=True)
    before = ck.read_bytes()
    r = train_cli(dataset, out, "--overwrite", "--keep-checkpoint", "--seed", "5")
    assert r.returncode == 0, r.stderr
    assert (f"discarding checkpoint {ck} from an earlier run; pass --resume to continue it"
            in r.stderr)
    assert ck.read_bytes() != before  # this run's own checkpoint, not the earlier one


def test_an_interrupted_training_keeps_its_checkpoint_to_resume(dataset, tmp_path: Path) -> None:
    out = tmp_path / "model"
    calls = []

    def stop(rec: dict) -> None:
        calls.append(rec)
        raise KeyboardInterrupt

    cfg = FitConfig(latent_dim=3, epochs=5, device="cpu", options={"hidden": "16,8"})
    train_model(dataset, out, codec_name="ae", config=cfg, progress=stop)
    assert calls and default_checkpoint(out).is_file()
    resumed = FitConfig(latent_dim=3, epochs=2, device="cpu", resume=True,
                        options={"hidden": "16,8"})
    train_model(dataset, out, codec_name="ae", config=resumed)
    assert not default_checkpoint(out).exists()  # done now: removed


def test_ctrl_c_of_the_train_command_says_so_keeps_the_checkpoint_and_exits_130(
        dataset, tmp_path: Path) -> None:
    """It used to exit 0 with a plain "wrote" line (model.json says `stopped: interrupted`,
    the command looked for another key), the checkpoint left without a word."""
    import pty
    import select
    import signal
    import time

    out = tmp_path / "model"
    ck = default_checkpoint(out)
    # stderr on a terminal: the progress bar says when the epochs run (a loaded machine may
    # take many seconds to get there; a checkpoint is only written every minute)
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "dynsurf.cli", "train", str(dataset.path), "-o", str(out),
         "--codec", "ae", "--latent", "3", "--epochs", "100000", "--device", "cpu",
         "--threads", "1", "--opt", "hidden=16,8"],
        stdout=subprocess.PIPE, stderr=slave, text=True,
        env=dict(os.environ, COLUMNS="200", NO_COLOR="1"),
        # a Ctrl-C must reach it even when this test runs where SIGINT is ignored (nohup, a
        # background job of a script): the child starts with the default disposition
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    os.close(slave)
    seen = b""

    def read(until: bytes | None, within_s: float) -> None:
        nonlocal seen
        deadline = time.monotonic() + within_s
        while time.monotonic() < deadline and (until is None or until not in seen):
            if not select.select([master], [], [], 0.2)[0]:
                if until is None and proc.poll() is not None:
                    return
                continue
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                return
            if not chunk:
                return
            seen += chunk

    try:
        read(b"epoch", 240)
        assert b"epoch" in seen, seen.decode(errors="replace")
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=120)
        read(None, 10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    stderr = seen.decode(errors="replace")
    assert proc.returncode == 130, stderr
    assert "interrupted: the best weights so far" in stdout, stdout
    assert f"its checkpoint {ck} is kept" in stderr and "--resume" in stderr, stderr
    assert "Traceback" not in stderr, stderr
    assert (out / "model.json").is_file() and ck.is_file()
