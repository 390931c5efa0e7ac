"""Every kind of dynsurf artifact, described once: which manifest heads its directory, the
`format` and `version` that manifest carries, the payload entries beside it, what messages
call it, the command that rebuilds it and the module that reads it.

Everything else asks here: `identity` (which kind a directory is), `atomic` (what an
`--overwrite` may replace, and which directories an output must never be written inside),
`manifest.read_manifest` (format, version, the "rebuild it with" hint) and each kind's store
(data/dataset.py, model/store.py, graph/graph_file.py, bundle.py, rig/store.py,
deploy/site.py), so a kind's identity cannot drift between them. The field checks of each
manifest (its schema) stay with its store, where the records they describe live; the typed
manifest object each store builds from the checked JSON is named in `meta` below.

This module is the bottom layer's: it imports nothing of dynsurf."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

ArtifactKind = Literal["dataset", "model", "graph", "character", "rig"]


@dataclass(frozen=True)
class ArtifactSpec:
    """One kind of artifact directory, headed by the JSON manifest `manifest`.

    `payload` lists the entries (files and folders) beside the manifest that the kind's
    writer makes: a directory holding anything else is not taken for one when `--overwrite`
    asks to replace it. `describer` is "module:function" giving `dynsurf info`'s summary."""

    kind: str
    manifest: str
    format: str
    version: int
    #: what messages call it ("not a dynsurf character bundle")
    noun: str
    #: what an overwrite refusal calls it ("not a dynsurf model")
    what: str
    payload: tuple[str, ...]
    #: the command that writes a fresh one (named when a version is not readable)
    rebuild: str
    #: the module that reads and writes it, and its typed manifest object after loading
    module: str
    meta: str
    describer: str = ""


DATASET = ArtifactSpec(
    kind="dataset", manifest="dataset.json", format="dynsurf.dataset", version=1,
    noun="dataset", what="dynsurf dataset", payload=("faces.npy", "sequences"),
    rebuild="dynsurf import", module="dynsurf.data.dataset", meta="DatasetMeta",
    describer="dynsurf.data.dataset:describe")
MODEL = ArtifactSpec(
    kind="model", manifest="model.json", format="dynsurf.model", version=1,
    noun="model", what="dynsurf model",
    payload=("codec", "latents.npz", "roots.npz", "faces.npy"),
    rebuild="dynsurf train", module="dynsurf.model.store", meta="ModelMeta",
    describer="dynsurf.model.store:describe")
GRAPH = ArtifactSpec(
    kind="graph", manifest="graph.json", format="dynsurf.graph", version=1,
    noun="graph", what="dynsurf graph", payload=("graph.npz",),
    rebuild="dynsurf graph", module="dynsurf.graph.graph_file", meta="GraphMeta",
    describer="dynsurf.graph.store:describe")
CHARACTER = ArtifactSpec(
    kind="character", manifest="character.json", format="dynsurf.character", version=1,
    noun="character bundle", what="dynsurf character",
    payload=("codec", "latents.npz", "roots.npz", "faces.npy", "graph", "rig"),
    rebuild="dynsurf bundle", module="dynsurf.bundle", meta="CharacterMeta",
    describer="dynsurf.bundle:describe")
RIG = ArtifactSpec(
    kind="rig", manifest="rig.json", format="dynsurf.rig", version=1,
    noun="rig", what="dynsurf rig",
    payload=("skeleton.npz", "skin.npz", "rest.npy", "rotations.npz", "roots.npz",
             "corrective.npz"),
    rebuild="dynsurf rig", module="dynsurf.rig.store", meta="RigMeta",
    describer="dynsurf.rig.store:describe_rig")
#: the folder `dynsurf web` writes: not an artifact anything loads (no `identify`), but an
#: output with a marker manifest, replaceable only as itself, never written into
SITE = ArtifactSpec(
    kind="site", manifest="dynsurf-site.json", format="dynsurf.site", version=1,
    noun="web site", what="dynsurf web site", payload=("index.html", "js", "vendor", "character"),
    rebuild="dynsurf web", module="dynsurf.deploy.site", meta="")

#: the artifacts a command opens, in the order `identity.kind_of` tries them
ARTIFACTS: dict[ArtifactKind, ArtifactSpec] = {
    "dataset": DATASET, "model": MODEL, "graph": GRAPH, "character": CHARACTER, "rig": RIG,
}
#: every directory dynsurf writes with a manifest (an output never goes inside one)
ALL: tuple[ArtifactSpec, ...] = (*ARTIFACTS.values(), SITE)

#: the files of a model whose bytes are its content identity (its codec files are not: the
#: latents are what the codec was fitted to produce)
MODEL_CONTENT_FILES = (MODEL.manifest, "latents.npz")
