"""glTF export: bytes and exactness of each representation, and how an engine's interpolation
and cross-fade (per-node TRS lerp/slerp, as three.js's AnimationMixer does) compare with the
Player's latent interpolation / blend.

    .venv/bin/python benchmarks/export_glb.py [--datasets samba,pdance,chickenCrossing,sample]
        [--codecs dynsurf,pca] [--rebuild]

Each capture in ../shared/data becomes a one-sequence dataset (25 fps, as
benchmarks/compression.py); `sample` is the built-in full-resolution sample (13.7k vertices,
walk/run/jump/dance_a). A character is trained with the default settings of `dynsurf train`
(latent <= 128, the codec's own stopping rule), graphed and bundled once and cached under
benchmarks/results/cache/. Every representation is exported; the keyframe error is measured
by the tests' independent glTF evaluator (tests/deploy/gltf_reference.py) on every keyframe of
every clip, in % of the bounding-box diagonal. Prints a table, writes
benchmarks/results/export_glb.json."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHARED = ROOT.parent / "shared" / "data"
RESULTS = ROOT / "benchmarks" / "results"
CACHE = RESULTS / "cache"

#: label -> export_gltf keyword arguments, per codec
VARIANTS = {
    "dynsurf": {"skin": {"representation": "skin"},
                "morph-f32": {"representation": "morph"},
                "morph-i16": {"representation": "morph", "targets": "int16"},
                "morph-i8": {"representation": "morph", "targets": "int8"}},
    "pca": {"morph-f32": {"representation": "morph"},
            "morph-i16": {"representation": "morph", "targets": "int16"},
            "morph-i8": {"representation": "morph", "targets": "int8"}},
}


def dataset(name: str):
    from dynsurf.data.centre import centre
    from dynsurf.data.dataset import Dataset

    path = CACHE / (f"glb-{name}.dataset" if name != "sample" else "sample-full.dataset")
    if path.exists():
        return Dataset.open(path)
    CACHE.mkdir(parents=True, exist_ok=True)
    if name == "sample":
        from dynsurf.data.sample.generate import build_sample

        build_sample(path, resolution="full", overwrite=True)
        return Dataset.open(path)
    with np.load(SHARED / f"{name}.npz") as z:
        v, f = z["vertices"].astype(np.float32), z["faces"].astype(np.int32)
    units = "m" if name != "chickenCrossing" else "units"
    with Dataset.build(path, f, v.shape[1], fps=25.0, units=units, name=name) as ds:
        c, r = centre(v)
        ds.append_motion(name, c, r)
    return Dataset.open(path)


def character(name: str, codec: str, rebuild: bool) -> tuple[Path, float]:
    """The cached character (default training settings) and its build time (0 when cached)."""
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    char = CACHE / f"glb-{name}-{codec}.character"
    if char.exists() and not rebuild:
        return char, 0.0
    t0 = time.perf_counter()
    ds = dataset(name)
    model = CACHE / f"glb-{name}-{codec}.model"
    train_model(ds, model, codec_name=codec, config=FitConfig(latent_dim=128, seed=0),
                overwrite=True)
    graph = CACHE / f"glb-{name}-{codec}.graph"
    save_graph(build_graph(open_input(model)).graph, graph, overwrite=True)
    build_bundle(model, graph, char, overwrite=True)
    return char, time.perf_counter() - t0


# ---------------------------------------------------------------------------- engine maths
def _slerp(q0: np.ndarray, q1: np.ndarray, a: float | np.ndarray) -> np.ndarray:
    """Row-wise shortest-path slerp (K, 4), as three.js's Quaternion.slerpFlat."""
    a = np.broadcast_to(np.asarray(a, np.float64), q0.shape[:1])
    d = np.sum(q0 * q1, -1)
    q1 = np.where(d[:, None] < 0, -q1, q1)
    th = np.arccos(np.clip(np.abs(d), -1.0, 1.0))
    sn = np.sin(th)
    ok = sn > 1e-9
    w0 = np.where(ok, np.sin((1 - a) * th) / np.where(ok, sn, 1), 1 - a)
    w1 = np.where(ok, np.sin(a * th) / np.where(ok, sn, 1), a)
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _trs_mix(trs, i: int, trs2, j: int, a: float):
    """Per-node TRS of frame i of one clip mixed with frame j of another by weight a."""
    from dynsurf.deploy.gltf_trs import ClipTRS

    return ClipTRS(
        ((1 - a) * trs.parent_t[i] + a * trs2.parent_t[j])[None],
        _slerp(trs.parent_q[i], trs2.parent_q[j], a)[None],
        ((1 - a) * trs.parent_s[i] + a * trs2.parent_s[j])[None],
        _slerp(trs.child_q[i], trs2.child_q[j], a)[None],
    )


def engine_vs_latent(char, structure) -> dict[str, float | int | None]:
    """Max / median vertex error (% of diagonal, centred shapes) of the engine's TRS
    interpolation at half frames and of its cross-fade at every loop/transition blend frame,
    against the Player's latent interpolation / blend. Skin only (morph weights blend exactly
    as latents do: linear)."""
    from dynsurf.deploy.gltf_trs import compose, decompose_clip
    from dynsurf.synth.blend import plan_edge

    z_all = char.all_latents().astype(np.float64)
    trs = {m: decompose_clip(structure.bones(char.latents[m]), structure.x0)
           for m in char.motions}
    node_clip = []
    for m in char.motions:
        node_clip += [(m, k) for k in range(char.frames(m))]
    dec = structure.decode(z_all[:: max(1, len(z_all) // 64)])
    diag = float(np.linalg.norm(dec.reshape(-1, 3).max(0) - dec.reshape(-1, 3).min(0)))
    interp = []
    for m in char.motions:
        z = char.latents[m].astype(np.float64)
        for t in range(0, len(z) - 1, max(1, (len(z) - 1) // 40)):
            eng = structure.skin(compose(_trs_mix(trs[m], t, trs[m], t + 1, 0.5)))[0]
            ref = structure.decode((z[t] + z[t + 1])[None] / 2)[0]
            interp.append(float(np.abs(eng - ref).max()) / diag)
    fade = []
    g = char.graph
    blends = [e for e in range(len(g.edges)) if int(g.edges.kind[e]) != 0
              and int(g.edges.c_l[e]) > 2]
    for e in blends[:: max(1, len(blends) // 12)]:
        plan = plan_edge(g.edge(e))
        for s, tg, a in zip(plan.source, plan.target, plan.weight, strict=True):
            (ms, ks), (mt, kt) = node_clip[int(s)], node_clip[int(tg)]
            eng = structure.skin(compose(_trs_mix(trs[ms], ks, trs[mt], kt, float(a))))[0]
            zb = (1 - a) * z_all[int(s)] + a * z_all[int(tg)]
            ref = structure.decode(zb[None])[0]
            fade.append(float(np.abs(eng - ref).max()) / diag)
    pct = lambda xs, f: None if not xs else round(100 * float(f(xs)), 4)  # noqa: E731
    return {"interp_max_pct": pct(interp, np.max), "interp_median_pct": pct(interp, np.median),
            "crossfade_max_pct": pct(fade, np.max), "crossfade_median_pct": pct(fade, np.median),
            "crossfade_edges": len(blends[:: max(1, len(blends) // 12)]) if blends else 0}


def keyframe_error(char, path: Path) -> float:
    """Max over every keyframe of every clip, % of the diagonal (glTF space)."""
    from tests.deploy.gltf_reference import Gltf
    from tests.deploy.test_glb import diagonal, expected_frames

    g = Gltf(path)
    worst = 0.0
    for ai, m in enumerate(char.motions):
        exp = expected_frames(char, m)
        diag = diagonal(exp)
        for k in range(len(exp)):
            worst = max(worst, float(np.abs(g.vertices(ai, k) - exp[k]).max()) / diag)
    return 100 * worst


def run(name: str, codec: str, rebuild: bool, work: Path) -> list[dict]:
    from dynsurf.bundle import load_character
    from dynsurf.codec.structure import SkinStructure, decoder_structure
    from dynsurf.deploy.glb import export_gltf

    path, build_s = character(name, codec, rebuild)
    char = load_character(path)
    structure = decoder_structure(char.codec)
    frames = sum(char.frames(m) for m in char.motions)
    raw = frames * char.num_vertices * 3 * 4
    bundle = int(char.meta["sizes"]["total_bytes"])
    engine = engine_vs_latent(char, structure) if isinstance(structure, SkinStructure) else {}
    rows = []
    for label, kw in VARIANTS[codec].items():
        out = work / f"{name}-{codec}-{label}.glb"
        t0 = time.perf_counter()
        res = export_gltf(char, out, overwrite=True, **kw)  # type: ignore[arg-type]
        export_s = time.perf_counter() - t0
        err = keyframe_error(char, out)
        row = {
            "dataset": name, "codec": codec, "representation": label,
            "vertices": char.num_vertices, "frames": frames, "latent_dim": char.latent_dim,
            "bones": getattr(structure, "num_bones", None),
            "glb_bytes": res.bytes, "bundle_bytes": bundle, "raw_float32_bytes": raw,
            "ratio_raw": round(raw / res.bytes, 2), "vs_bundle": round(res.bytes / bundle, 2),
            "keyframe_max_err_pct": round(err, 6), "exact": err < 1e-3,
            "export_s": round(export_s, 2), "character_build_s": round(build_s, 1),
        }
        if label == "skin":
            row.update(engine)
        elif label.startswith("morph"):
            row.update({"interp_max_pct": 0.0, "crossfade_max_pct": 0.0})  # linear = latent
        rows.append(row)
        print(f"  {name} {codec} {label}: {res.bytes:,} B ({row['ratio_raw']}:1), "
              f"max {err:.2e} %", flush=True)
    return rows


def print_table(rows: list[dict]) -> None:
    head = (f"{'dataset':<16}{'codec':<8}{'repr':<10}{'N':>6}{'T':>5}{'d':>4}{'K':>4}"
            f"{'GLB bytes':>11}{'bundle':>10}{'raw:1':>7}{'xbundle':>8}{'key max%':>10}"
            f"{'interp%':>8}{'fade%':>7}")
    print(head)
    print("-" * len(head))
    def g(r: dict, k: str) -> str:
        v = r.get(k)
        return "-" if v is None else f"{v:.3g}"

    for r in rows:
        print(f"{r['dataset']:<16}{r['codec']:<8}{r['representation']:<10}{r['vertices']:>6}"
              f"{r['frames']:>5}{r['latent_dim']:>4}{r['bones'] or '-':>4}{r['glb_bytes']:>11,}"
              f"{r['bundle_bytes']:>10,}{r['ratio_raw']:>7.1f}{r['vs_bundle']:>8.2f}"
              f"{r['keyframe_max_err_pct']:>10.2e}{g(r, 'interp_max_pct'):>8}"
              f"{g(r, 'crossfade_max_pct'):>7}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", default="samba,pdance,chickenCrossing,sample")
    ap.add_argument("--codecs", default="dynsurf,pca")
    ap.add_argument("--rebuild", action="store_true", help="retrain the cached characters")
    args = ap.parse_args()
    rows: list[dict] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.datasets.split(","):
            for codec in args.codecs.split(","):
                rows += run(name, codec, args.rebuild, Path(tmp))
    print()
    print_table(rows)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "export_glb.json"
    out.write_text(json.dumps({"rows": rows, "wall_s": round(time.perf_counter() - t0, 1)},
                              indent=1))
    print(f"\nwrote {out} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
