"""`dynsurf info PATH [--json]`: summarise any dynsurf artifact."""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from dynsurf.artifacts import ARTIFACTS
from dynsurf.identity import KINDS, ArtifactKind, identify

# artifact kind -> "module:function" returning the info dict (dynsurf.artifacts)
DESCRIBERS: dict[ArtifactKind, str] = {k: a.describer for k, a in ARTIFACTS.items()}


def describe(path: Path) -> dict[str, Any]:
    """Info dict of the artifact at `path`, whichever kind it is."""
    mod, fn = DESCRIBERS[identify(path, KINDS)].split(":")
    describer: Callable[[Path], dict[str, Any]] = getattr(importlib.import_module(mod), fn)
    return describer(path)


def _print_human(d: dict[str, Any], indent: int = 0) -> None:
    pad = "  " * indent
    for k, v in d.items():
        if isinstance(v, dict):
            typer.echo(f"{pad}{k}:")
            _print_human(v, indent + 1)
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            typer.echo(f"{pad}{k}:")
            for item in v:
                typer.echo(f"{pad}  - " + ", ".join(f"{a}={b}" for a, b in item.items()))
        else:
            if isinstance(v, float):
                v = f"{v:.6g}"
            elif isinstance(v, list) and v and isinstance(v[0], float):
                v = "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
            typer.echo(f"{pad}{k}: {v}")


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"


def _print_dataset(d: dict[str, Any]) -> None:
    """A dataset in a few lines: what it is, how big, what to check (warnings)."""
    u = d["units"]

    def box(v: list[float]) -> str:
        return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"

    seqs = d["sequences"]
    lines = [
        f"dataset {d['name']}  ({d['path']})",
        f"  format      dynsurf.dataset v{d['format_version']}, topology {d['topology_hash']}",
        f"  mesh        {d['vertices']} vertices, {d['faces']} faces",
        f"  frames      {d['frames']} in {len(seqs)} motion(s), {d['fps']:g} fps, "
        f"{d['seconds']:.2f} s",
        f"  space       units {u}, up axis {d['up_axis']}",
        f"  bbox        {box(d['bbox_min'])} .. {box(d['bbox_max'])} {u} "
        f"(diagonal {d['bbox_diagonal']:.4g} {u})",
        f"  on disk     {_size(d['size_bytes'])}",
        "  motions",
    ]
    w = max([4, *(len(s["name"]) for s in seqs)])
    lines.append(f"    {'name':<{w}}  {'frames':>6}  {'offset':>6}  {'seconds':>7}  root      "
                 "source")
    for s in seqs:
        lines.append(f"    {s['name']:<{w}}  {s['frames']:>6}  {s['offset']:>6}  "
                     f"{s['seconds']:>7.2f}  {s['root']:<8}  {s['source']}")
    lines.append(f"  warnings    {len(d['warnings']) or 'none'}")
    lines.extend(f"    - {x}" for x in d["warnings"])
    typer.echo("\n".join(lines))


def _print_rig(d: dict[str, Any]) -> None:
    """A rig: the joint tree drawn by indentation (labels beside), motions, corrective."""
    figs = d.get("figures") or {}
    cor = d.get("corrective")
    lines = [
        f"rig {Path(d['path']).name}  ({d['path']})",
        f"  format      dynsurf.rig v{d['format_version']}, topology {d['topology_hash']}",
        f"  skeleton    {d['joints']} joints, {d['humanoid_labels']} humanoid labels, "
        f"{d['vertices']} vertices, <= {d['influences']} influences each",
        "  corrective  " + ("none (skinning alone)" if cor is None else
                            f"{cor['kind']}, {cor['components']} shapes, "
                            f"{_size(cor['bytes'])}"),
    ]
    for key, what in (("skinning_mean_pct", "skinning"), ("pose_surface_mean_pct",
                                                           "pose->surf")):
        if isinstance(figs.get(key), int | float):
            mx = figs.get(key.replace("mean", "max"))
            lines.append(f"  {what:<11} mean {figs[key]:.3g} %, max "
                         f"{mx if mx is None else f'{mx:.3g}'} % of the diagonal (captured "
                         "frames)")
    lines.append(f"  motions     {len(d['motions'])}, {d['fps']:g} fps")
    lines.extend(f"    {m['name']}  {m['frames']} frames" for m in d["motions"])
    lines.append("  joints")
    for j in d["hierarchy"]:
        lab = f"  [{j['label']}]" if j["label"] else ""
        lines.append(f"    {'  ' * j['depth']}{j['joint']}{lab}")
    typer.echo("\n".join(lines))


# "kind" of an info dict -> human printer; kinds without one get the generic listing
PRINTERS = {"dataset": _print_dataset, "rig": _print_rig}


def register(app: typer.Typer) -> None:
    @app.command("info")
    def info(
        path: Path = typer.Argument(..., help="A dataset, model, graph, character bundle or rig."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    ) -> None:
        """Summarise a dataset, model, graph, character bundle or rig (schema: docs/formats.md)."""
        d = describe(path)
        if as_json:
            typer.echo(json.dumps(d, indent=2))
        else:
            PRINTERS.get(d.get("kind", ""), _print_human)(d)
