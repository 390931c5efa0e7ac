"""A point cache and its template (`x.pc2` + `x.pc2.obj`, `.mdd` alike) are replaced as a
pair: a writer killed between any two of its renames leaves, once dynsurf next reads or
writes the cache, the old pair or the new one, never the new cache over the old template.
Regression (issue 16, weak): they were two separate atomic writes, so a kill between them
left the new cache beside the old template mesh."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.formats import read_sequence, template_path, write_sequence

REPO = Path(__file__).resolve().parents[2]

#: the child writes the new pair over the old one and dies (os._exit, like kill -9: no
#: clean-up runs) just before or just after its K-th rename into the output folder
_KILLED_CHILD = """
import os, sys
from pathlib import Path
import numpy as np
out, k, when = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
real, n = os.replace, [0]
def replace(src, dst, *a, **kw):
    if Path(dst).parent == out.parent:
        n[0] += 1
        if n[0] == k and when == "before":
            os._exit(9)
        real(src, dst, *a, **kw)
        print(Path(dst).name, file=sys.stderr, flush=True)  # renamed
        if n[0] == k:
            os._exit(9)
        return
    real(src, dst, *a, **kw)
os.replace = replace
from dynsurf.data.formats import write_sequence
v = np.load(sys.argv[4])
f = np.load(sys.argv[5])
write_sequence(out, v, f, overwrite=True)
os._exit(0)
"""


def _frames(scale: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    v = (rng.normal(size=(5, 12, 3)) * scale).astype(np.float32)
    f = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6], [6, 7, 8], [8, 9, 10], [9, 10, 11]],
                 np.int32)
    return v, f


def _pair(cache: Path) -> tuple[bytes, bytes]:
    return cache.read_bytes(), template_path(cache).read_bytes()


@pytest.mark.parametrize("suffix", [".pc2", ".mdd"])
@pytest.mark.parametrize(("kill_at", "when"), [(k, "after") for k in range(1, 5)]
                         + [(3, "before")])
def test_a_writer_killed_between_its_renames_leaves_the_old_pair_or_the_new(
        tmp_path: Path, suffix: str, kill_at: int, when: str) -> None:
    old_v, faces = _frames(1.0)
    new_v, _ = _frames(2.0)
    refs = {}
    for name, v in (("old", old_v), ("new", new_v)):
        (tmp_path / name).mkdir()
        write_sequence(tmp_path / name / f"x{suffix}", v, faces)
        refs[name] = _pair(tmp_path / name / f"x{suffix}")
    live = tmp_path / "live"
    live.mkdir()
    cache = live / f"x{suffix}"
    write_sequence(cache, old_v, faces)
    np.save(tmp_path / "v.npy", new_v)
    np.save(tmp_path / "f.npy", faces)
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([str(REPO / "src"), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", _KILLED_CHILD, str(cache), str(kill_at), when,
                        str(tmp_path / "v.npy"), str(tmp_path / "f.npy")], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 9, r.stderr  # it died where it was told to, not before
    renamed = r.stderr.split()
    assert len(renamed) == kill_at - (when == "before")
    # committed once the journal is in place: then the new pair, else the old one
    expected = "new" if f".x{suffix}.pair" in renamed else "old"
    # a dynsurf read of the pair finishes a committed pair first, and reads one whole pair
    got, got_faces, _ = read_sequence(cache, template_path(cache))
    assert _pair(cache) == refs[expected]
    np.testing.assert_array_equal(got, old_v if expected == "old" else new_v)
    np.testing.assert_array_equal(got_faces, faces)
    # the next export leaves nothing else in the folder
    write_sequence(cache, old_v, faces, overwrite=True)
    assert _pair(cache) == refs["old"]
    assert sorted(p.name for p in live.iterdir()) == sorted([cache.name, f"x{suffix}.obj"])


def test_a_forged_journal_is_refused_and_changes_nothing(tmp_path: Path) -> None:
    """The journal beside a cache is untrusted: one naming any other file is refused."""
    from dynsurf.data.formats.pair import journal_path
    from dynsurf.errors import InputError

    v, faces = _frames(1.0)
    cache = tmp_path / "x.pc2"
    write_sequence(cache, v, faces)
    victim = tmp_path / "precious.txt"
    victim.write_text("keep")
    before = _pair(cache)
    for doc in ('{"precious.txt": "x.pc2"}', '{".x.pc2.pair-1.pc2": "../y"}', '[1]', 'junk'):
        journal_path(cache).write_text(doc)
        with pytest.raises(InputError, match="journal"):
            read_sequence(cache, template_path(cache))
        assert victim.read_text() == "keep" and _pair(cache) == before
