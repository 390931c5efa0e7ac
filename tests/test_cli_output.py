"""The CLI's output conventions, checked on real subprocesses (stdout and stderr separated,
NO_COLOR=1, not a terminal) and in-process: results on stdout, warnings and progress on
stderr, no ANSI escapes, `--quiet` silent on a success, `--json -` on stdout, numeric options
refused when absurd, shell completion enabled."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.errors import InputError
from tests.synth import conftest as synth_fixtures

sample_model_and_graph = synth_fixtures.sample_model_and_graph
sample_character = synth_fixtures.sample_character

ESC = "\x1b"


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """`dynsurf ARGS` in a subprocess with NO_COLOR=1, stdout and stderr on separate pipes."""
    return subprocess.run(
        [sys.executable, "-m", "dynsurf.cli", *args], cwd=cwd, capture_output=True, text=True,
        timeout=180, env=dict(os.environ, NO_COLOR="1", COLUMNS="100"),
    )


def clean_success(r: subprocess.CompletedProcess[str]) -> list[str]:
    """A success: exit 0, no escape code anywhere, nothing on stderr; stdout's lines."""
    assert r.returncode == 0, r.stderr
    assert ESC not in r.stdout and ESC not in r.stderr, (r.stdout, r.stderr)
    assert r.stderr == "", r.stderr
    return r.stdout.splitlines()


@pytest.fixture(scope="module")
def warned_npz(low_res_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample's walk as an .npz with one degenerate face (an import warning)."""
    from dynsurf.data.dataset import Dataset
    from dynsurf.data.formats import write_sequence

    ds = Dataset.open(low_res_sample)
    s = ds.motion("walk")
    v = np.asarray(s.vertices) + np.asarray(s.root)[:, None, :]
    f = np.array(ds.faces)
    f[3] = [f[3, 0], f[3, 0], f[3, 1]]
    (p,) = write_sequence(tmp_path_factory.mktemp("npz") / "walk.npz", v, f, "npz")
    return p


@pytest.mark.slow
def test_results_on_stdout_warnings_on_stderr_and_no_escapes(
        warned_npz: Path, sample_character: Path, tmp_path: Path) -> None:
    r = cli("import", str(warned_npz), "-o", "ds", cwd=tmp_path)
    assert r.returncode == 0 and ESC not in r.stdout + r.stderr, r.stderr
    assert r.stdout.splitlines() == ["wrote ds: 1 motion(s), 38 frames, 1 warning(s)"]
    assert r.stderr.splitlines() == [
        "warning: walk: 1 degenerate face(s) (repeated corner or zero area in frame 0), e.g. "
        "face 3"]
    out = clean_success(cli("train", "ds", "-o", "model", "--codec", "pca", "--latent", "8",
                            cwd=tmp_path))
    assert len(out) == 1 and out[0].startswith("wrote model: pca latent 8")  # no bar on stdout
    r = cli("eval", "model", "ds", "--json", "-", cwd=tmp_path)
    assert r.returncode == 0 and ESC not in r.stdout + r.stderr, r.stderr
    figures = json.loads(r.stdout)  # stdout is the JSON alone
    assert figures["codec"] == "pca" and figures["sequences"]["walk"]["frames"] == 38
    assert "pca (latent 8) on ds" in r.stderr  # the table moved to stderr
    assert not (tmp_path / "-").exists()
    out = clean_success(cli("render", str(sample_character), "--script", "walk 1s", "-o",
                            "a.mp4", "--size", "32x24", "--export", "a.npz", cwd=tmp_path))
    assert out == ["exported 30 frames to a.npz",
                   "wrote a.mp4: 30 frames at 30 fps, 32x24, 0 transition(s)"]


@pytest.mark.slow
def test_graph_bundle_export_lines_go_to_stdout(sample_model_and_graph: tuple[Path, Path],
                                                low_res_sample: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    model, _ = sample_model_and_graph

    def lines(*args: str) -> list[str]:
        res = runner.invoke(app, list(args), color=False)
        assert res.exit_code == 0, (args, res.output, res.exception)
        assert res.stderr == "" and ESC not in res.stdout, (args, res.stderr)
        return res.stdout.splitlines()

    out = lines("graph", str(model), "-o", str(tmp_path / "graph"))
    assert out[0].startswith("model model: 4 motions") and out[-1].startswith("built in")
    out = lines("bundle", str(model), str(tmp_path / "graph"), "-o", str(tmp_path / "char"))
    assert len(out) == 1 and out[0].startswith(f"wrote {tmp_path / 'char'}: 4 motions")
    out = lines("export", str(low_res_sample), "-o", str(tmp_path / "walk.pc2"), "-f", "pc2",
                "--sequence", "walk")
    assert len(out) == 1 and out[0].startswith("wrote 1 motion(s) to")


@pytest.mark.slow
def test_quiet_verbs_print_nothing_on_success(low_res_sample: Path, tmp_path: Path) -> None:
    runner = CliRunner()

    def quiet(*args: str) -> None:
        res = runner.invoke(app, [*args, "--quiet"])
        assert res.exit_code == 0, (args, res.output, res.exception)
        assert res.stdout == "" and res.stderr == "", (args, res.stdout, res.stderr)

    t = str(tmp_path)
    quiet("export", str(low_res_sample), "-o", f"{t}/walk.npz", "-f", "npz", "--sequence",
          "walk")
    quiet("import", f"{t}/walk.npz", "-o", f"{t}/ds")
    quiet("train", f"{t}/ds", "-o", f"{t}/model", "--codec", "pca", "--latent", "8")
    quiet("eval", f"{t}/model", f"{t}/ds", "--json", f"{t}/e.json")
    quiet("graph", f"{t}/model", "-o", f"{t}/graph")
    quiet("bundle", f"{t}/model", f"{t}/graph", "-o", f"{t}/char")
    quiet("render", f"{t}/char", "--script", "walk 0.5s", "-o", f"{t}/a.gif", "--size",
          "32x24")
    quiet("sample", f"{t}/sample", "--clips", "walk", "--resolution", "low")
    assert json.loads((tmp_path / "e.json").read_text())["codec"] == "pca"
    assert (tmp_path / "a.gif").is_file() and (tmp_path / "sample" / "dataset.json").is_file()
    res = runner.invoke(app, ["demo", "--help"])
    assert "--quiet" in res.stdout  # demo takes it too (its run is too long for this test)


def _run_with_tty_stderr(args: list[str], cwd: Path) -> tuple[int, str, str]:
    """Run the CLI with stderr on a pseudo-terminal and stdout on a pipe."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "dynsurf.cli", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=slave, text=True,
                            env=dict(os.environ, NO_COLOR="1", COLUMNS="100"))
    os.close(slave)
    err = b""
    end = time.monotonic() + 180
    while time.monotonic() < end:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            err += chunk
        elif proc.poll() is not None:
            break
    os.close(master)
    out = proc.stdout.read() if proc.stdout else ""
    return proc.wait(timeout=30), out, err.decode(errors="replace")


@pytest.mark.slow
def test_progress_goes_to_a_terminal_stderr_only(sample_character: Path, tmp_path: Path) -> None:
    args = ["render", str(sample_character), "--script", "walk 2s, run 2s", "-o", "a.mp4",
            "--size", "64x48"]
    code, out, err = _run_with_tty_stderr(args, tmp_path)
    assert code == 0, err
    assert "synthesise" in err or "render" in err  # a bar was drawn on the terminal
    assert len(out.splitlines()) == 1 and out.startswith("wrote a.mp4: 120 frames at 30 fps")
    assert "\x1b[3" not in err  # no colour under NO_COLOR (cursor moves are the bar's own)
    code, out, err = _run_with_tty_stderr([*args, "--overwrite", "--quiet"], tmp_path)
    assert code == 0 and out == "" and err.strip() == "", (out, err)


@pytest.mark.parametrize("args, message", [
    (["train", "@DS", "-o", "@M", "--minutes", "-1"], "--minutes must be more than 0, got -1"),
    (["train", "@DS", "-o", "@M", "--minutes", "nan"], "--minutes must be more than 0, got nan"),
    (["train", "@DS", "-o", "@M", "--minutes", "0"], "--minutes must be more than 0, got 0"),
    (["train", "@DS", "-o", "@M", "--epochs", "0"], "--epochs must be at least 1, got 0"),
    (["train", "@DS", "-o", "@M", "--epochs", "-3"], "--epochs must be at least 1, got -3"),
    (["train", "@DS", "-o", "@M", "--latent", "0"], "--latent must be at least 1, got 0"),
    (["train", "@DS", "-o", "@M", "--batch-size", "0"], "--batch-size must be at least 1"),
    (["train", "@DS", "-o", "@M", "--seed", "-1"], "--seed must be at least 0, got -1"),
    (["train", "@DS", "-o", "@M", "--val-fraction", "nan"], "--val-fraction must be at least 0"),
    (["train", "@DS", "-o", "@M", "--val-fraction", "1"], "--val-fraction must be below 1"),
    (["eval", "@M", "@DS", "--hausdorff-frames", "-1"], "--hausdorff-frames must be at least 0"),
    (["graph", "@M", "-o", "@G", "--blend-max", "inf"], "--blend-max must be more than 0"),
    (["graph", "@M", "-o", "@G", "--blend-max", "1e9"], "--blend-max must be more than 0 and "
     "at most 60, got 1e+09"),
    (["graph", "@M", "-o", "@G", "--cyclic-factor", "nan"], "--cyclic-factor must be more than"),
    (["graph", "@M", "-o", "@G", "--max-cost", "-1"], "--max-cost must be more than 0"),
    (["import", "@X.npz", "-o", "@D", "--fps", "nan"], "--fps must be more than 0 and at most "
     "10000, got nan"),
    # a capture rate beyond values.CAPTURE_FPS fails before the input is read (it was refused
    # only by Dataset.build, after the whole input had been read)
    (["import", "@X.npz", "-o", "@D", "--fps", "20000"], "--fps must be more than 0 and at "
     "most 10000, got 20000"),
    (["import", "@X.npz", "-o", "@D", "--workers", "0"], "--workers must be at least 1"),
    (["sample", "@S", "--fps", "0"], "--fps must be more than 0 and at most 10000, got 0"),
    (["sample", "@S", "--fps", "inf"], "--fps must be more than 0 and at most 10000"),
    (["sample", "@S", "--seed", "-2"], "--seed must be at least 0, got -2"),
    (["demo", "--minutes", "-1"], "--minutes must be more than 0, got -1"),
    (["play", "@C", "--fps", "0"], "--fps must be between 1 and 240, got 0"),
    (["play", "@C", "--fps", "nan"], "--fps must be between 1 and 240, got nan"),
])
def test_absurd_numbers_are_refused_before_any_work(tmp_path: Path, args: list[str],
                                                    message: str) -> None:
    res = CliRunner().invoke(app, [a.replace("@", f"{tmp_path}/") for a in args])
    assert res.exit_code != 0 and isinstance(res.exception, InputError), res.output
    assert message in str(res.exception)
    assert sorted(tmp_path.iterdir()) == []  # nothing was made


@pytest.mark.slow
def test_errors_print_one_line_without_colour_under_no_color(tmp_path: Path) -> None:
    r = cli("train", "DS", "-o", "M", "--minutes", "-1", cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == "error: --minutes must be more than 0, got -1\n"


def test_shell_completion_is_enabled() -> None:
    runner = CliRunner()
    # the script `--show-completion` prints, asked for by name: `--show-completion` itself
    # detects the shell from the parent process, which fails where no shell started pytest
    res = runner.invoke(app, [], prog_name="dynsurf", env={"_DYNSURF_COMPLETE": "source_bash"})
    assert res.exit_code == 0 and "_DYNSURF_COMPLETE=complete_bash" in res.stdout
    res = runner.invoke(app, [], prog_name="dynsurf", env={
        "_DYNSURF_COMPLETE": "complete_bash", "COMP_WORDS": "dynsurf ren", "COMP_CWORD": "1"})
    assert res.stdout.split() == ["render"]
    res = runner.invoke(app, [], prog_name="dynsurf", env={
        "_DYNSURF_COMPLETE": "complete_bash", "COMP_WORDS": "dynsurf render --scr",
        "COMP_CWORD": "2"})
    assert res.stdout.split() == ["--script"]
    assert "--install-completion" in runner.invoke(app, ["--help"]).stdout
