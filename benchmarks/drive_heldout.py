"""Held-out motion on the sample, where the truth is known (issue 18's first benchmark):
a character rigged from geometry alone, driven by DeepMimic clips it never saw, against the
sample generator's own meshes for those clips.

    .venv/bin/python benchmarks/drive_heldout.py [--train walk,run,jump,dance_a]
        [--heldout kick,punch,spin,dance_b] [--codec dynsurf] [--resolution low]
        [--joints N] [--minutes M] [--work DIR]

1. `dynsurf sample` from the --train clips (one body, seed 0), exported to .npz and imported
   again as a plain capture (centroid root, no skeleton travels with it);
2. trained (`--codec`, default the default codec) and rigged from geometry alone
   (`dynsurf.rig.build.fit_rig`: the fitted skeleton, labels, corrective);
3. each --heldout clip read as a motion file (`rig.motion_files`), retargeted and driven
   (`rig.drive.drive_rig`) at the dataset's rate;
4. the truth: the sample generator's meshes of the same body performing those clips.

Errors per frame with the frame's centroid removed from both and one rotation about the
vertical axis allowed for the whole clip (fitted per method); mean and max vertex error in %
of the bounding-box diagonal of the truth's centred frames (the body's size, not its
travel). Methods: the rig's skinning alone, the nearest captured frame (per truth frame the
captured frame of least RMS error, each with its own best rotation about the vertical: a
generous bound on what replaying the capture could do), and pose to surface (skinning +
corrective). Goal: pose to surface mean <= 1 %, max <= 4 %. Prints a table and writes
benchmarks/results/drive_heldout.json (and the per-frame cost of pose to surface)."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
RESULTS = ROOT / "benchmarks" / "results"


def centred(v: np.ndarray) -> np.ndarray:
    """Frames `(T, N, 3)` with each frame's centroid removed, float64."""
    v = np.asarray(v, np.float64)
    return v - v.mean(axis=1, keepdims=True)


def yaw_align(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """`pred` `(T, N, 3)` (centred) turned about +Y by the one angle that best lays it on
    `truth` over the whole clip (2-D Kabsch on the horizontal x, z parts)."""
    a = pred[..., [0, 2]].reshape(-1, 2)
    b = truth[..., [0, 2]].reshape(-1, 2)
    h = a.T @ b
    ang = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = np.cos(ang), np.sin(ang)
    out = pred.copy()
    x, z = pred[..., 0], pred[..., 2]
    out[..., 0] = c * x - s * z
    out[..., 2] = s * x + c * z
    return out


def nearest_captured(truth: np.ndarray, captured: np.ndarray) -> np.ndarray:
    """Per truth frame `(T, N, 3)` the captured frame `(C, N, 3)` (both centred) of least RMS
    error after its own best rotation about +Y, so turned: `(T, N, 3)`."""
    ax, az, ay = truth[..., 0], truth[..., 2], truth[..., 1]
    bx, bz, by = captured[..., 0], captured[..., 2], captured[..., 1]
    h00, h11 = ax @ bx.T + az @ bz.T, ax @ bz.T - az @ bx.T  # (T, C)
    norm = (truth ** 2).sum(axis=(1, 2))[:, None] + (captured ** 2).sum(axis=(1, 2))[None]
    # after the best turn the horizontal cross term is sqrt(h00^2 + h11^2)
    sq = norm - 2 * np.sqrt(h00 ** 2 + h11 ** 2) - 2 * (ay @ by.T)  # (T, C) squared errors
    best = np.argmin(sq, axis=1)
    out = np.empty_like(truth)
    for t, k in enumerate(best):
        out[t] = yaw_align(captured[k:k + 1], truth[t:t + 1])[0]
    return out


def errors(pred: np.ndarray, truth: np.ndarray, diag: float) -> dict[str, float]:
    d = np.linalg.norm(pred - truth, axis=-1)
    return {"mean_pct": float(100 * d.mean() / diag), "max_pct": float(100 * d.max() / diag)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", default="walk,run,jump,dance_a")
    ap.add_argument("--heldout", default="kick,punch,spin,dance_b")
    ap.add_argument("--codec", default="dynsurf")
    ap.add_argument("--resolution", default="low")
    ap.add_argument("--joints", type=int, default=None)
    ap.add_argument("--minutes", type=float, default=None, help="training time limit")
    ap.add_argument("--work", type=Path, default=None,
                    help="keep the sample, model and truth here and reuse them on a rerun "
                         "(only the rig and the drive are redone)")
    args = ap.parse_args()

    from dynsurf.codec.base import FitConfig  # noqa: I001 (rig.build: rigsurf, not merged here)
    from dynsurf.model.store import load_model
    from dynsurf.model.train import train_model
    from dynsurf.data.dataset import Dataset
    from dynsurf.data.exporter import export_dataset
    from dynsurf.data.importer import import_motions
    from dynsurf.data.sample.clips import clip_path
    from dynsurf.data.sample.generate import build_sample
    from dynsurf.rig.build import fit_rig  # rigsurf's library call (docs/rig.md "Fitting")
    from dynsurf.rig.drive import drive_rig
    from dynsurf.rig.motion_files import read_motion

    held = [c.strip() for c in args.heldout.split(",") if c.strip()]
    figures: dict[str, object] = {"train": args.train, "heldout": held, "codec": args.codec,
                                  "resolution": args.resolution}
    with tempfile.TemporaryDirectory(prefix="drive-heldout-") as tmp:
        t = Path(tmp) if args.work is None else args.work
        t.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        if not (t / "plain").exists():
            build_sample(t / "sample", clips=args.train, resolution=args.resolution)
            export_dataset(t / "sample", t / "npz", "npz")
            files = sorted((t / "npz").glob("*.npz"))
            import_motions(files, t / "plain", names=[f.stem for f in files])
        plain = Dataset.open(t / "plain")
        figures["sample_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        if not (t / "model").exists():
            train_model(t / "plain", t / "model", codec_name=args.codec,
                        config=FitConfig(latent_dim=64, seed=0, minutes=args.minutes))
        figures["train_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        rig = fit_rig(load_model(t / "model"), joints=args.joints, seed=0)
        figures["rig_s"] = time.perf_counter() - t0
        figures["joints"] = rig.skeleton.num_joints
        figures["labels"] = sorted(rig.skeleton.labelled())
        if not (t / "truth").exists():
            build_sample(t / "truth", clips=",".join(held), resolution=args.resolution)
        truth_ds = Dataset.open(t / "truth")
        captured = np.concatenate([centred(plain.motion(m).vertices) for m in
                                   plain.motion_names])
        rows = []
        cost = []
        for name in held:
            m = truth_ds.motion(name)
            truth = centred(np.asarray(m.vertices) + np.asarray(m.root)[:, None])
            clip = read_motion(clip_path(name))
            t0 = time.perf_counter()
            driven = drive_rig(rig, clip, fps=plain.fps, up_axis=plain.meta.up_axis)
            cost.append((time.perf_counter() - t0) / driven.poses.num_frames)
            n = min(len(truth), driven.poses.num_frames)
            truth = truth[:n]
            diag = float(np.linalg.norm(np.ptp(truth.reshape(-1, 3), axis=0)))
            skin = centred(rig.skinning(driven.poses.slice(0, n)))
            surf = centred(driven.vertices[:n])
            row = {"clip": name, "frames": n,
                   "skinning": errors(yaw_align(skin, truth), truth, diag),
                   "nearest_captured": errors(nearest_captured(truth, captured), truth, diag),
                   "pose_to_surface": errors(yaw_align(surf, truth), truth, diag)}
            rows.append(row)
        figures["clips"] = rows
        figures["drive_ms_per_frame"] = 1000 * float(np.mean(cost))
    print(f"{'clip':10s} {'frames':>6s} | {'skinning':>15s} | {'nearest captured':>16s} | "
          f"{'pose to surface':>15s}   (mean / max % of the diagonal)")
    for r in rows:
        def f(k: str, r: dict = r) -> str:
            return f"{r[k]['mean_pct']:6.2f} / {r[k]['max_pct']:5.2f}"
        print(f"{r['clip']:10s} {r['frames']:6d} | {f('skinning'):>15s} | "
              f"{f('nearest_captured'):>16s} | {f('pose_to_surface'):>15s}")
    print(f"rig: {figures['joints']} joints in {figures['rig_s']:.1f} s; drive (retarget + "
          f"pose to surface) {figures['drive_ms_per_frame']:.2f} ms/frame")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "drive_heldout.json").write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
