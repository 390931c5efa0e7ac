"""An independent glTF evaluator for the export tests: parses a .glb/.gltf with pygltflib and
evaluates node TRS chains, skins (jointMatrix = global(joint) x inverseBindMatrix) and morph
targets at a keyframe from the glTF data alone. Shares no code with dynsurf.deploy."""

from __future__ import annotations

from pathlib import Path

import numpy as np

_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
           5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Gltf:
    def __init__(self, path: Path) -> None:
        import pygltflib

        binary = path.read_bytes()[:4] == b"glTF"  # the container, whatever the file's name
        loader = pygltflib.GLTF2().load_binary if binary else pygltflib.GLTF2().load_json
        self.g = loader(str(path))
        if binary:
            self.blob = self.g.binary_blob()
        else:
            from urllib.parse import unquote

            self.blob = (path.parent / unquote(self.g.buffers[0].uri)).read_bytes()

    def accessor(self, index: int) -> np.ndarray:
        cache = self.__dict__.setdefault("_cache", {})
        if index not in cache:
            cache[index] = self._read_accessor(index)
        return cache[index]

    def _read_accessor(self, index: int) -> np.ndarray:
        a = self.g.accessors[index]
        view = self.g.bufferViews[a.bufferView]
        dtype = np.dtype(_DTYPES[a.componentType])
        n = _NCOMP[a.type]
        elem = n * dtype.itemsize
        stride = view.byteStride or elem
        start = (view.byteOffset or 0) + (a.byteOffset or 0)
        raw = np.frombuffer(self.blob, np.uint8, count=stride * (a.count - 1) + elem,
                            offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, (a.count, elem), (stride, 1))
        out = np.ascontiguousarray(rows).view(dtype).reshape(a.count, n).astype(np.float64)
        if a.normalized:
            out = np.maximum(out / np.iinfo(dtype).max, -1.0)
        return out

    def extension_array(self, name: str) -> np.ndarray:
        """Array `name` of the DYNSURF_motion_graph extension, read as its schema says."""
        ext = self.g.extensions["DYNSURF_motion_graph"]
        spec = ext["arrays"][name]
        view = self.g.bufferViews[ext["bufferView"]]
        dtype = np.dtype(spec["dtype"]).newbyteorder("<")
        count = int(np.prod(spec["shape"]))
        start = (view.byteOffset or 0) + spec["byteOffset"]
        assert spec["byteOffset"] + count * dtype.itemsize <= view.byteLength
        return np.frombuffer(self.blob, dtype, count=count, offset=start).reshape(spec["shape"])

    # ------------------------------------------------------------------ evaluation
    @staticmethod
    def _quat(q: np.ndarray) -> np.ndarray:
        x, y, z, w = np.asarray(q, np.float64) / np.linalg.norm(q)
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])

    def node_trs(self, animation: int | None, key: int) -> list[dict[str, np.ndarray]]:
        """Every node's T, R, S (and weights) at keyframe `key` of `animation`."""
        out = []
        for n in self.g.nodes:
            out.append({
                "translation": np.array(n.translation or [0, 0, 0], np.float64),
                "rotation": np.array(n.rotation or [0, 0, 0, 1], np.float64),
                "scale": np.array(n.scale or [1, 1, 1], np.float64),
            })
            if n.matrix:
                raise AssertionError("the export writes TRS, not matrices")
        if animation is not None:
            anim = self.g.animations[animation]
            for ch in anim.channels:
                s = anim.samplers[ch.sampler]
                times = self.accessor(s.input)[:, 0]
                vals = self.accessor(s.output)
                per = len(vals) // len(times)
                if ch.target.path == "weights":
                    out[ch.target.node]["weights"] = vals[key * per:(key + 1) * per, 0]
                else:
                    out[ch.target.node][ch.target.path] = vals[key]
        return out

    def globals(self, trs: list[dict[str, np.ndarray]]) -> list[np.ndarray]:
        local = []
        for t in trs:
            M = np.eye(4)
            M[:3, :3] = self._quat(t["rotation"]) * t["scale"][None, :]
            M[:3, 3] = t["translation"]
            local.append(M)
        glob: list[np.ndarray | None] = [None] * len(local)

        def visit(i: int, parent: np.ndarray) -> None:
            glob[i] = parent @ local[i]
            for c in self.g.nodes[i].children or []:
                visit(c, glob[i])

        for root in self.g.scenes[self.g.scene or 0].nodes:
            visit(root, np.eye(4))
        return [g if g is not None else np.eye(4) for g in glob]

    def vertices(self, animation: int | None, key: int) -> np.ndarray:
        """World positions of the one mesh at keyframe `key` (float64, (N, 3))."""
        trs = self.node_trs(animation, key)
        glob = self.globals(trs)
        (mesh_node,) = [i for i, n in enumerate(self.g.nodes) if n.mesh is not None]
        node = self.g.nodes[mesh_node]
        (prim,) = self.g.meshes[node.mesh].primitives
        attrs = prim.attributes
        pos = self.accessor(attrs.POSITION)
        if prim.targets:
            w = trs[mesh_node].get("weights")
            if w is None:
                w = np.asarray(self.g.meshes[node.mesh].weights, np.float64)
            for j, t in enumerate(prim.targets):
                pos = pos + w[j] * self.accessor(t["POSITION"])
        ph = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
        if node.skin is None:
            return (ph @ glob[mesh_node].T)[:, :3]
        skin = self.g.skins[node.skin]
        K = len(skin.joints)
        ibm = (self.accessor(skin.inverseBindMatrices).reshape(K, 4, 4).transpose(0, 2, 1)
               if skin.inverseBindMatrices is not None else np.tile(np.eye(4), (K, 1, 1)))
        jm = np.stack([glob[j] for j in skin.joints]) @ ibm
        out = np.zeros((len(pos), 4))
        sets = 0
        while getattr(attrs, f"JOINTS_{sets}", None) is not None:
            sets += 1
        assert sets >= 1
        for s in range(sets):
            joints = self.accessor(getattr(attrs, f"JOINTS_{s}")).astype(np.int64)
            weights = self.accessor(getattr(attrs, f"WEIGHTS_{s}"))
            for c in range(4):
                out += weights[:, c, None] * np.einsum("nij,nj->ni", jm[joints[:, c]], ph)
        return out[:, :3]
