"""Small synthetic animated meshes and independent writers (pxr, struct, trimesh, numpy) for
the format tests: nothing here uses dynsurf's own writers, and no real capture is needed."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import trimesh


def grid(frames: int = 4, nx: int = 6, ny: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (T, N, 3) float32, faces (F, 3) int32): a waving, drifting sheet."""
    x, y = np.meshgrid(np.linspace(0.0, 1.0, nx), np.linspace(0.0, 0.8, ny))
    base = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    t = np.arange(frames)[:, None]
    v = np.repeat(base[None], frames, axis=0)
    v[:, :, 2] = 0.05 * np.sin(3.0 * base[None, :, 0] + 0.4 * t)
    v[:, :, 0] += 0.01 * t
    faces = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            faces += [(a, a + 1, a + nx), (a + 1, a + nx + 1, a + nx)]
    return v.astype(np.float32), np.asarray(faces, np.int32)


def pc2_bytes(v: np.ndarray) -> bytes:
    """PC2 per the Blender/3ds Max spec: little-endian header, then float32 xyz."""
    head = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, v.shape[1], 0.0, 1.0, v.shape[0])
    return head + np.ascontiguousarray(v, "<f4").tobytes()


def mdd_bytes(v: np.ndarray, fps: float = 25.0) -> bytes:
    """MDD per the LightWave spec: big-endian frames, points, times, then float32 xyz."""
    times = (np.arange(len(v)) / fps).astype(">f4")
    return (struct.pack(">ii", v.shape[0], v.shape[1]) + times.tobytes()
            + np.ascontiguousarray(v, ">f4").tobytes())


def trimesh_obj(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    path.write_text(trimesh.exchange.obj.export_obj(
        trimesh.Trimesh(v, f, process=False), include_normals=True))


def trimesh_ply(path: Path, v: np.ndarray, f: np.ndarray, encoding: str) -> None:
    path.write_bytes(trimesh.Trimesh(v, f, process=False).export(file_type="ply",
                                                                 encoding=encoding))


def pxr_usd(path: Path, v: np.ndarray, f: np.ndarray, fps: float = 24.0) -> None:
    """An animated UsdGeom.Mesh written with pxr directly (not dynsurf's writer)."""
    from pxr import Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(fps)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    root = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/World/Body")
    mesh.CreateFaceVertexCountsAttr([3] * len(f))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(f, np.int32).ravel()))
    pts = mesh.CreatePointsAttr()
    for t in range(len(v)):
        pts.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(v[t], np.float32)), float(t))
    stage.GetRootLayer().Save()
