"""Blend quality inside a motion family (graph/families.py): the frames a steering Player
shows between two members, mixed through the codec's rotation-aware `decode_mix`.

    PYTHONPATH=src .venv/bin/python benchmarks/family_blend.py --character BUNDLE
    PYTHONPATH=src .venv/bin/python benchmarks/family_blend.py --resolution low --minutes 0.5

For each pair of speed-neighbouring members (a, b) of each family, at weights w = 0.25, 0.5,
0.75 of b and at `--phases` phases spread over the cycle, the key the shared steering
algorithm (docs/steering.md) plays: member a's two captured frames at the phase
(`Family.frame_at`) with weights (1 - w)(1 - t), (1 - w) t, member b's with w (1 - t'), w t',
mixed by `codec.decode_mix` (at most 4 latents). Measures:

* `edge%`: the eval's measure (model/evaluate.py `far_edge_deviation`): the mean over mesh
  edges of |l / l_ref - 1|, l_ref the same weighted mix of the edge lengths of the 4 decoded
  captured frames; mean and worst over the phases. Goal (issue 19): <= 5 %.
* the same for the plain latent lerp (`Codec.decode_mix` of the base class: decode of the
  weighted latent sum), for comparison;
* `contacts`: the fraction of (phase, foot) where the two members agree on the foot being
  planted (its lowest vertex within 2 % of the body height of the floor; feet = the lowest
  vertices of the first frame, split in two), at one phase (aligned) and at the same
  fraction of their cycles (not aligned): a blend mixes a planted foot with a planted one;
* `gap aligned` / `gap linear`: mean vertex distance between the two members' decoded frames
  at one phase (the DTW alignment) and at the same fraction of their cycles (no alignment),
  % of the bounding-box diagonal: how much closer the alignment brings the poses a blend
  mixes.

Prints a table, writes benchmarks/results/family_blend.json."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from _character import add_character_args, character_from_args

from dynsurf.bundle import load_character
from dynsurf.codec.base import Codec
from dynsurf.graph.families import Family
from dynsurf.model.evaluate import edge_lengths, mesh_edges

RESULTS = Path(__file__).resolve().parent / "results"
WEIGHTS = (0.25, 0.5, 0.75)


def key_mix(fam: Family, a: str, b: str, w: float, phi: float,
            z: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Latents `(4, d)` and weights `(4,)` of the key at phase `phi`, weight `w` on b."""
    fa0, fa1, ta = fam.frame_at(a, phi)
    fb0, fb1, tb = fam.frame_at(b, phi)
    lat = np.stack([z[a][fa0], z[a][fa1], z[b][fb0], z[b][fb1]]).astype(np.float32)
    wt = np.array([(1 - w) * (1 - ta), (1 - w) * ta, w * (1 - tb), w * tb])
    return lat, wt


def deviation(frames: np.ndarray, parts: np.ndarray, wt: np.ndarray,
              edges: np.ndarray) -> float:
    """Mean relative edge-length deviation of the blended `frames` `(N, 3)` against the
    `wt`-weighted edge lengths of its decoded `parts` `(4, N, 3)`."""
    ln = edge_lengths(frames, edges)
    ref = wt @ edge_lengths(parts, edges)
    ok = ref > 0
    return float(np.abs(ln[ok] / ref[ok] - 1.0).mean())


def foot_sets(rest: np.ndarray, up: int) -> list[np.ndarray]:
    """Vertex indices of the two feet, from a standing-ish centred frame `(N, 3)`: the
    vertices within 4 % of the body height above the lowest one, split in two by 2-means on
    the ground plane (started at the two extremes of the set's principal axis)."""
    h = rest[:, up]
    low = np.nonzero(h <= h.min() + 0.04 * np.ptp(h))[0]
    g = np.delete(rest[low], up, axis=1).astype(np.float64)
    c = g - g.mean(0)
    axis = np.linalg.svd(c, full_matrices=False)[2][0]
    proj = c @ axis
    cent = np.stack([g[np.argmin(proj)], g[np.argmax(proj)]])
    for _ in range(20):
        lab = np.argmin(((g[:, None] - cent[None]) ** 2).sum(-1), axis=1)
        cent = np.stack([g[lab == k].mean(0) for k in range(2)])
    return [low[lab == k] for k in range(2)]


def planted(frames: np.ndarray, roots: np.ndarray, feet: list[np.ndarray], up: int
            ) -> np.ndarray:
    """`(T, 2)` bool: each foot's lowest vertex (world height: centred frame + root) within
    2 % of the body height of the motion's floor (its lowest foot height over all frames)."""
    body = float(np.ptp(frames[0][:, up]))
    hs = np.stack([(frames[:, f, up] + roots[:, None, up]).min(axis=1) for f in feet], axis=1)
    return hs <= hs.min() + 0.02 * body


def contact_agreement(fam: Family, a: str, b: str, pa: np.ndarray, pb: np.ndarray,
                      phases: int) -> dict[str, float]:
    """Foot contacts of members a and b (`pa`, `pb` `(T, 2)` planted per local frame and
    foot) compared at the same phase (`aligned`: the family's alignment) and at the same
    fraction of their cycles (`linear`: none): `agree_*` the fraction of (phase, foot) where
    both agree, `inside_*` the fraction of b's planted (phase, foot) where a's foot is planted
    too, `agree_bound` the most agreement the two stance fractions allow."""
    (sa, ea), (sb, eb) = fam.cycle(a), fam.cycle(b)
    al, lin = [], []
    for q in (np.arange(phases) + 0.5) / phases:
        fa = sa + int(q * (ea - sa))
        fb = fam.frame_at(b, fam.phase_at(a, fa))[0]
        al.append((pa[fa], pb[fb]))
        lin.append((pa[fa], pb[sb + int(q * (eb - sb))]))
    A = np.array([x for x, _ in al]), np.array([y for _, y in al])
    L = np.array([x for x, _ in lin]), np.array([y for _, y in lin])

    def inside(p: tuple[np.ndarray, np.ndarray]) -> float:
        return float((p[0] & p[1]).sum() / max(int(p[1].sum()), 1))

    bound = 1.0 - float(np.abs(A[0].mean(0) - A[1].mean(0)).mean())
    return {"agree_aligned": float((A[0] == A[1]).mean()),
            "agree_linear": float((L[0] == L[1]).mean()), "agree_bound": bound,
            "inside_aligned": inside(A), "inside_linear": inside(L)}


def measure(character_path: Path, phases: int) -> dict[str, Any]:
    ch = load_character(character_path)
    codec = ch.codec
    z = ch.latents
    g = ch.graph
    if not g.families:
        raise SystemExit(f"{character_path}: the graph has no motion families")
    probe = codec.decode(np.asarray(z[g.motions[0]][:8], np.float32))
    edges = mesh_edges(ch.faces, probe)
    allv = np.concatenate([codec.decode(np.asarray(z[m][::4], np.float32)) for m in g.motions])
    p = allv.reshape(-1, 3).astype(np.float64)
    diag = float(np.linalg.norm(p.max(0) - p.min(0)))
    up = "xyz".index(ch.up_axis)
    feet = foot_sets(probe[0].astype(np.float64), up)
    out: dict[str, Any] = {"character": str(character_path), "phases": phases, "pairs": []}
    for fam in g.families:
        for a, b in zip(fam.members, fam.members[1:], strict=False):
            row: dict[str, Any] = {"family": fam.name, "a": a, "b": b,
                                   "speeds": [fam.speed(a), fam.speed(b)], "weights": {}}
            spent, keys = 0.0, 0
            for w in WEIGHTS:
                dev, lerp = [], []
                for phi in (np.arange(phases) + 0.5) / phases:
                    lat, wt = key_mix(fam, a, b, w, float(phi), z)
                    parts = codec.decode(lat)
                    t0 = time.perf_counter()
                    mixed = codec.decode_mix(lat, wt)
                    spent += time.perf_counter() - t0
                    dev.append(deviation(mixed, parts, wt, edges))
                    lerp.append(deviation(Codec.decode_mix(codec, lat, wt), parts, wt, edges))
                    keys += 1
                row["weights"][str(w)] = {
                    "edge_pct_mean": 100 * float(np.mean(dev)),
                    "edge_pct_max": 100 * float(np.max(dev)),
                    "lerp_edge_pct_mean": 100 * float(np.mean(lerp)),
                    "lerp_edge_pct_max": 100 * float(np.max(lerp)),
                }
            row["ms_per_key"] = 1000 * spent / max(keys, 1)
            gaps_al, gaps_lin = [], []
            (sa, ea), (sb, eb) = fam.cycle(a), fam.cycle(b)
            for q in (np.arange(phases) + 0.5) / phases:
                fa = sa + int(q * (ea - sa))
                fb_lin = sb + int(q * (eb - sb))  # the same fraction of b's cycle
                fb, _, _ = fam.frame_at(b, fam.phase_at(a, fa))  # b's frame at a's phase
                va, vb, vl = codec.decode(np.stack([z[a][fa], z[b][fb], z[b][fb_lin]]))
                gaps_al.append(float(np.linalg.norm(va - vb, axis=1).mean()))
                gaps_lin.append(float(np.linalg.norm(va - vl, axis=1).mean()))
            pl = {m: planted(codec.decode(np.asarray(z[m], np.float32)),
                             np.asarray(ch.roots[m], np.float64), feet, up) for m in (a, b)}
            row["planted_fraction"] = {m: float(pl[m].mean()) for m in (a, b)}
            row["contacts"] = contact_agreement(fam, a, b, pl[a], pl[b], phases)
            row["gap_aligned_pct_diag"] = 100 * float(np.mean(gaps_al)) / diag
            row["gap_linear_pct_diag"] = 100 * float(np.mean(gaps_lin)) / diag
            out["pairs"].append(row)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_character_args(ap, "measure")
    ap.add_argument("--phases", type=int, default=24, help="phases per cycle measured")
    ap.add_argument("--out", type=Path, default=RESULTS / "family_blend.json")
    args = ap.parse_args()
    res = measure(character_from_args(args), args.phases)
    print(f"{'family':12s} {'pair':12s} {'w':>5s} {'edge% mean':>10s} {'max':>6s} "
          f"{'lerp% mean':>10s} {'max':>6s}")
    for r in res["pairs"]:
        for w, m in r["weights"].items():
            print(f"{r['family']:12s} {r['a'] + '-' + r['b']:12s} {float(w):5.2f} "
                  f"{m['edge_pct_mean']:10.3f} {m['edge_pct_max']:6.3f} "
                  f"{m['lerp_edge_pct_mean']:10.3f} {m['lerp_edge_pct_max']:6.3f}")
        print(f"{'':12s} pose gap at one phase: aligned {r['gap_aligned_pct_diag']:.2f} % of "
              f"the diagonal, same cycle fraction {r['gap_linear_pct_diag']:.2f} %; "
              f"{r['ms_per_key']:.2f} ms per key (decode_mix of 4 latents)")
        c = r["contacts"]
        print(f"{'':12s} foot contacts agree at one phase: aligned {100 * c['agree_aligned']:.0f}"
              f" %, same cycle fraction {100 * c['agree_linear']:.0f} % (at most "
              f"{100 * c['agree_bound']:.0f} % with stance " + ", ".join(
                  f"{m} {100 * v:.0f} %" for m, v in r["planted_fraction"].items())
              + f"); {r['b']}'s planted feet also planted in {r['a']}: aligned "
              f"{100 * c['inside_aligned']:.0f} %, same fraction {100 * c['inside_linear']:.0f} %")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
