"""`dynsurf train DATASET -o MODEL`: fit a codec and encode every frame."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import typer

from dynsurf.commands._options import check_number
from dynsurf.errors import InputError
from dynsurf.progress import bars, info, quiet_option, secondary_rank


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
    from dynsurf.codec.registry import CODECS, DEFAULT_CODEC, get_codec_class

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
        from dynsurf.cluster import check_runner_args, open_runner, usable_cores, where_tasks_run
        from dynsurf.codec.base import FitConfig, resume_checkpoint
        from dynsurf.data.dataset import Dataset
        from dynsurf.model.train import default_checkpoint, stale_checkpoint, train_model

        check_number("--latent", latent, low=1)
        check_number("--minutes", minutes, low=0, low_open=True)
        check_number("--epochs", epochs, low=1)
        check_number("--val-fraction", val_fraction, low=0)
        if not val_fraction < 1:
            raise InputError(f"--val-fraction must be below 1, got {val_fraction:g}")
        check_number("--seed", seed, low=0)
        check_number("--batch-size", batch_size, low=1)
        check_number("--threads", threads, low=1)
        if threads is not None and threads > max(2, usable_cores()):
            raise InputError(f"--threads {threads}: this machine has {usable_cores()} core(s); "
                             f"give --threads {max(2, usable_cores())} or fewer")
        check_runner_args(workers, scheduler)
        if ((workers is not None and workers > 1) or scheduler is not None) and \
                get_codec_class(codec).data_parallel:
            raise InputError(f"--workers and --scheduler spread the dynsurf codec's fit; the "
                             f"{codec} codec trains on several processes or GPUs under torchrun "
                             "instead: torchrun --standalone --nproc-per-node N -m dynsurf.cli "
                             "train ... (docs/codecs.md)")
        if threads is not None:
            import torch

            torch.set_num_threads(threads)
        if device not in ("auto", "cpu", "cuda"):
            raise InputError(f"--device must be auto, cpu or cuda, got {device!r}")
        ds = Dataset.open(dataset)
        scale, unit = metrics.error_scale(ds.meta.units)
        cfg = FitConfig(
            latent_dim=latent, epochs=epochs, minutes=minutes, seed=seed, device=device,
            batch_size=batch_size, checkpoint=default_checkpoint(output), resume=resume,
            options=parse_options(opt),
        )
        if resume:
            resume_checkpoint(cfg)
        stale = stale_checkpoint(output, cfg)
        if stale is not None and (overwrite or not output.exists()) and not secondary_rank():
            typer.echo(f"note: discarding checkpoint {stale} from an earlier run; pass --resume "
                       "to continue it", err=True)

        def fmt(e: float | None) -> str:
            return "-" if e is None else f"{e * scale:.2f} {unit}"

        with (bars() as shown,
              open_runner(workers=workers, scheduler=scheduler,
                          on_tasks=shown.counter()) as runner):
            if runner.workers > 1 or scheduler is not None:
                info(f"tasks run on {where_tasks_run(runner)}")
            cfg = dataclasses.replace(cfg, runner=runner)
            task = shown.add(f"{codec}: starting")

            def progress(rec: dict[str, Any]) -> None:
                total = rec.get("epochs")
                task.update(
                    completed=rec.get("epoch", 0), total=total,
                    description=f"{codec}: train {fmt(rec.get('train_error'))}  "
                    f"val {fmt(rec.get('val_error'))}  epoch",
                )

            path = train_model(
                ds, output, codec_name=codec, config=cfg, val_fraction=val_fraction,
                holdout=holdout, overwrite=overwrite, progress=progress,
                keep_checkpoint=keep_checkpoint,
            )
        if secondary_rank():  # under torchrun rank 0 wrote the model and reports it
            return
        from dynsurf.model.store import describe

        d = describe(path)
        t = d["training"]
        # codecs record a Ctrl-C as `stopped: interrupted` (older models: `interrupted`)
        interrupted = t.get("stopped") == "interrupted" or bool(t.get("interrupted"))
        info(
            f"wrote {path}: {d['codec']} latent {d['latent_dim']}, decoder "
            f"{d['sizes'].get('decoder_bytes', 0) / 1e6:.2f} MB, latents "
            f"{d['sizes'].get('latent_bytes', 0) / 1e6:.3f} MB, {t.get('epochs')} epochs in "
            f"{float(t.get('elapsed_s') or 0):.1f} s, best val {fmt(t.get('best_val_error'))}"
            + ("  (interrupted: the best weights so far)" if interrupted else "")
        )
        if interrupted:  # said even under --quiet: the run did not finish
            ck = Path(cfg.checkpoint) if cfg.checkpoint is not None else None
            if ck is not None and ck.is_file():
                more = (f"its checkpoint {ck} is kept: run the same command with --resume to "
                        "continue the training")
            else:
                more = "it left no checkpoint to resume from"
            typer.echo(f"training interrupted: {path} holds the best model so far; {more}",
                       err=True)
            raise typer.Exit(130)
