"""`dynsurf train DATASET -o MODEL`: fit a codec and encode every frame."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from dynsurf.commands._options import check_number
from dynsurf.errors import InputError
from dynsurf.progress import bars, info, quiet_option

if TYPE_CHECKING:
    from dynsurf.cluster import TaskRunner


def parse_options(pairs: list[str]) -> dict[str, Any]:
    """`key=value` strings -> dict, values read as int, float, bool or str."""
    out: dict[str, Any] = {}
    for p in pairs:
        if "=" not in p:
            raise InputError(f"--opt expects key=value, got {p!r}")
        k, v = p.split("=", 1)
        k, v = k.strip(), v.strip()
        val: Any = v
        if v.lower() in ("true", "false"):
            val = v.lower() == "true"
        else:
            for conv in (int, float):
                try:
                    val = conv(v)
                    break
                except ValueError:
                    pass
        out[k] = val
    return out


def register(app: typer.Typer) -> None:
    from dynsurf.codec.registry import CODECS, DEFAULT_CODEC

    @app.command("train")
    def train(
        dataset: Path = typer.Argument(..., help="Dataset directory (from `dynsurf import`)."),
        output: Path = typer.Option(..., "-o", "--output", help="Model directory to write."),
        codec: str = typer.Option(
            DEFAULT_CODEC, "--codec", help=f"Codec: {', '.join(CODECS)}."
        ),
        latent: int = typer.Option(
            128, "--latent", help="Latent dimension, at least 1 (paper: 128)."
        ),
        minutes: float = typer.Option(
            None, "--minutes", help="Wall-clock training budget, more than 0."
        ),
        epochs: int = typer.Option(None, "--epochs", help="Epoch budget, at least 1."),
        val_fraction: float = typer.Option(
            0.2, "--val-fraction", help="Fraction of training frames sampled for validation, "
            "0 to below 1."
        ),
        holdout: list[str] = typer.Option(
            [], "--holdout", help="Keep this whole motion out of training (repeatable)."
        ),
        seed: int = typer.Option(
            0, "--seed", help="Random seed, 0 or more (training is deterministic)."
        ),
        resume: bool = typer.Option(
            False, "--resume", help="Continue from MODEL.checkpoint.pt of an earlier run."
        ),
        opt: list[str] = typer.Option(
            [], "--opt", help="Codec option key=value (repeatable), see docs/codecs.md."
        ),
        device: str = typer.Option("auto", "--device", help="auto | cpu | cuda"),
        batch_size: int = typer.Option(None, "--batch-size", help="Mini-batch size, at least 1."),
        threads: int = typer.Option(
            None, "--threads", help="CPU threads for torch (default: torch's choice; 1 is "
            "often fastest on a busy machine)."
        ),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing model."),
        keep_checkpoint: bool = typer.Option(
            False, "--keep-checkpoint", help="Keep MODEL.checkpoint.pt once the model is "
            "written (by default it is removed; an interrupted run always keeps it)."
        ),
        workers: int = typer.Option(
            None, "--workers", help="Run the fit's and the encoding's tasks on a local Dask "
            "cluster of N worker processes (needs the cluster extra: docs/cluster.md)."
        ),
        scheduler: str = typer.Option(
            None, "--scheduler", help="Run them on a running Dask scheduler (tcp://host:8786 "
            "or its scheduler file *.json); its workers must see the dataset at the same path."
        ),
        quiet: bool = quiet_option(),
    ) -> None:
        """Train a codec on a dataset and write a model (codec + latents of every frame)."""
        from dynsurf import metrics
        from dynsurf.cluster import where_tasks_run
        from dynsurf.codec.base import FitConfig
        from dynsurf.data.dataset import Dataset
        from dynsurf.model.train import TrainParams, train

        check_number("--latent", latent, low=1)
        check_number("--minutes", minutes, low=0, low_open=True)
        check_number("--epochs", epochs, low=1)
        check_number("--val-fraction", val_fraction, low=0)
        if not val_fraction < 1:
            raise InputError(f"--val-fraction must be below 1, got {val_fraction:g}")
        check_number("--seed", seed, low=0)
        check_number("--batch-size", batch_size, low=1)
        check_number("--threads", threads, low=1)
        params = TrainParams(
            codec=codec,
            fit=FitConfig(latent_dim=latent, epochs=epochs, minutes=minutes, seed=seed,
                          device=device, batch_size=batch_size, resume=resume,
                          options=parse_options(opt)),
            val_fraction=val_fraction, holdout=tuple(holdout), threads=threads,
            workers=workers, scheduler=scheduler, keep_checkpoint=keep_checkpoint,
        )
        params.check()
        ds = Dataset.open(dataset)
        scale, unit = metrics.error_scale(ds.meta.units)

        def fmt(e: float | None) -> str:
            return "-" if e is None else f"{e * scale:.2f} {unit}"

        def stale(path: Path) -> None:
            typer.echo(f"note: discarding checkpoint {path} from an earlier run; pass --resume "
                       "to continue it", err=True)

        with bars() as shown:
            task = shown.add(f"{codec}: starting")

            def started(runner: TaskRunner) -> None:
                if runner.workers > 1 or scheduler is not None:
                    info(f"tasks run on {where_tasks_run(runner)}")

            def progress(rec: dict[str, Any]) -> None:
                total = rec.get("epochs")
                task.update(
                    completed=rec.get("epoch", 0), total=total,
                    description=f"{codec}: train {fmt(rec.get('train_error'))}  "
                    f"val {fmt(rec.get('val_error'))}  epoch",
                )

            result = train(ds, output, params, overwrite=overwrite, progress=progress,
                           on_tasks=shown.counter(), on_stale=stale, on_runner=started)
        if result is None:  # under torchrun rank 0 wrote the model and reports it
            return
        r = result
        info(
            f"wrote {r.path}: {r.codec} latent {r.latent_dim}, decoder "
            f"{r.decoder_bytes / 1e6:.2f} MB, latents {r.latent_bytes / 1e6:.3f} MB, "
            f"{r.epochs} epochs in {r.elapsed_s:.1f} s, best val {fmt(r.best_val_error)}"
            + ("  (interrupted: the best weights so far)" if r.interrupted else "")
        )
        if r.interrupted:  # said even under --quiet: the run did not finish
            if r.checkpoint is not None:
                more = (f"its checkpoint {r.checkpoint} is kept: run the same command with "
                        "--resume to continue the training")
            else:
                more = "it left no checkpoint to resume from"
            typer.echo(f"training interrupted: {r.path} holds the best model so far; {more}",
                       err=True)
            raise typer.Exit(130)
