"""The Model directory: a fitted codec plus every frame's latent code.

Layout (format "dynsurf.model", version 1)::

    MODEL/
      model.json     codec name + config, topology hash, dataset, fps, up axis, latent dim,
                     motions + frame counts, train/validation/holdout split, history, sizes
      codec/         the codec's own files (codec.json + parameter .npz)
      latents.npz    one (T, d) float32 array per motion, key = motion name
      roots.npz      one (T, 3) float32 root trajectory per motion
      faces.npy      (F, 3) int32

Writing is atomic (the directory appears only once complete); loading validates format and
version. Later stages (graph, bundle) need only this directory, never the dataset."""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from dynsurf.artifacts import MODEL
from dynsurf.atomic import atomic_dir, atomic_write_json, replaceable
from dynsurf.codec.base import Codec
from dynsurf.errors import DynsurfError, FormatError, InvalidValueError, TopologyMismatchError
from dynsurf.manifest import (
    FPS,
    UNITS,
    UP_AXIS,
    Anything,
    CaptureFacade,
    CaptureManifest,
    DictOf,
    Int,
    JsonObject,
    ListOf,
    Name,
    Obj,
    Str,
    check_tree,
    contained,
    load_motion_arrays,
    load_npy,
    read_manifest,
    save_npz,
)

if TYPE_CHECKING:  # the type only: data sits below codec, but loading it costs an import
    from dynsurf.data.dataset import Dataset

#: what `overwrite` may replace: only another model (or an empty directory)
KIND = replaceable(MODEL)


class SequenceRecord(TypedDict):
    """One motion as model.json lists it (under `sequences`, the name dataset.json uses)."""

    name: str
    frames: int


class ModelFields(TypedDict):
    """The model.json fields `save_model`'s caller supplies (SCHEMA checks them on open);
    format, version, codec, latent_dim, num_vertices and sizes are filled in there."""

    topology_hash: str
    #: what it was trained on: name, path, content_hash
    dataset: JsonObject
    fps: float
    units: str
    up_axis: str
    sequences: list[SequenceRecord]
    #: {"validation": {motion: [frame indices]}, "holdout": [motion names]}
    split: JsonObject
    #: the training record (epochs, errors, options, history, the codec's fit figures)
    training: JsonObject


#: every model.json field the code reads, checked on open (dynsurf.manifest): motion names
#: become latents.npz keys and, on export, file names
SCHEMA = Obj(
    required={
        "codec": Obj(required={"name": Str(max_len=100)}, optional={"config": DictOf()}),
        "latent_dim": Int(lo=1, hi=1 << 20),
        "num_vertices": Int(lo=1),
        "topology_hash": Str(max_len=200),
        "fps": FPS,
        "sequences": ListOf(Obj(required={"name": Name, "frames": Int(lo=1)}), lo=1,
                            unique="name"),
    },
    optional={
        "units": UNITS,
        "up_axis": UP_AXIS,
        "dataset": DictOf(),
        "split": Obj(optional={"validation": DictOf(ListOf(Int()), key=Name),
                               "holdout": ListOf(Name)}),
        "training": DictOf(Anything),
        "sizes": DictOf(Anything),
    },
)


@dataclass(frozen=True, eq=False)
class ModelMeta(CaptureManifest):
    """model.json after its check (`read_model_json`), typed; its motion list is the file's
    `sequences` (the name dataset.json uses too; graph and character files say `motions`)."""

    codec_name: str
    codec_config: Mapping[str, Any]
    latent_dim: int
    #: what it was trained on (name, path, content_hash), as recorded; {} when not
    dataset: Mapping[str, Any]
    #: {"validation": {motion: [frame indices]}, "holdout": [motion names]}
    split: Mapping[str, Any]

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> ModelMeta:
        """From a model.json whose every field `read_model_json` checked."""
        return cls(**cls.capture_fields(d, motions="sequences"),
                   codec_name=str(d["codec"]["name"]),
                   codec_config=d["codec"].get("config", {}),
                   latent_dim=int(d["latent_dim"]), dataset=d.get("dataset", {}),
                   split=d.get("split", {"validation": {}, "holdout": []}))


@dataclass
class Model(CaptureFacade):
    path: Path
    meta: ModelMeta
    codec: Codec
    latents: dict[str, np.ndarray]
    roots: dict[str, np.ndarray]
    faces: np.ndarray

    @property
    def latent_dim(self) -> int:
        return self.meta.latent_dim

    @property
    def codec_name(self) -> str:
        return self.meta.codec_name

    @property
    def split(self) -> Mapping[str, Any]:
        """{"validation": {motion: [frame indices]}, "holdout": [motion names]}"""
        return self.meta.split

    def all_latents(self) -> np.ndarray:
        """Every frame's latent, concatenated in global frame order `(total, d)`."""
        return np.concatenate([self.latents[n] for n in self.motion_names], axis=0)

    def check_dataset(self, dataset: Dataset) -> None:
        """Refuse a dataset whose mesh connectivity is not the one this model was trained on."""
        if dataset.topology_hash != self.topology_hash or dataset.num_vertices != self.num_vertices:
            raise TopologyMismatchError(
                f"model {self.path} (topology {self.topology_hash}, {self.num_vertices} "
                f"vertices, trained on {self.meta.dataset.get('name')!r}) does not "
                f"fit this dataset (topology {dataset.topology_hash}, "
                f"{dataset.num_vertices} vertices)",
                path=dataset.path,
            )


def save_model(
    path: str | Path,
    codec: Codec,
    latents: dict[str, np.ndarray],
    roots: dict[str, np.ndarray],
    faces: np.ndarray,
    meta: ModelFields,
    *,
    overwrite: bool = False,
) -> Path:
    """Write a model directory atomically: per motion `latents` `(T, d)` and `roots`
    `(T, 3)` (float32), `faces` `(F, 3)`. `meta` must hold the model.json fields other than
    format/version/codec/sizes (see docs/formats.md); those are filled in here."""
    path = Path(path)
    names = [s["name"] for s in meta["sequences"]]
    missing = [n for n in names if n not in latents or n not in roots]
    if missing:
        raise InvalidValueError(f"latents/roots missing for motions {missing}")
    lat = {n: np.ascontiguousarray(latents[n], dtype=np.float32) for n in names}
    rts = {n: np.ascontiguousarray(roots[n], dtype=np.float32) for n in names}
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    sizes = {
        "decoder_bytes": int(codec.nbytes()),
        "latent_bytes": int(sum(a.nbytes for a in lat.values())),
        "root_bytes": int(sum(a.nbytes for a in rts.values())),
        "faces_bytes": int(faces.nbytes),
    }
    full: JsonObject = {
        "format": MODEL.format,
        "version": MODEL.version,
        "codec": {"name": codec.name, "config": codec.config()},
        "latent_dim": int(codec.latent_dim),
        "num_vertices": int(codec.num_vertices),
        **meta,
        "sizes": sizes,
    }
    with atomic_dir(path, overwrite=overwrite, kind=KIND) as tmp:
        (tmp / "codec").mkdir()
        codec.save(tmp / "codec")
        save_npz(tmp / "latents.npz", lat)
        save_npz(tmp / "roots.npz", rts)
        np.save(tmp / "faces.npy", faces)
        full["sizes"]["codec_dir_bytes"] = int(
            sum(p.stat().st_size for p in (tmp / "codec").rglob("*") if p.is_file())
        )
        atomic_write_json(tmp / "model.json", full)
    return path


def read_model_json(path: str | Path) -> ModelMeta:
    """model.json with every field checked (types, ranges, names, the split's frames), as
    the typed `ModelMeta` (which also reads as the JSON object)."""
    m = read_manifest(path, MODEL, schema=SCHEMA)
    frames = {s["name"]: s["frames"] for s in m["sequences"]}
    split = m.get("split", {})
    for seq, idx in split.get("validation", {}).items():
        if seq not in frames or any(i >= frames[seq] for i in idx):
            raise FormatError(f"{Path(path) / 'model.json'}: malformed model.json: "
                              f"split.validation[{seq!r}] names frames the model does not have")
    for seq in split.get("holdout", []):
        if seq not in frames:
            raise FormatError(f"{Path(path) / 'model.json'}: malformed model.json: "
                              f"split.holdout names {seq!r}, not a motion of the model")
    return ModelMeta.from_json(m)


#: what a codec's `load` may raise on corrupt files it did not anticipate; turned into one
#: FormatError naming the directory (codec files are as untrusted as the manifest)
_CODEC_FILE_ERRORS = (OSError, ValueError, TypeError, KeyError, IndexError, AttributeError,
                      RuntimeError, EOFError, zipfile.BadZipFile)


def load_codec_dir(name: str, directory: Path) -> Codec:
    """The codec `name` loaded from `directory` (inside an artifact): no symbolic link in it,
    any failure a FormatError."""
    from dynsurf.codec.registry import get_codec_class

    cls = get_codec_class(name)
    if not directory.is_dir():
        raise FormatError(f"{directory}: missing (the codec's files)")
    check_tree(directory)
    try:
        return cls.load(directory)
    except DynsurfError:
        raise
    except _CODEC_FILE_ERRORS as e:
        raise FormatError(f"{directory}: codec files unreadable ({type(e).__name__}: {e})"
                          ) from e



def load_model(path: str | Path) -> Model:
    """Open a model directory (codec, latents, roots, faces), validating it."""
    path = Path(path)
    meta = read_model_json(path)
    codec = load_codec_dir(meta.codec_name, contained(path, "codec"))
    d = meta.latent_dim
    if codec.latent_dim != d or codec.num_vertices != meta.num_vertices:
        raise FormatError(
            f"{path}: codec files (latent {codec.latent_dim}, {codec.num_vertices} vertices) "
            f"disagree with model.json (latent {d}, {meta.num_vertices} vertices)"
        )
    latents, roots, faces = _load_payload(path, meta)
    return Model(path, meta, codec, latents, roots, faces)


def _load_payload(path: Path, meta: ModelMeta
                  ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
    """latents, roots and faces of a model, each checked against model.json."""
    d = meta.latent_dim
    latents = load_motion_arrays(contained(path, "latents.npz"),
                                 {m.name: (m.frames, d) for m in meta.motions}, "motion")
    roots = load_motion_arrays(contained(path, "roots.npz"),
                               {m.name: (m.frames, 3) for m in meta.motions}, "motion")
    fpath = contained(path, "faces.npy")
    faces = load_npy(fpath)
    n_v = meta.num_vertices
    if (faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu"
            or faces.size and (int(faces.min()) < 0 or int(faces.max()) >= n_v)):
        raise FormatError(f"{fpath}: not (F, 3) vertex indices below {n_v}")
    return latents, roots, faces.astype(np.int32)


def _dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def describe(path: str | Path) -> JsonObject:
    """`dynsurf info MODEL`: codec, latent dim, sizes, training summary (no codec import).
    The latents, roots and faces are read and checked too, so `info` on a corrupt model fails;
    the codec's own files are checked when the model is loaded (`load_model`)."""
    path = Path(path)
    m = read_model_json(path)
    _load_payload(path, m)
    hist = m.get("training", {})
    val = m.split.get("validation", {})
    return {
        "kind": "model",
        "path": str(path),
        "format_version": m.version,
        "codec": m.codec_name,
        "codec_config": m.codec_config,
        "latent_dim": m.latent_dim,
        "vertices": m.num_vertices,
        "topology_hash": m.topology_hash,
        "dataset": m.dataset,
        "fps": m.fps,
        "units": m.units,
        "up_axis": m.up_axis,
        "frames": m.total_frames,
        "sequences": [{"name": x.name, "frames": x.frames} for x in m.motions],
        "validation_frames": sum(len(v) for v in val.values()),
        "holdout": m.split.get("holdout", []),
        "training": {
            k: hist.get(k)
            for k in (
                "epochs", "elapsed_s", "best_epoch", "best_val_error", "final_train_error",
                "stopped", "interrupted", "device", "seed",
            )
            if k in hist
        },
        "sizes": m.get("sizes", {}),
        "size_on_disk_bytes": _dir_bytes(path),
        "verified": "model.json, latents, roots and faces (codec files: when loaded)",
    }
