"""`dynsurf eval MODEL DATASET`: reconstruction error, Hausdorff, KG, sizes, interpolation."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import typer

from dynsurf.progress import bar, info, is_quiet, quiet_option


def _to_stderr(message: str) -> None:
    """An info line while stdout carries the JSON (silenced by --quiet too)."""
    if not is_quiet():
        typer.echo(message, err=True)


def _fmt(v: Any, scale: float = 1.0, digits: int = 3) -> str:
    return "-" if v is None else f"{v * scale:.{digits}g}"


def print_summary(r: dict[str, Any], *, stderr: bool = False) -> None:
    from rich.table import Table

    from dynsurf.metrics import error_scale
    from dynsurf.progress import console

    scale, unit = error_scale(r.get("units", "m"))
    t = Table(title=f"{r['codec']} (latent {r['latent_dim']}) on {r['dataset']}")
    for col in ("motion", "split", "frames", f"mean {unit}", "mean %", "max %",
                f"Haus. {unit}", "Haus. %", "KG"):
        t.add_column(col, justify="right" if col not in ("motion", "split") else "left")
    t.caption = "% = percent of the motion's bounding-box diagonal; Haus. = one-sided Hausdorff"
    rows = [(n, e) for n, e in r["sequences"].items()] + [("(overall)", r["overall"])]
    for name, entry in rows:
        for split in ("all", "train", "validation", "holdout"):
            s = entry.get(split)
            if not s:
                continue
            t.add_row(name, split, str(s["frames"]), _fmt(s["mean_error"], scale),
                      _fmt(s["mean_error_pct_diag"]), _fmt(s["max_error_pct_diag"]),
                      _fmt(s["hausdorff"], scale), _fmt(s["hausdorff_pct_diag"]), _fmt(s["kg"]))
    con = console(stderr=stderr)
    con.print(t)
    z = r["sizes"]
    con.print(
        f"sizes: raw float32 {z['raw_float32_bytes'] / 1e6:.2f} MB, OBJ {z['obj_bytes'] / 1e6:.1f}"
        f" MB; model {z['total_bytes'] / 1e6:.3f} MB (decoder {z['decoder_bytes'] / 1e6:.3f}, "
        f"latents {z['latent_bytes'] / 1e6:.3f}, roots {z['root_bytes'] / 1e6:.3f}) -> "
        f"{z['ratio_raw']:.1f}:1 vs raw, {z['ratio_obj']:.1f}:1 vs OBJ"
        + (f", {z['bpvf']:.3g} bits per vertex per frame" if "bpvf" in z else "")
    )
    it = r.get("interpolation")
    if it:
        con.print(
            f"interpolation (latent midpoint of t, t+2 vs t+1, {it['pairs']} pairs): "
            f"{_fmt(it['mean_error'], scale)} {unit} ({_fmt(it['mean_error_pct_diag'])} % diag); "
            f"own reconstruction {_fmt(it['reconstruction_mean_error'], scale)} {unit}, "
            f"vertex lerp {_fmt(it['vertex_lerp_mean_error'], scale)} {unit}"
        )
        gaps = it.get("gaps") or {}
        if it.get("far_edge_deviation_pct") is not None or gaps:
            cells = ", ".join(
                f"t+{k}: {_fmt(g['mean_error_pct_diag'])} % (vertex lerp "
                f"{_fmt(g['vertex_lerp_mean_error_pct_diag'])} %)" for k, g in gaps.items())
            con.print(
                f"blends (codec's decode_mix): far-pair edge deviation "
                f"{_fmt(it.get('far_edge_deviation_pct'), digits=2)} %; half-way of t and "
                f"t+k vs t+k/2, % diag: {cells}"
            )


def register(app: typer.Typer) -> None:
    @app.command("eval")
    def eval_(
        model: Path = typer.Argument(..., help="Model directory (from `dynsurf train`)."),
        dataset: Path = typer.Argument(..., help="Dataset directory of the same topology."),
        report: Path = typer.Option(None, "--report", help="Write a Markdown report here."),
        json_path: Path = typer.Option(
            None, "--json", help="Write the figures as JSON (- for stdout; the table then goes "
            "to stderr)."),
        hausdorff_frames: int = typer.Option(
            8, "--hausdorff-frames", help="Frames per split measured with Hausdorff, 0 or more."
        ),
        sweep_json: Path = typer.Option(
            None, "--sweep-json", help="Latent-size sweep (benchmarks/compression JSON) "
            "to tabulate in the report (Table 1)."
        ),
        quiet: bool = quiet_option(),
    ) -> None:
        """Evaluate a model against a dataset (figures schema: docs/codecs.md)."""
        from dynsurf.model.eval_job import EvalOptions, evaluate_to_files

        to_stdout = json_path is not None and str(json_path) == "-"
        options = EvalOptions(hausdorff_frames=hausdorff_frames,
                              json_path=None if to_stdout else json_path, report=report,
                              sweep_json=sweep_json)
        with bar("evaluating") as task:

            def progress(done: int, total: int, name: str) -> None:
                task.update(completed=done, total=total, description=f"evaluated {name}")

            res = evaluate_to_files(model, dataset, options, progress=progress)
        r = res.figures
        if not is_quiet():
            print_summary(r, stderr=to_stdout)
        if to_stdout:
            sys.stdout.write(json.dumps(r, indent=2) + "\n")
            sys.stdout.flush()
        elif res.json_path is not None:
            info(f"wrote {res.json_path}")
        if res.report_file is not None:
            (_to_stderr if to_stdout else info)(f"wrote {res.report_file}")
