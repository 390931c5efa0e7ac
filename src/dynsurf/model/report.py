"""`dynsurf eval --report DIR`: a Markdown page with the figures and pictures of an evaluation.

Pictures (matplotlib, headless Agg): per-vertex error heat maps on a seen and an unseen frame
(the paper's Fig 9), a latent interpolation strip (Fig 7), and, given a sweep JSON, the
latent-size table (Table 1). Meshes are drawn as projected triangles, depth-sorted
(painter's algorithm) and Lambert-shaded, viewed along the horizontal axis facing the up axis."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dynsurf.atomic import atomic_dir, atomic_file, folder_kind
from dynsurf.data.dataset import Dataset
from dynsurf.errors import InputError
from dynsurf.model.store import Model

if TYPE_CHECKING:  # matplotlib is imported only when a report is drawn
    from matplotlib.axes import Axes
    from matplotlib.cm import ScalarMappable

# (screen x, screen y, depth towards the viewer) axes for each up axis
_VIEW = {"y": (0, 1, 2), "z": (0, 2, 1), "x": (1, 0, 2)}


def draw_mesh(ax: Axes, vertices: np.ndarray, faces: np.ndarray, up_axis: str = "y",
              values: np.ndarray | None = None, cmap: str = "inferno", vmax: float | None = None,
              offset: float = 0.0) -> ScalarMappable | None:
    """Draw a mesh, `vertices` `(N, 3)` and `faces` `(F, 3)`, into `ax`; `values` `(N,)` colour
    it, else grey. Returns the mappable of the colours (None when grey)."""
    import matplotlib as mpl
    from matplotlib.collections import PolyCollection

    sx, sy, sz = _VIEW.get(up_axis, _VIEW["y"])
    v = np.asarray(vertices, np.float64)
    tri = v[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-30
    shade = 0.35 + 0.65 * np.abs(n[:, sz])
    order = np.argsort(tri[:, :, sz].mean(axis=1))
    poly = np.stack([tri[:, :, sx] + offset, tri[:, :, sy]], axis=-1)[order]
    norm = None
    if values is None:
        colours = np.repeat(shade[order, None], 3, axis=1) * np.array([0.8, 0.82, 0.86])
        colours = np.concatenate([colours, np.ones((len(colours), 1))], axis=1)
    else:
        fv = np.asarray(values, np.float64)[faces].mean(axis=1)
        norm = mpl.colors.Normalize(0.0, vmax if vmax else float(fv.max()) or 1.0)
        colours = mpl.colormaps[cmap](norm(fv))
        colours[:, :3] *= (0.55 + 0.45 * shade)[:, None]
        colours = colours[order]
    # matplotlib's stubs want a Sequence; an (F, 3, 2) array is what takes its fast path
    ax.add_collection(PolyCollection(poly, facecolors=colours,  # type: ignore[arg-type]
                                     edgecolors="none"))
    ax.set_aspect("equal")
    ax.axis("off")
    ax.autoscale_view()
    return None if norm is None else mpl.cm.ScalarMappable(norm=norm, cmap=cmap)


def _pick_frames(model: Model, dataset: Dataset) -> tuple[tuple[str, int], tuple[str, int] | None]:
    """A seen (training) frame and an unseen (validation, else held-out) frame."""
    split = model.split
    seen, unseen = None, None
    for name in dataset.motion_names:
        T = dataset.motion_meta(name).frames
        if name in split.get("holdout", []) or name not in model.latents:
            unseen = unseen or (name, T // 2)
            continue
        val = split.get("validation", {}).get(name, [])
        train = sorted(set(range(T)) - set(val))
        if seen is None and train:
            seen = (name, train[len(train) // 2])
        if val and (unseen is None or unseen[0] in split.get("holdout", [])):
            unseen = (name, val[len(val) // 2])
    if seen is None:
        seen = (dataset.motion_names[0], 0)
    return seen, unseen


def _reconstruct(model: Model, dataset: Dataset, name: str, t: int):
    orig = np.asarray(dataset.motion(name).vertices[t], np.float32)
    z = model.latents[name][t] if name in model.latents else model.codec.encode(orig)
    return orig, model.codec.decode(z)


def heatmap_figure(model: Model, dataset: Dataset, path: Path, scale: float, unit: str) -> dict:
    import matplotlib.pyplot as plt

    seen, unseen = _pick_frames(model, dataset)
    picks = [("seen (training)", seen)] + ([("unseen", unseen)] if unseen else [])
    errs = []
    for _, (name, t) in picks:
        orig, rec = _reconstruct(model, dataset, name, t)
        errs.append((orig, rec, np.linalg.norm(rec - orig, axis=1) * scale))
    vmax = float(max(np.percentile(e, 99) for _, _, e in errs)) or 1.0
    fig, axes = plt.subplots(1, len(picks), figsize=(4.5 * len(picks), 6), squeeze=False)
    mappable = None
    for ax, (label, (name, t)), (_, rec, e) in zip(axes[0], picks, errs, strict=True):
        mappable = draw_mesh(ax, rec, dataset.faces, dataset.meta.up_axis, e, vmax=vmax)
        ax.set_title(f"{label}: {name} frame {t}\nmean {e.mean():.3g} {unit}, max {e.max():.3g}")
    if mappable is not None:  # always: every picture is coloured by its errors
        fig.colorbar(mappable, ax=axes[0].tolist(), shrink=0.7, label=f"vertex error [{unit}]")
    with atomic_file(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return {"seen": list(seen), "unseen": None if unseen is None else list(unseen)}


def interpolation_figure(model: Model, dataset: Dataset, path: Path, steps: int = 7) -> dict:
    """The codec's blend (`decode_mix`: bone space for the default codec, (1 − α)·z_a + α·z_b
    for the linear and neural ones) of two distant frames (different motions if possible)."""
    import matplotlib.pyplot as plt

    names = [n for n in dataset.motion_names if n in model.latents]
    if not names:
        names = dataset.motion_names
    a = (names[0], 0)
    b = (names[1], model.latents[names[1]].shape[0] // 2) if len(names) > 1 else (
        names[0], dataset.motion_meta(names[0]).frames // 2)
    za = _latent(model, dataset, *a)
    zb = _latent(model, dataset, *b)
    alphas = np.linspace(0.0, 1.0, steps)
    frames = model.codec.decode_mix(np.stack([np.stack([za, zb])] * steps),
                                    np.stack([1.0 - alphas, alphas], axis=1))
    sx = _VIEW.get(dataset.meta.up_axis, _VIEW["y"])[0]
    width = float(np.ptp(frames[..., sx])) * 1.15
    fig, ax = plt.subplots(figsize=(2.0 * steps, 4))
    for i, (s, f) in enumerate(zip(alphas, frames, strict=True)):
        draw_mesh(ax, f - f.mean(axis=0), dataset.faces, dataset.meta.up_axis, offset=i * width)
        ax.text(i * width, float(frames[..., _VIEW.get(dataset.meta.up_axis, _VIEW["y"])[1]].min())
                - 0.05 * width, f"α={s:.2f}", ha="center", va="top")
    ax.set_title(f"interpolation {a[0]}[{a[1]}] → {b[0]}[{b[1]}] ({model.codec.name} blend)")
    with atomic_file(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return {"from": list(a), "to": list(b), "steps": steps}


def _latent(model: Model, dataset: Dataset, name: str, t: int) -> np.ndarray:
    if name in model.latents:
        return model.latents[name][t]
    return model.codec.encode(np.asarray(dataset.motion(name).vertices[t], np.float32))


def _fmt(v: Any, scale: float = 1.0) -> str:
    return "–" if v is None else f"{v * scale:.3g}"


def sweep_table(sweep_json: Path) -> str:
    """Markdown table of a latent-size sweep (rows of benchmarks/compression.py's JSON)."""
    try:
        rows = json.loads(Path(sweep_json).read_text())["rows"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise InputError(f"not a sweep JSON (expected an object with 'rows'): {e}",
                         path=sweep_json) from e
    out = ["| dataset | codec | latent | ratio vs raw | mean % diag (all) | "
           "mean % diag (validation) | max % diag (all) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.get('dataset')} | {r.get('codec')} | {r.get('latent_dim')} | "
                   f"{_fmt(r.get('ratio_raw'))} | {_fmt(r.get('mean_pct_all'))} | "
                   f"{_fmt(r.get('mean_pct_validation'))} | {_fmt(r.get('max_pct_all'))} |")
    return "\n".join(out)


#: what a report may replace: a folder holding only a report's files (or an empty one)
REPORT_KIND = folder_kind("evaluation report folder",
                          r"report\.md|heatmap\.png|interpolation\.png|results\.json")


def write_report(model: Model, dataset: Dataset, results: dict[str, Any], out: str | Path,
                 *, sweep_json: Path | None = None, overwrite: bool = True) -> Path:
    """Write DIR/report.md, DIR/heatmap.png, DIR/interpolation.png (DIR replaced atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    from dynsurf.metrics import error_scale

    scale, unit = error_scale(dataset.meta.units)
    out = Path(out)
    with atomic_dir(out, overwrite=overwrite, kind=REPORT_KIND) as tmp:
        picks = heatmap_figure(model, dataset, tmp / "heatmap.png", scale, unit)
        interp = interpolation_figure(model, dataset, tmp / "interpolation.png")
        z = results["sizes"]
        lines = [
            f"# Evaluation: {results['codec']} (latent {results['latent_dim']})",
            "",
            f"Model `{results['model']}` on dataset `{results['dataset']}`. Errors in {unit}; "
            "% = percent of each motion's bounding-box diagonal (captured vertices, all "
            "frames). Hausdorff = one-sided, reconstructed vertices to the captured surface, "
            f"on up to {results['settings']['hausdorff_frames']} frames per split.",
            "",
            f"| motion | split | frames | mean [{unit}] | mean % | max % | Hausdorff [{unit}] "
            "| Hausdorff % | KG |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        rows = list(results["sequences"].items()) + [("**overall**", results["overall"])]
        for name, entry in rows:
            for split in ("all", "train", "validation", "holdout"):
                s = entry.get(split)
                if s:
                    lines.append(
                        f"| {name} | {split} | {s['frames']} | {_fmt(s['mean_error'], scale)} | "
                        f"{_fmt(s['mean_error_pct_diag'])} | {_fmt(s['max_error_pct_diag'])} | "
                        f"{_fmt(s['hausdorff'], scale)} | {_fmt(s['hausdorff_pct_diag'])} | "
                        f"{_fmt(s['kg'])} |")
        lines += [
            "",
            "## Sizes",
            "",
            "| raw float32 | OBJ text | decoder | latents | roots | total | ratio vs raw "
            "| ratio vs OBJ | bits / vertex / frame |",
            "|---|---|---|---|---|---|---|---|---|",
            f"| {z['raw_float32_bytes'] / 1e6:.2f} MB | {z['obj_bytes'] / 1e6:.1f} MB | "
            f"{z['decoder_bytes'] / 1e6:.3f} MB | {z['latent_bytes'] / 1e6:.3f} MB | "
            f"{z['root_bytes'] / 1e6:.3f} MB | {z['total_bytes'] / 1e6:.3f} MB | "
            f"{z['ratio_raw']:.1f}:1 | {z['ratio_obj']:.1f}:1 | {_fmt(z.get('bpvf'))} |",
            "",
            "## Error heat map (cf. paper Fig 9)",
            "",
            f"Seen frame {picks['seen']}, unseen frame {picks['unseen']}.",
            "",
            "![heat map](heatmap.png)",
            "",
            "## Latent interpolation (cf. paper Fig 7)",
            "",
            f"From {interp['from']} to {interp['to']} in {interp['steps']} steps.",
            "",
            "![interpolation](interpolation.png)",
        ]
        it = results.get("interpolation")
        if it:
            lines += [
                "",
                f"Midpoint test ({it['pairs']} pairs): decoding the latent midpoint of frames t "
                f"and t+2 gives frame t+1 to {_fmt(it['mean_error'], scale)} {unit} "
                f"({_fmt(it['mean_error_pct_diag'])} % diag); its own reconstruction is "
                f"{_fmt(it['reconstruction_mean_error'], scale)} {unit}, linear vertex "
                f"interpolation {_fmt(it['vertex_lerp_mean_error'], scale)} {unit}.",
            ]
        if sweep_json is not None:
            lines += ["", "## Latent size sweep (cf. paper Table 1)", "", sweep_table(sweep_json)]
        (tmp / "report.md").write_text("\n".join(lines) + "\n")
        with atomic_file(tmp / "results.json", "w") as fh:
            json.dump(results, fh, indent=2)
    return out / "report.md"
