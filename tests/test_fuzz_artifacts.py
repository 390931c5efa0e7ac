"""Hypothesis fuzz over the four artifact manifests (dataset, model, graph, character):
freshly built artifacts are mutated (types and values changed, keys deleted or renamed, `..`
and absolute paths, payload files truncated) and opening them must either succeed or raise a
DynsurfError, never another exception."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

import pytest

from dynsurf.errors import DynsurfError, FormatError
from tests._artifacts import Artifacts, build_artifacts, copy_artifact
from tests.test_untrusted_artifacts import MANIFESTS, open_artifact

pytestmark = pytest.mark.slow

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies


@pytest.fixture(scope="module")
def art(tmp_path_factory: pytest.TempPathFactory) -> Artifacts:
    return build_artifacts(tmp_path_factory.mktemp("artifacts"))


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from(["", "..", "../../x", "/etc/passwd", "30", "walk", "x", "y", "w",
                       "graph/../../x", "latents.npz", "\x00"])
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                max_size=3),
    max_leaves=6,
)


def _paths(d: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path into a parsed manifest (dict keys and list indices)."""
    out = [prefix] if prefix else []
    if isinstance(d, dict):
        for k, v in d.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(d, list):
        for i, v in enumerate(d[:4]):
            out += _paths(v, (*prefix, i))
    return out


def _mutate(doc: Any, path: tuple[Any, ...], action: str, value: Any) -> None:
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    key = path[-1]
    if action == "delete":
        del parent[key]
    elif action == "set":
        parent[key] = value
    elif action == "rename" and isinstance(parent, dict):
        parent[value if isinstance(value, str) else "../x"] = parent.pop(key)


@hypothesis.settings(max_examples=400, deadline=None, derandomize=True,
                     suppress_health_check=[hypothesis.HealthCheck.function_scoped_fixture])
@hypothesis.given(
    kind=st.sampled_from(list(MANIFESTS)),
    edits=st.lists(st.tuples(st.integers(0, 10**6),
                             st.sampled_from(["set", "set", "delete", "rename"]), JSON_VALUES),
                   min_size=1, max_size=3),
    truncate=st.none() | st.tuples(st.integers(0, 10**6), st.floats(0, 1)),
)
def test_fuzz_artifact_manifests_open_or_refuse(art: Artifacts, tmp_path_factory:
                                                pytest.TempPathFactory, kind: str,
                                                edits: list[tuple[int, str, Any]],
                                                truncate: tuple[int, float] | None) -> None:
    p = copy_artifact(art.of(kind), tmp_path_factory.mktemp("fuzz") / kind)
    jpath = p / MANIFESTS[kind]
    doc = json.loads(jpath.read_text())
    for index, action, value in edits:
        paths = _paths(doc)
        if paths:
            _mutate(doc, paths[index % len(paths)], action, value)
    jpath.write_text(json.dumps(doc))
    if truncate is not None:
        files = sorted(q for q in p.rglob("*") if q.is_file() and q != jpath)
        victim = files[truncate[0] % len(files)]
        data = victim.read_bytes()
        victim.write_bytes(data[: int(len(data) * truncate[1])])
    # refused with a message is fine; any other exception fails the test with its traceback
    with contextlib.suppress(DynsurfError):
        open_artifact(kind, p)


def test_fuzz_covers_refusals_and_successes(art: Artifacts, tmp_path: Path) -> None:
    """The fuzz test's two outcomes both happen: an untouched copy opens, a mutated one not."""
    for kind in MANIFESTS:
        p = copy_artifact(art.of(kind), tmp_path / kind)
        open_artifact(kind, p)
        doc = json.loads((p / MANIFESTS[kind]).read_text())
        doc["fps"] = "fast"
        (p / MANIFESTS[kind]).write_text(json.dumps(doc))
        with pytest.raises(FormatError):
            open_artifact(kind, p)
