"""`dynsurf demo --quick --headless`: every stage for real (sample, default codec, graph,
bundle, video), at the smallest honest settings: a 6-second training budget and a tiny video."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dynsurf.demo import DemoConfig, run_demo
from dynsurf.errors import InputError

pytestmark = pytest.mark.slow

SCRIPT = "walk 1s, run 1s, jump 10f"
SIZE = (96, 72)


def quick_config(out: Path) -> DemoConfig:
    return DemoConfig(out=out, quick=True, headless=True, minutes=0.1, script=SCRIPT,
                      video_size=SIZE)


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    out = tmp_path_factory.mktemp("demo") / "dynsurf-demo"
    result = run_demo(quick_config(out))
    return out, {n: r.status for n, r in result.stages.items()}


def test_first_run_builds_every_stage_in_the_documented_layout(demo_dir) -> None:
    import imageio.v2 as iio2

    from dynsurf.bundle import load_character
    from dynsurf.codec.registry import DEFAULT_CODEC
    from dynsurf.model.store import read_model_json

    out, statuses = demo_dir
    assert statuses == dict.fromkeys(("dataset", "model", "graph", "character", "video"), "built")
    for d in ("dataset", "model", "graph", "character"):
        assert (out / d).is_dir()
    ch = load_character(out / "character")
    assert {"walk", "run", "jump", "dance_a"} <= set(ch.motions)
    assert read_model_json(out / "model")["codec"]["name"] == DEFAULT_CODEC
    reader = iio2.get_reader(out / "demo.mp4")
    try:
        frame = reader.get_data(0)
        n = reader.count_frames()
    finally:
        reader.close()
    assert frame.shape[:2] == (SIZE[1], SIZE[0])
    assert n >= 2 * 30  # walk 1 s + run 1 s at 30 fps, then the jump
    rec = json.loads((out / "demo.json").read_text())
    assert rec["stages"]["model"]["params"]["minutes"] == 0.1


def test_second_run_reuses_everything(demo_dir) -> None:
    # how fast the cached run is (goal: seconds) is measured by benchmarks/demo_cache.py
    out, _ = demo_dir
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()
              and p.name != "demo.json"}
    result = run_demo(quick_config(out))
    assert {r.status for r in result.stages.values()} == {"cached"}
    assert {p: p.stat().st_mtime_ns for p in before} == before  # nothing rewritten


def test_the_cli_reuses_the_cache(demo_dir) -> None:
    out, _ = demo_dir
    r = subprocess.run(
        [sys.executable, "-m", "dynsurf.cli", "demo", "--quick", "--headless", "--out", str(out),
         "--minutes", "0.1", "--script", SCRIPT, "--size", f"{SIZE[0]}x{SIZE[1]}"],
        capture_output=True, text=True, timeout=120, env=dict(os.environ, COLUMNS="200"),
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("cached") == 5, r.stdout
    assert "demo.mp4" in r.stdout
    assert f"python3 -m http.server -b 127.0.0.1 -d {out / 'site'}" in r.stdout.replace("\n", "")


def test_the_cli_opens_the_viewer_on_the_cached_character(demo_dir) -> None:
    import signal
    import socket
    import urllib.request

    out, _ = demo_dir
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "dynsurf.cli", "demo", "--quick", "--out", str(out),
         "--minutes", "0.1", "--port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, COLUMNS="200", PYTHONUNBUFFERED="1"),
    )
    try:
        assert proc.stdout is not None
        lines = []
        while not any("dynsurf viewer: open" in x for x in lines):
            line = proc.stdout.readline()
            assert line, "".join(lines)
            lines.append(line)
        assert sum("cached" in x for x in lines) == 4, lines  # no video without --headless
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_changed_stage_rebuilds_it_and_what_depends_on_it(demo_dir) -> None:
    out, _ = demo_dir
    # someone rewrites the graph (same content, new file): the graph is no longer the one
    # recorded, so it is rebuilt, and so are the bundle and the video made from it
    manifest = out / "graph" / "graph.json"
    manifest.write_text(manifest.read_text())
    result = run_demo(quick_config(out))
    status = {n: r.status for n, r in result.stages.items()}
    assert status == {"dataset": "cached", "model": "cached", "graph": "built",
                      "character": "built", "video": "built"}
    assert "modified" in result.stages["graph"].reason
    assert result.stages["character"].reason == "its input changed"
    # a new parameter for the last stage rebuilds only that stage
    cfg = quick_config(out)
    cfg.script = "walk 1s"
    again = run_demo(cfg)
    assert [n for n, r in again.stages.items() if r.status == "built"] == ["video"]
    assert "script" in again.stages["video"].reason


def test_an_interrupted_training_is_trained_again(demo_dir) -> None:
    out, _ = demo_dir
    # what Ctrl-C during training leaves: the best model so far, recorded as interrupted
    rec_file = out / "demo.json"
    rec = json.loads(rec_file.read_text())
    rec["stages"]["model"]["interrupted"] = True
    rec_file.write_text(json.dumps(rec))
    result = run_demo(quick_config(out))
    assert result.stages["dataset"].status == "cached"
    assert result.stages["model"].reason == "its training was interrupted"
    assert all(result.stages[s].status == "built" for s in ("model", "graph", "character"))
    assert "interrupted" not in json.loads(rec_file.read_text())["stages"]["model"]


def test_refuses_a_directory_that_is_not_a_demo(tmp_path: Path) -> None:
    (tmp_path / "thesis.tex").write_text("precious")
    with pytest.raises(InputError, match="not a dynsurf demo directory"):
        run_demo(quick_config(tmp_path))
    assert (tmp_path / "thesis.tex").read_text() == "precious"
    with pytest.raises(InputError, match="--rebuild"):
        run_demo(DemoConfig(out=tmp_path / "new", rebuild=("everything",)))


def test_the_demo_writes_the_web_page_and_keeps_it_up_to_date(demo_dir) -> None:
    from dynsurf.deploy.site import read_site_marker

    out, _ = demo_dir
    site = out / "site"
    assert (site / "index.html").is_file() and (site / "character" / "character.json").is_file()
    marker = read_site_marker(site)
    assert marker["codec"] == json.loads((out / "character" / "character.json").read_text())[
        "codec"]["name"]
    # the same character: the site is left alone; the CLI says where it is and how to open it
    stamp = (site / "dynsurf-site.json").stat().st_mtime_ns
    result = run_demo(quick_config(out))
    assert result.site == site and result.site_status == "up to date"
    assert (site / "dynsurf-site.json").stat().st_mtime_ns == stamp
    # a rebuilt character gets a new site
    (out / "character" / "character.json").touch()
    result = run_demo(quick_config(out))
    assert result.stages["character"].status == "built" and result.site_status == "written"
    assert read_site_marker(site)["note"]["demo_character"] != marker["note"]["demo_character"]
