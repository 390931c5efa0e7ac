"""Shared artifacts are untrusted: a crafted or corrupt dataset, model, graph or character is
one DynsurfError naming the file, never a traceback, never a read or write outside its own
directory; `--overwrite` replaces only an output of the same kind; output-path OS errors and
library errors reach the CLI as one line; the viewer refuses foreign WebSocket origins and
bad ports. Everything runs on a tiny synthetic pipeline (tests/_artifacts.py)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import sys
import threading
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynsurf.errors import (
    DynsurfError,
    FormatError,
    InvalidValueError,
    OutputError,
    OutputExistsError,
    UnknownNameError,
)
from tests._artifacts import Artifacts, build_artifacts, copy_artifact

MANIFESTS = {"dataset": "dataset.json", "model": "model.json", "graph": "graph.json",
             "character": "character.json"}


@pytest.fixture(scope="module")
def art(tmp_path_factory: pytest.TempPathFactory) -> Artifacts:
    """Built once per module; tests copy what they change."""
    return build_artifacts(tmp_path_factory.mktemp("artifacts"))


def open_artifact(kind: str, path: Path) -> None:
    """Open an artifact the way the verbs do, reading every payload, and describe it."""
    if kind == "dataset":
        from dynsurf.data.dataset import Dataset, describe

        ds = Dataset.open(path)
        for name in ds.motion_names:
            np.asarray(ds.motion(name).vertices)
        describe(path)
    elif kind == "model":
        from dynsurf.model.store import describe, load_model

        load_model(path)
        describe(path)
    elif kind == "graph":
        from dynsurf.graph.store import describe, load_graph

        load_graph(path)
        describe(path)
    else:
        from dynsurf.bundle import describe, load_character

        load_character(path)
        describe(path)


def edit_json(path: Path, change: Callable[[dict[str, Any]], None]) -> None:
    d = json.loads(path.read_text())
    change(d)
    path.write_text(json.dumps(d))


def rehash(bundle: Path) -> None:
    """Re-record sizes and hashes after a deliberate change (an attacker can do this too)."""
    from dynsurf.bundle import _sha256

    def fix(d: dict[str, Any]) -> None:
        for rel, info in d["files"].items():
            p = bundle / rel
            if p.is_file() and not p.is_symlink():
                info["bytes"], info["sha256"] = p.stat().st_size, _sha256(p)

    edit_json(bundle / "character.json", fix)


def run_cli(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str]:
    """`dynsurf ARGS` through the real entry point (dynsurf.cli.main and its error handler),
    in this process; returns (exit status, stdout + stderr)."""
    from dynsurf.cli import main

    old = sys.argv
    sys.argv = ["dynsurf", *map(str, args)]
    code: int = 0
    try:
        main()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = old
    out = capsys.readouterr()
    return code, out.out + out.err


def assert_one_line_error(code: int, out: str, *needles: str) -> None:
    assert code == 2, out
    assert "Traceback" not in out, out
    err = [line for line in out.splitlines() if line.startswith("error:")]
    assert len(err) == 1, out
    for n in needles:
        assert n in err[0], out


@contextlib.contextmanager
def unwritable_dir(tmp_path: Path) -> Iterator[Path]:
    """A directory this process cannot create entries in: a 0555 folder, or (as root, whom
    permissions do not stop) /sys, where creating anything fails with EPERM/EACCES."""
    if os.geteuid() == 0:
        yield Path("/sys")
        return
    d = tmp_path / "read-only"
    d.mkdir()
    d.chmod(0o555)
    try:
        yield d
    finally:
        d.chmod(0o755)


# ------------------------------------------------------------------ names that become paths
@pytest.mark.slow
def test_dataset_sequence_name_with_dotdot_is_refused_and_export_writes_nothing_outside(
        art: Artifacts, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from dynsurf.data.dataset import Dataset

    ds = copy_artifact(art.dataset, tmp_path / "ds")
    (ds / "sequences" / "walk").rename(ds / "sequences" / "x")
    edit_json(ds / "dataset.json", lambda d: d["sequences"][0].update(name="../../escaped"))
    with pytest.raises(FormatError, match=r"sequences\[0\]\.name: '\.\./\.\./escaped'"):
        Dataset.open(ds)
    out = tmp_path / "a" / "b" / "out"
    code, text = run_cli(capsys, "export", ds, "-o", out, "--format", "npz")
    assert_one_line_error(code, text, "dataset.json")
    assert not (tmp_path / "escaped.npz").exists() and not (tmp_path / "a").exists()


@pytest.mark.parametrize("kind,edit", [
    ("model", lambda d: d["sequences"][1].update(name="../evil")),
    ("model", lambda d: d["sequences"][1].update(name="walk")),  # twice the same key
    ("model", lambda d: d["split"].update(holdout=["/etc/passwd"])),
    ("graph", lambda d: d["motions"][0].update(name="/abs")),
    ("graph", lambda d: d["motions"][1].update(offset=7)),
    ("character", lambda d: d["motions"][0].update(name="..")),
])
def test_names_in_model_graph_character_are_checked(art: Artifacts, tmp_path: Path, kind: str,
                                                    edit: Callable[[dict[str, Any]], None]
                                                    ) -> None:
    p = copy_artifact(art.of(kind), tmp_path / kind)
    edit_json(p / MANIFESTS[kind], edit)
    with pytest.raises(FormatError, match=MANIFESTS[kind]):
        open_artifact(kind, p)


# ------------------------------------------------------------------ character payload paths
@pytest.mark.parametrize("entry", ["../secret.bin", "/etc/passwd", "graph/../../secret.bin",
                                   "./latents.npz", ".hidden"])
def test_character_file_entries_must_stay_inside(art: Artifacts, tmp_path: Path,
                                                 entry: str) -> None:
    from dynsurf.bundle import load_character

    secret = tmp_path / "secret.bin"
    secret.write_bytes(b"s" * 12345)
    c = copy_artifact(art.character, tmp_path / "inner" / "c.character")

    def add(d: dict[str, Any]) -> None:
        d["files"][entry] = {"sha256": "0" * 64, "bytes": 1, "role": "other"}

    edit_json(c / "character.json", add)
    with pytest.raises(FormatError) as e:
        load_character(c)
    assert "12345" not in str(e.value)  # the size of the outside file is not leaked
    assert "is not a path inside the artifact" in str(e.value)


def test_character_symlink_out_of_the_bundle_is_refused(art: Artifacts, tmp_path: Path) -> None:
    from dynsurf.bundle import load_character

    c = copy_artifact(art.character, tmp_path / "c.character")
    outside = tmp_path / "elsewhere.npz"
    (c / "latents.npz").rename(outside)
    (c / "latents.npz").symlink_to(outside)  # same bytes, same hash: only the link is wrong
    with pytest.raises(FormatError, match="symbolic link"):
        load_character(c)


def test_character_payload_not_listed_is_refused(art: Artifacts, tmp_path: Path) -> None:
    from dynsurf.bundle import load_character

    c = copy_artifact(art.character, tmp_path / "c.character")
    edit_json(c / "character.json", lambda d: d["files"].pop("latents.npz"))
    with pytest.raises(FormatError, match="latents.npz: not listed in character.json"):
        load_character(c, verify=False)
    (c / "latents.npz").unlink()  # gone and unlisted: the loader needs it, so still refused
    with pytest.raises(FormatError, match="does not list 'latents.npz'"):
        load_character(c, verify=False)
    c2 = copy_artifact(art.character, tmp_path / "c2.character")
    (c2 / "codec" / "extra.npz").write_bytes(b"PK")  # a stray payload beside the codec
    with pytest.raises(FormatError, match="extra.npz: not listed"):
        load_character(c2)


# ------------------------------------------------------------------ field types and ranges
BAD_FPS = [math.nan, math.inf, 0, -25.0, "30", None, True, 1e9]


@pytest.mark.parametrize("kind", list(MANIFESTS))
@pytest.mark.parametrize("fps", BAD_FPS, ids=repr)
def test_bad_fps_is_refused_by_every_artifact(art: Artifacts, tmp_path: Path, kind: str,
                                              fps: object) -> None:
    p = copy_artifact(art.of(kind), tmp_path / kind)
    edit_json(p / MANIFESTS[kind], lambda d: d.update(fps=fps))
    with pytest.raises(FormatError, match=r"fps"):
        open_artifact(kind, p)


@pytest.mark.parametrize("edit,field", [
    (lambda d: d.update(files=list(d["files"])), "files"),
    (lambda d: d.update(fps="30"), "fps"),
    (lambda d: d.update(fps=0), "fps"),
    (lambda d: d["motions"][0].update(frames="60"), "motions[0].frames"),
    (lambda d: d.update(up_axis="w"), "up_axis"),
    (lambda d: d.update(motions={}), "motions"),
    (lambda d: d.update(latent_dim=-4), "latent_dim"),
    (lambda d: d["files"]["latents.npz"].update(bytes="many"), "bytes"),
    (lambda d: d.update(codec="pca"), "codec"),
])
def test_malformed_character_json_names_the_field(art: Artifacts, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str],
                                                  edit: Callable[[dict[str, Any]], None],
                                                  field: str) -> None:
    c = copy_artifact(art.character, tmp_path / "c.character")
    edit_json(c / "character.json", edit)
    code, out = run_cli(capsys, "info", c)
    assert_one_line_error(code, out, "character.json", field)


def test_truncated_graph_npz_is_a_format_error(art: Artifacts, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from dynsurf.graph.store import load_graph

    g = copy_artifact(art.graph, tmp_path / "g")
    data = (g / "graph.npz").read_bytes()
    (g / "graph.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="graph.npz: unreadable"):
        load_graph(g)
    code, out = run_cli(capsys, "info", g)
    assert_one_line_error(code, out, "graph.npz")


def test_graph_npz_with_out_of_range_edges_is_refused(art: Artifacts, tmp_path: Path) -> None:
    from dynsurf.graph.store import load_graph

    g = copy_artifact(art.graph, tmp_path / "g")
    with np.load(g / "graph.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["edge_warp_u"] = arrays["edge_warp_u"] + 10_000  # blends read far outside
    with open(g / "graph.npz", "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(FormatError, match="warp offsets outside"):
        load_graph(g)


def test_info_on_a_corrupt_character_fails(art: Artifacts, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    c = copy_artifact(art.character, tmp_path / "c.character")
    code, out = run_cli(capsys, "info", c)
    assert code == 0 and "verified" in out, out
    blob = bytearray((c / "roots.npz").read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    (c / "roots.npz").write_bytes(bytes(blob))
    code, out = run_cli(capsys, "info", c)
    assert_one_line_error(code, out, "roots.npz", "SHA-256")


def test_manifest_oddities_are_format_errors(art: Artifacts, tmp_path: Path) -> None:
    from dynsurf.data.dataset import Dataset

    ds = copy_artifact(art.dataset, tmp_path / "ds")
    for raw in (b"\xff\xfe not utf-8", b"[" * 100_000, b'{"format": "dynsurf.dataset"',
                b"", b'"a string"'):
        (ds / "dataset.json").write_bytes(raw)
        with pytest.raises(FormatError, match="dataset.json"):
            Dataset.open(ds)


# ------------------------------------------------------------------ --overwrite is safe
def make_thesis(tmp_path: Path) -> Path:
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("months of work")
    return thesis


def verb_args(art: Artifacts, verb: str, out: Path) -> list[object]:
    return {
        "import": ["import", art.capture, "-o", out, "--overwrite"],
        "train": ["train", art.dataset, "-o", out, "--codec", "pca", "--latent", "4",
                  "--overwrite"],
        "graph": ["graph", art.model, "-o", out, "--overwrite"],
        "bundle": ["bundle", art.model, art.graph, "-o", out, "--overwrite"],
        "export": ["export", art.dataset, "-o", out, "--format", "npz", "--overwrite"],
        "export-obj": ["export", art.dataset, "-o", out, "--format", "obj", "--sequence",
                       "walk", "--overwrite"],
        "eval": ["eval", art.model, art.dataset, "--report", out],
        "render": ["render", art.character, "-o", out, "--script", "walk 0.1s", "--size",
                   "32x32", "--overwrite"],
    }[verb]


VERBS = ["import", "train", "graph", "bundle", "export", "export-obj", "eval", "render"]


@pytest.mark.parametrize("verb", VERBS)
def test_overwrite_never_deletes_a_foreign_folder(art: Artifacts, tmp_path: Path, verb: str,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    thesis = make_thesis(tmp_path)
    code, out = run_cli(capsys, *verb_args(art, verb, thesis))
    assert_one_line_error(code, out, str(thesis), "refusing to replace it", "nothing was deleted")
    assert (thesis / "chapter1.tex").read_text() == "months of work"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis"]  # no temporaries either


@pytest.mark.parametrize("verb", ["import", "train", "graph", "bundle"])
def test_overwrite_refuses_another_artifact_kind_and_a_file(
        art: Artifacts, tmp_path: Path, verb: str, capsys: pytest.CaptureFixture[str]) -> None:
    other = copy_artifact(art.graph if verb != "graph" else art.model, tmp_path / "other")
    before = sorted(p.name for p in other.iterdir())
    code, out = run_cli(capsys, *verb_args(art, verb, other))
    assert_one_line_error(code, out, "of another kind")
    assert sorted(p.name for p in other.iterdir()) == before
    f = tmp_path / "notes.txt"
    f.write_text("keep")
    code, out = run_cli(capsys, *verb_args(art, verb, f))
    assert_one_line_error(code, out, "a regular file")
    assert f.read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "other"]


@pytest.mark.slow
@pytest.mark.parametrize("verb", ["train", "graph", "bundle", "export", "eval"])
def test_overwrite_replaces_the_same_kind_and_leaves_nothing_behind(
        art: Artifacts, tmp_path: Path, verb: str, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()  # an empty directory may always be replaced
    for _ in range(2):  # then the output of the first run
        code, text = run_cli(capsys, *verb_args(art, verb, out))
        assert code == 0, text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no .out.old-PID, no .tmp


def test_atomic_dir_puts_the_old_version_back_when_the_rename_fails(tmp_path: Path) -> None:
    from dynsurf.atomic import swap_into_place

    old = tmp_path / "old"
    old.mkdir()
    (old / "a").write_text("previous")
    missing = tmp_path / ".never-built.tmp"  # the rename of a vanished build dir fails
    with pytest.raises(OutputError, match="cannot be written"):
        swap_into_place(missing, old)
    assert (old / "a").read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old"]


# ------------------------------------------------------------------ output-path OS errors
def output_verbs(art: Artifacts, out: Path) -> dict[str, list[object]]:
    return {
        "import": ["import", art.capture, "-o", out],
        "export": ["export", art.dataset, "-o", out, "--format", "npz"],
        "export-one": ["export", art.dataset, "-o", out.with_suffix(".npz"), "--format", "npz",
                       "--sequence", "walk"],
        "eval-json": ["eval", art.model, art.dataset, "--json", out.with_suffix(".json")],
        "eval-report": ["eval", art.model, art.dataset, "--report", out],
        "render": ["render", art.character, "-o", out.with_suffix(".gif"), "--script",
                   "walk 0.1s", "--size", "32x32"],
        "train": ["train", art.dataset, "-o", out, "--codec", "pca", "--latent", "4"],
        "bundle": ["bundle", art.model, art.graph, "-o", out],
    }


@pytest.mark.parametrize("verb", ["import", "export", "export-one", "eval-json", "eval-report",
                                  "render", "train", "bundle"])
def test_output_under_a_regular_file_is_one_line(art: Artifacts, tmp_path: Path, verb: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "plain.txt"
    f.write_text("x")
    code, out = run_cli(capsys, *output_verbs(art, f / "sub" / "out")[verb])
    assert_one_line_error(code, out, str(f), "regular file")
    assert f.read_text() == "x"


@pytest.mark.parametrize("verb", ["import", "export", "export-one", "eval-json", "eval-report",
                                  "render"])
def test_output_in_an_unwritable_directory_is_one_line(art: Artifacts, tmp_path: Path,
                                                       verb: str,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    with unwritable_dir(tmp_path) as ro:
        code, out = run_cli(capsys, *output_verbs(art, ro / "dynsurf-test-out")[verb])
    assert_one_line_error(code, out, str(ro), "cannot be written")


def test_existing_output_message_names_the_path_once(art: Artifacts, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    from dynsurf.view.video import write_image

    out = tmp_path / "out.png"
    out.write_bytes(b"x")
    with pytest.raises(OutputExistsError) as e:
        write_image(out, np.zeros((16, 16, 3), np.uint8))
    assert str(e.value) == f"{out}: already exists" and isinstance(e.value, FileExistsError)
    assert "--" not in str(e.value)  # library messages do not name CLI flags
    code, text = run_cli(capsys, "export", art.dataset, "-o", out, "--format", "npz")
    assert_one_line_error(code, text, "already exists")
    assert text.count(str(out)) == 1
    # several motions export to a folder, and --overwrite would refuse this file: no hint
    # saying it replaces it (tests/test_refusal_messages.py: the hint where it does)
    assert "--overwrite" not in text


# ------------------------------------------------------------------ the error family
def test_library_errors_are_dynsurf_errors_and_keep_their_builtin(art: Artifacts,
                                                                  tmp_path: Path) -> None:
    from dynsurf.atomic import atomic_dir
    from dynsurf.data.centre import centre
    from dynsurf.data.dataset import Dataset
    from dynsurf.data.formats import write_sequence
    from dynsurf.graph.store import load_graph, save_graph
    from dynsurf.metrics import vertex_errors

    cases: list[tuple[Callable[[], object], type[BaseException]]] = [
        (lambda: centre(np.zeros((3, 4))), ValueError),
        (lambda: vertex_errors(np.zeros((2, 3, 3)), np.zeros((2, 4, 3))), ValueError),
        (lambda: Dataset.open(art.dataset).motion("nope"), KeyError),
        (lambda: load_graph(art.graph).motion_index("nope"), KeyError),
        (lambda: load_graph(art.graph).motion_of(10**6), IndexError),
        (lambda: atomic_dir(art.dataset).__enter__(), FileExistsError),
        (lambda: save_graph(load_graph(art.graph), art.graph), FileExistsError),
        (lambda: write_sequence(art.capture, np.zeros((2, 3, 3)), np.zeros((1, 3)), "npz"),
         FileExistsError),
        (lambda: Dataset.build(tmp_path / "d", np.zeros((1, 3)), 3, fps=math.nan).__enter__(),
         ValueError),
    ]
    for call, builtin in cases:
        with pytest.raises(DynsurfError) as e:
            call()
        assert isinstance(e.value, builtin), (e.value, builtin)
    assert issubclass(UnknownNameError, KeyError) and issubclass(InvalidValueError, ValueError)
    assert str(UnknownNameError("no motion 'x'")) == "no motion 'x'"  # not KeyError's quotes


def test_cli_turns_a_stray_os_error_into_one_line(art: Artifacts, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """An OS error no library call anticipated (a 300-character file name: ENAMETOOLONG from
    a plain `exists()`) is still one line naming the path (cli.main's last resort) -- by its
    start and end: a path that long is shortened in the message, not echoed whole."""
    long = tmp_path / ("a" * 300)
    code, out = run_cli(capsys, "info", long)
    assert_one_line_error(code, out, str(long)[:120], "characters]", "too long")
    assert str(long) not in out
    code, out = run_cli(capsys, "export", art.dataset, "-o", long, "--format", "npz")
    assert_one_line_error(code, out, str(long)[:120], "characters]",
                          "cannot be written: file name too long")


# ------------------------------------------------------------------ the viewer
@pytest.mark.slow
def test_viewer_refuses_a_foreign_websocket_origin(art: Artifacts) -> None:
    import viser
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    from dynsurf.view.viewer import Viewer
    from dynsurf.view.viewer_source import open_source

    viewer = Viewer(open_source(art.character), port=0)
    port = viewer.port
    proto = [f"viser-v{viser.__version__}"]

    def first_message(url: str, **kw: Any) -> bytes | str | int:
        with connect(url, subprotocols=proto, open_timeout=20, **kw) as ws:  # type: ignore[arg-type]
            try:
                return ws.recv(timeout=20)
            except ConnectionClosed as e:
                assert e.rcvd is not None
                return e.rcvd.code

    try:
        own = f"ws://127.0.0.1:{port}"
        assert isinstance(first_message(own, origin=f"http://127.0.0.1:{port}"), bytes)
        assert isinstance(first_message(own), bytes)  # no Origin: not a browser
        assert first_message(own, origin="https://evil.example") == 1008
        assert first_message(own, origin=f"http://127.0.0.1:{port + 1}") == 1008
        rebound = socket.create_connection(("127.0.0.1", port))  # DNS rebinding
        assert first_message(f"ws://evil.example:{port}", sock=rebound,
                             origin=f"http://evil.example:{port}") == 1008
    finally:
        viewer.stop()


def _run_with_deadline(capsys: pytest.CaptureFixture[str], args: list[object],
                       seconds: float = 60) -> tuple[int, str]:
    """run_cli in a thread: a hang (the old behaviour) fails the test instead of the session."""
    result: list[tuple[int, str]] = []
    t = threading.Thread(target=lambda: result.append(run_cli(capsys, *args)), daemon=True)
    t.start()
    t.join(seconds)
    assert result, f"dynsurf {' '.join(map(str, args))} still running after {seconds} s"
    return result[0]


@pytest.mark.parametrize("opts,needle", [
    (["--port", "70000"], "port 70000 is out of range"),
    (["--port", "-5"], "port -5 is out of range"),
    (["--host", "8.8.8.8"], "not an address of this machine"),
])
def test_play_with_a_bad_port_or_host_exits(art: Artifacts, capsys: pytest.CaptureFixture[str],
                                            opts: list[str], needle: str) -> None:
    code, out = _run_with_deadline(capsys, ["play", art.character, *opts])
    assert_one_line_error(code, out, needle)


def test_play_when_no_port_is_free_exits(art: Artifacts,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    from dynsurf.view.viewer import ViewerStartError, bind_port

    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", 65535))
        except OSError:
            pytest.skip("port 65535 is in use by something else")
        s.listen()
        with pytest.raises(ViewerStartError, match="ports 65535-65535 are all in use"):
            bind_port("127.0.0.1", 65535)
        code, out = _run_with_deadline(capsys, ["play", art.character, "--port", "65535"])
        assert_one_line_error(code, out, "all in use")
        taken = s.getsockname()[1]
    with socket.socket() as s2:
        s2.bind(("127.0.0.1", 0))
        s2.listen()
        p = s2.getsockname()[1]
        if p < 65535:
            assert bind_port("127.0.0.1", p) > p  # a taken port moves on to a free one
    assert taken == 65535


def _lying_header(path: Path) -> None:
    """Rewrite a .npy's header to declare about 10 PiB (the data stays tiny)."""
    raw = path.read_bytes()
    head_end = raw.index(b"\n") + 1
    header = raw[:head_end].decode("latin1")
    start = header.index("'shape': (") + len("'shape': (")
    first = header[start:].split(",")[0].split(")")[0]
    new = header[:start] + str(10**15) + header[start + len(first):]
    new = new.rstrip("\n").rstrip(" ")
    pad = head_end - len(new) - 1
    assert pad >= 0
    path.write_bytes(new.encode("latin1") + b" " * pad + b"\n" + raw[head_end:])


@pytest.mark.parametrize("kind,rel", [
    ("dataset", "sequences/walk/root.npy"), ("dataset", "faces.npy"),
    ("model", "faces.npy"), ("model", "latents.npz"), ("graph", "graph.npz"),
    ("character", "roots.npz"), ("character", "codec/decoder.npz"),
])
def test_array_headers_declaring_petabytes_are_refused(art: Artifacts, tmp_path: Path,
                                                       kind: str, rel: str) -> None:
    p = copy_artifact(art.of(kind), tmp_path / kind)
    target = p / rel
    if target.suffix == ".npy":
        _lying_header(target)
    else:
        work = tmp_path / "members"
        with zipfile.ZipFile(target) as zf:
            zf.extractall(work)
            names = zf.namelist()
        _lying_header(work / names[0])
        with zipfile.ZipFile(target, "w") as zf:
            for n in names:
                zf.write(work / n, n)
    if kind == "character":
        rehash(p)
    with pytest.raises(FormatError, match="declares a|not a NumPy array"):
        open_artifact(kind, p)


def test_info_on_a_model_with_truncated_latents_fails(art: Artifacts, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    m = copy_artifact(art.model, tmp_path / "m")
    data = (m / "latents.npz").read_bytes()
    (m / "latents.npz").write_bytes(data[:100])
    code, out = run_cli(capsys, "info", m)
    assert_one_line_error(code, out, "latents.npz")


@pytest.mark.parametrize("fps", ["0", "nan", "-5", "1e12"])
def test_play_with_a_bad_fps_exits(art: Artifacts, capsys: pytest.CaptureFixture[str],
                                   fps: str) -> None:
    code, out = _run_with_deadline(capsys, ["play", art.character, "--fps", fps, "--port", "0"])
    assert_one_line_error(code, out, f"--fps must be between 1 and 240, got {float(fps):g}")


def test_mismatch_messages_name_each_path_once(art: Artifacts, tmp_path: Path) -> None:
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.dataset import Dataset
    from dynsurf.errors import InputError, TopologyMismatchError
    from dynsurf.model.store import load_model
    from dynsurf.model.train import train_model
    from tests._artifacts import grid_mesh, wave

    other = train_model(art.dataset, tmp_path / "other", codec_name="pca",
                        config=FitConfig(latent_dim=3, seed=1))
    with pytest.raises(InputError) as e:
        build_bundle(other, art.graph, tmp_path / "c.character")
    assert str(e.value).count(str(art.graph)) == 1, str(e.value)
    base, faces = grid_mesh(5)
    with Dataset.build(tmp_path / "small", faces, len(base)) as ds:
        ds.append_motion("a", wave(base, 4, 1.0))
    with pytest.raises(TopologyMismatchError) as e2:
        load_model(art.model).check_dataset(Dataset.open(tmp_path / "small"))
    assert str(e2.value).count(str(tmp_path / "small")) == 1, str(e2.value)


def test_symbolic_links_in_shared_inputs_are_not_followed(art: Artifacts, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    """A link planted in a shared graph or dataset must not pull an outside file in: not into
    a character built from the graph, not into a dataset appended to."""
    secret = tmp_path / "secret.txt"
    secret.write_text("private key")
    g = copy_artifact(art.graph, tmp_path / "g")
    (g / "notes.txt").symlink_to(secret)
    code, out = run_cli(capsys, "bundle", art.model, g, "-o", tmp_path / "c.character")
    assert code == 0, out
    shipped = [p for p in (tmp_path / "c.character").rglob("*") if p.is_file()]
    assert all("private key" not in p.read_text(errors="replace") for p in shipped)
    assert sorted(p.name for p in (tmp_path / "c.character" / "graph").iterdir()) == [
        "graph.json", "graph.npz"]
    ds = copy_artifact(art.dataset, tmp_path / "ds")
    (ds / "sequences" / "walk" / "notes.txt").symlink_to(secret)
    code, out = run_cli(capsys, "import", art.capture, "-o", ds, "--append", "--name", "more")
    assert_one_line_error(code, out, "notes.txt", "symbolic link")
    assert (ds / "sequences" / "walk" / "notes.txt").is_symlink()  # the dataset is untouched


def test_a_folder_with_a_manifest_among_other_files_is_not_replaced(
        art: Artifacts, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A copy of model.json does not make a thesis folder a model."""
    thesis = make_thesis(tmp_path)
    (thesis / "model.json").write_bytes((art.model / "model.json").read_bytes())
    code, out = run_cli(capsys, *verb_args(art, "train", thesis))
    assert_one_line_error(code, out, "model.json but also other files")
    assert (thesis / "chapter1.tex").read_text() == "months of work"


def test_graph_report_under_a_file_fails_before_the_build(art: Artifacts, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    f = tmp_path / "plain.txt"
    f.write_text("x")
    code, out = run_cli(capsys, "graph", art.model, "-o", tmp_path / "g", "--report",
                        f / "rep")
    assert_one_line_error(code, out, "regular file")
    assert not (tmp_path / "g").exists()  # refused before building anything


def test_append_keeps_a_dataset_with_other_files(art: Artifacts, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """The stricter --overwrite rule does not stop `import --append` on a dataset that holds
    a user's own file: it is carried along."""
    ds = copy_artifact(art.dataset, tmp_path / "ds")
    (ds / "README.txt").write_text("notes")
    code, out = run_cli(capsys, "import", art.capture, "-o", ds, "--append", "--name", "more")
    assert code == 0, out
    assert (ds / "README.txt").read_text() == "notes"
    from dynsurf.data.dataset import Dataset

    assert Dataset.open(ds).motion_names == ["walk", "run", "more"]
