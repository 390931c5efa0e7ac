"""A `.gltf` and its buffer are replaced as a pair: a writer killed between any two of its
steps leaves the old pair or the new one on disk, never the old JSON over a new buffer (which
trimesh loads without complaint, with garbage vertices); two exports to one target without
`--overwrite` do not both succeed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path
from urllib.parse import unquote

import pytest

from dynsurf.bundle import load_character
from dynsurf.deploy.glb import export_gltf
from dynsurf.errors import OutputExistsError

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]

#: the child exports the new pair over the old one and dies (os._exit, like kill -9: no
#: clean-up runs) right after its K-th rename into the output folder
_KILLED_CHILD = """
import os, sys
from pathlib import Path
out, bundle, k = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
real, n = os.replace, [0]
def replace(src, dst, *a, **kw):
    real(src, dst, *a, **kw)
    if Path(dst).parent == out.parent:
        n[0] += 1
        if n[0] == k:
            os._exit(9)
os.replace = replace
from dynsurf.bundle import load_character
from dynsurf.deploy.glb import export_gltf
export_gltf(load_character(bundle), out, targets="int16", overwrite=True)
os._exit(0)
"""


def _pair(gltf: Path) -> tuple[bytes, bytes]:
    """The .gltf's bytes and those of the buffer it references."""
    text = gltf.read_bytes()
    uri = json.loads(text)["buffers"][0]["uri"]
    return text, (gltf.parent / unquote(uri)).read_bytes()


@pytest.mark.parametrize("kill_after", [1, 2])
def test_a_gltf_export_killed_between_its_steps_leaves_the_old_pair_or_the_new(
        pca_character: Path, tmp_path: Path, kill_after: int) -> None:
    char = load_character(pca_character)
    old_ref, new_ref, live = tmp_path / "old", tmp_path / "new", tmp_path / "live"
    for d in (old_ref, new_ref, live):
        d.mkdir()
    export_gltf(char, old_ref / "x.gltf")
    export_gltf(char, new_ref / "x.gltf", targets="int16")
    old, new = _pair(old_ref / "x.gltf"), _pair(new_ref / "x.gltf")
    assert old[1] != new[1]
    export_gltf(char, live / "x.gltf")  # the pair the killed writer replaces
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([str(REPO / "src"), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", _KILLED_CHILD, str(live / "x.gltf"),
                        str(pca_character), str(kill_after)], env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 9, r.stderr  # it died where it was told to, not before
    assert _pair(live / "x.gltf") in (old, new)
    # the next export tidies what the killed one left (its new buffer or the old one)
    export_gltf(char, live / "x.gltf", overwrite=True)
    assert _pair(live / "x.gltf") == old
    buffers = sorted(p.name for p in live.iterdir() if p.name != "x.gltf")
    assert buffers == [json.loads(old[0])["buffers"][0]["uri"]]


def test_overwrite_leaves_an_unrelated_bin_beside_the_gltf_alone(
        pca_character: Path, tmp_path: Path) -> None:
    char = load_character(pca_character)
    mine = tmp_path / "x.bin"
    mine.write_bytes(b"not a glTF buffer")
    export_gltf(char, tmp_path / "x.gltf")
    export_gltf(char, tmp_path / "x.gltf", targets="int16", overwrite=True)
    assert mine.read_bytes() == b"not a glTF buffer"
    assert len(list(tmp_path.glob("x.gltf.*.bin"))) == 1  # the replaced pair's buffer went


@pytest.mark.parametrize("name", ["x.gltf", "x.glb"])
def test_two_exports_to_one_target_without_overwrite_do_not_both_succeed(
        pca_character: Path, tmp_path: Path, name: str) -> None:
    """Both pass the early check; the second to take the folder's writer lock must refuse,
    naming the target and saying another writer wrote it."""
    char = load_character(pca_character)
    out = tmp_path / name
    import dynsurf.deploy.gltf_container as gc

    method = "write_glb" if name.endswith(".glb") else "write_gltf"
    real, started = getattr(gc.GltfBuilder, method), threading.Barrier(2, timeout=60)

    def both_checked(self: gc.GltfBuilder, path: Path, **kw: object) -> list[Path]:
        started.wait()  # both exports got past prepare_output before either writes
        return real(self, path, **kw)  # type: ignore[no-any-return]

    results: list[BaseException | None] = []

    def export() -> None:
        try:
            export_gltf(char, out)
            results.append(None)
        except BaseException as e:  # collected for the assertion
            results.append(e)

    setattr(gc.GltfBuilder, method, both_checked)
    try:
        threads = [threading.Thread(target=export) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
    finally:
        setattr(gc.GltfBuilder, method, real)
    errors = [e for e in results if e is not None]
    assert len(results) == 2 and len(errors) == 1, results
    assert isinstance(errors[0], OutputExistsError)
    assert str(out) in str(errors[0]) and "another dynsurf process" in str(errors[0])
    assert ".tmp" not in str(errors[0])


def _legacy_pair(char: object, folder: Path) -> tuple[Path, bytes]:
    """A .gltf as dynsurf wrote it before the pair fix: its buffer at `x.bin` (the JSON's
    uri "x.bin"), the same bytes. Returns (x.bin, its bytes)."""
    export_gltf(char, folder / "x.gltf")  # type: ignore[arg-type]
    doc = json.loads((folder / "x.gltf").read_text())
    named = folder / unquote(doc["buffers"][0]["uri"])
    named.rename(folder / "x.bin")
    doc["buffers"][0]["uri"] = "x.bin"
    (folder / "x.gltf").write_text(json.dumps(doc))
    return folder / "x.bin", (folder / "x.bin").read_bytes()


def test_overwrite_removes_the_x_bin_an_old_dynsurf_gltf_referenced(
        pca_character: Path, tmp_path: Path) -> None:
    """Regression (issue 16, weak): a `.gltf` from before the pair fix referenced `x.bin`;
    re-exporting it with --overwrite left that `x.bin` behind, unreferenced."""
    char = load_character(pca_character)
    legacy, _ = _legacy_pair(char, tmp_path)
    export_gltf(char, tmp_path / "x.gltf", targets="int16", overwrite=True)
    assert not legacy.exists()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["x.gltf", json.loads((tmp_path / "x.gltf").read_text())
                            ["buffers"][0]["uri"]])


@pytest.mark.parametrize("case", ["link", "hard link", "other size", "not dynsurf's",
                                  "other uri"])
def test_an_x_bin_not_provably_the_old_gltfs_own_stays(
        pca_character: Path, tmp_path: Path, case: str) -> None:
    char = load_character(pca_character)
    legacy, data = _legacy_pair(char, tmp_path)
    keep = legacy
    if case == "link":
        target = tmp_path / "elsewhere.bin"
        legacy.rename(target)
        legacy.symlink_to(target)
        keep = target
    elif case == "hard link":
        os.link(legacy, tmp_path / "shared.bin")
    elif case == "other size":
        legacy.write_bytes(data + b"\0\0\0\0")
    else:
        doc = json.loads((tmp_path / "x.gltf").read_text())
        if case == "not dynsurf's":
            doc["asset"]["generator"] = "someone else"
        else:
            doc["buffers"][0]["uri"] = "y.bin"
        (tmp_path / "x.gltf").write_text(json.dumps(doc))
    before = keep.read_bytes()
    export_gltf(char, tmp_path / "x.gltf", targets="int16", overwrite=True)
    assert os.path.lexists(legacy) and keep.read_bytes() == before
