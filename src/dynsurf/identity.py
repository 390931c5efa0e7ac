"""Artifact identity, in one place: which kind of dynsurf artifact a directory is, and the
content hash by which one artifact records another (a graph its source, a model its dataset,
a bundle checks that its graph was built from its model).

The artifact kinds are directories, each headed by its JSON manifest, described once in
`dynsurf.artifacts` (kind, manifest, format, version, payload, the module that reads it).

`kind_of` tells them apart by the manifest present (the kind's own loader then checks its
format, version and fields, `dynsurf.manifest.read_manifest`); `identify` is the one check a
command makes before opening "a model or a dataset" or "any artifact", with one error for a
missing path and one for a directory of the wrong kind. This module sits in the bottom layer
(it imports only `dynsurf.artifacts` and `dynsurf.errors`), so every stage can ask it."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

from dynsurf.artifacts import ARTIFACTS, MODEL_CONTENT_FILES, ArtifactKind
from dynsurf.errors import FormatError, InputError

#: every kind, in the order `kind_of` tries them
KINDS: tuple[ArtifactKind, ...] = tuple(ARTIFACTS)
#: the manifest file that heads each kind's directory
MANIFESTS: dict[ArtifactKind, str] = {k: a.manifest for k, a in ARTIFACTS.items()}
#: what messages call each kind
NOUNS: dict[ArtifactKind, str] = {k: a.noun for k, a in ARTIFACTS.items()}


def kind_of(path: str | Path, among: Sequence[ArtifactKind] = KINDS) -> ArtifactKind | None:
    """The kind of the artifact directory `path`: the first of `among` whose manifest file it
    holds; None when it holds none of them (or is not a directory)."""
    path = Path(path)
    for kind in among:
        if (path / MANIFESTS[kind]).is_file():
            return kind
    return None


def _either(words: Sequence[str]) -> str:
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} or {words[-1]}"


def identify(path: str | Path, accepted: Sequence[ArtifactKind] = KINDS, *,
             hint: str = "") -> ArtifactKind:
    """The kind of artifact at `path`, one of `accepted` (tried in that order).

    A missing path is an `InputError` ("no such file or directory"); an existing path that is
    none of `accepted` is a `FormatError` naming the kinds and manifests looked for, followed
    by `hint` (e.g. what the command shows)."""
    path = Path(path)
    kind = kind_of(path, accepted)
    if kind is not None:
        return kind
    if not path.exists():
        raise InputError("no such file or directory", path=path)
    tail = f"; {hint}" if hint else ""
    raise FormatError(
        f"{path}: not a dynsurf {_either([NOUNS[k] for k in accepted])} "
        f"(no {_either([MANIFESTS[k] for k in accepted])}){tail}"
    )


# ------------------------------------------------------------------ content hashes
def hash_files(paths: Sequence[Path]) -> str:
    """Content identity of an artifact's files (names and bytes, in order): 16 hex digits of
    SHA-256, as graphs record their source and models their dataset."""
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode())
        with open(p, "rb") as fh:
            while chunk := fh.read(1 << 22):
                h.update(chunk)
    return h.hexdigest()[:16]


def model_content_hash(path: str | Path) -> str:
    """Content identity of the model directory `path` (`MODEL_CONTENT_FILES` that exist):
    what a graph built from the model records as `source.content_hash`. Reads two files; no
    codec is loaded."""
    path = Path(path)
    return hash_files([path / f for f in MODEL_CONTENT_FILES if (path / f).is_file()])
