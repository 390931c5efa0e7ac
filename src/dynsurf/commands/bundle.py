"""`dynsurf bundle MODEL GRAPH [--rig RIG] -o CHARACTER`: package the deployable character."""

from __future__ import annotations

from pathlib import Path

import typer

from dynsurf.progress import info, quiet_option


def register(app: typer.Typer) -> None:
    @app.command("bundle")
    def bundle(
        model: Path = typer.Argument(..., help="Model directory (from `dynsurf train`)."),
        graph: Path = typer.Argument(..., help="Motion graph built from that model."),
        output: Path = typer.Option(..., "-o", "--output", help="Character directory to write."),
        rig: Path = typer.Option(None, "--rig", help="A rig fitted to that model (`dynsurf "
                                 "rig`), shipped inside the character."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing bundle."),
        quiet: bool = quiet_option(),
    ) -> None:
        """Bundle decoder, latents, faces, root paths, graph (and a rig) into one character
        directory."""
        from dynsurf.bundle import make_bundle

        r = make_bundle(model, graph, output, overwrite=overwrite, rig=rig)
        mb = 1e6
        info(
            f"wrote {r.path}: {len(r.motions)} motions, {r.frames} frames, "
            f"{r.total_bytes / mb:.2f} MB (decoder {r.decoder_bytes / mb:.2f}, latents "
            f"{r.latent_bytes / mb:.3f}, graph {r.graph_bytes / mb:.3f}, faces "
            f"{r.faces_bytes / mb:.3f}, roots {r.root_bytes / mb:.3f} MB"
            + (f", rig {r.rig_bytes / mb:.3f} MB" if r.rig_bytes else "") + ")"
            + (f"; the codec also needs its encoder file to load ({r.encoder_bytes / mb:.2f}"
               " MB, not counted as decoder)" if r.encoder_bytes else "")
        )
