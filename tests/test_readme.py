"""The README's shell blocks, run as a user runs them: in a new shell (no dynsurf on PATH, a
fresh empty folder) after the Quickstart's install, top to bottom, as written except where a
line would take minutes or never end:

- the install-and-demo line is the one thing not run: this test runs inside that very install
  (its `.venv` is the interpreter running the tests, substituted in `source
  .venv/bin/activate`), and the demo has its own tests (tests/test_demo.py);
- `bash scripts/test.sh` is CI itself (it runs this test);
- smaller sizes only through the flags the README documents: `--minutes 0.1` for `dynsurf
  train`, `--size 96x72 --fps 10` for `dynsurf render`, `--size 96x72` for `dynsurf drive`;
- the two servers (`dynsurf play`, `python3 -m http.server`) run in the background on free
  ports, are asked for their page and stopped once it answers (they run until Ctrl-C).

A rule that no longer matches a README line fails the test, so the README and this test
change together."""

from __future__ import annotations

import os
import re
import shlex
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def shell_blocks(text: str) -> list[list[str]]:
    """The lines of every ```bash block, in order (continuation lines joined)."""
    blocks, current = [], None
    for line in text.splitlines():
        if current is None:
            if line.strip() in ("```bash", "```sh", "```shell"):
                current = []
        elif line.strip() == "```":
            blocks.append(current)
            current = None
        elif current and current[-1].endswith("\\"):
            current[-1] = current[-1][:-1] + line
        else:
            current.append(line)
    return blocks


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


_WAIT = ("python3 -c 'import sys, time, urllib.request as u\n"
         "for _ in range(240):\n"
         "    try: sys.exit(0 if sys.argv[2].encode() in u.urlopen(sys.argv[1], timeout=5).read()"
         " else 3)\n"
         "    except OSError: time.sleep(0.5)\n"
         "sys.exit(4)' ")


def _server(line: str, url: str, needle: str) -> str:
    """Run `line` in the background, wait until `url` serves a page holding `needle`, stop it
    as Ctrl-C does."""
    return (f"{line} > server.log 2>&1 & pid=$!\n"
            f"{_WAIT}{url} {shlex.quote(needle)} || {{ cat server.log; kill $pid; exit 5; }}\n"
            "kill -TERM $pid; wait $pid || true")  # a script's background jobs ignore SIGINT


def script_of(blocks: list[list[str]], venv: Path) -> tuple[str, list[str]]:
    """The bash script the test runs, and the README lines it ran (after substitution)."""
    play_port, site_port = _free_port(), _free_port()
    rules: list[tuple[str, object]] = [
        (r"^python3 -m venv .venv && .venv/bin/pip install", None),  # this very install
        (r"^bash scripts/test\.sh", None),  # CI itself
        (r"^source \.venv/bin/activate", lambda s: s.replace(".venv", shlex.quote(str(venv)), 1)),
        (r"^dynsurf train .*--minutes 2\b", lambda s: s.replace("--minutes 2", "--minutes 0.1")),
        (r"^dynsurf render ", lambda s: s.split("#")[0].rstrip() + " --size 96x72 --fps 10"),
        (r"^dynsurf drive ", lambda s: s.split("   #")[0].rstrip() + " --size 96x72"),
        (r"^dynsurf play ", lambda s: _server(f"{s.split('#')[0].rstrip()} --port {play_port}",
                                               f"http://127.0.0.1:{play_port}/", "<html")),
        (r"^python3 -m http\.server -b 127\.0\.0\.1 -d (\S+) 8000",
         lambda s: _server(s.split("#")[0].rstrip().replace(" 8000", f" {site_port}"),
                           f"http://127.0.0.1:{site_port}/", "dynsurf character")),
    ]
    used = [0] * len(rules)
    lines, ran = ["set -euo pipefail"], []
    for block in blocks:
        for raw in block:
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            for k, (pattern, action) in enumerate(rules):
                if re.search(pattern, line):
                    used[k] += 1
                    line = action(line) if callable(action) else ""  # type: ignore[assignment]
                    break
            if line:
                lines += [f"echo {shlex.quote('+ ' + raw.strip())} >&2", line]
                ran.append(line)
    unused = [rules[k][0] for k, n in enumerate(used) if n == 0]
    assert not unused, f"README lines this test expects are gone: {unused}"
    return "\n".join(lines) + "\n", ran


def test_blocks_are_found() -> None:
    blocks = shell_blocks(README.read_text())
    assert len(blocks) >= 3
    assert any(line.startswith("python3 -m venv .venv") and line.endswith("dynsurf demo")
               for line in blocks[0]), "the Quickstart's one command installs and runs the demo"
    assert any(line.startswith("source .venv/bin/activate") for line in blocks[1])


@pytest.mark.slow
def test_readme_runs_top_to_bottom_in_a_new_shell(tmp_path: Path) -> None:
    venv = Path(sys.prefix)
    if not (venv / "bin" / "activate").is_file():
        pytest.skip(f"not running in a virtual environment ({venv} has no bin/activate)")
    script, ran = script_of(shell_blocks(README.read_text()), venv)
    assert any(s.startswith("dynsurf import") for s in ran)
    work = tmp_path / "user"
    work.mkdir()
    (tmp_path / "tour.sh").write_text(script)
    # a new shell: nothing of the venv on PATH (`dynsurf` must come from the activation),
    # the system's directories only; PYTHONPATH kept so a worktree's code is the one tested
    env = {k: v for k, v in os.environ.items()
           if k in ("HOME", "PYTHONPATH", "LANG", "TMPDIR", "XDG_CACHE_HOME")}
    env["PATH"] = "/usr/local/bin:/usr/bin:/bin"
    env["NO_COLOR"] = "1"
    proc = subprocess.run(["bash", "--norc", "--noprofile", str(tmp_path / "tour.sh")],
                          cwd=work, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{proc.stderr[-4000:]}\n{proc.stdout[-2000:]}"
    # what the tour says it makes is there
    for made in ("data/me/dataset.json", "models/me/model.json", "graphs/me/graph.json",
                 "me.character/character.json", "me.rig/rig.json", "me.character/rig",
                 "out.mp4", "steer.mp4", "kick.mp4", "me.glb", "me_rigged.glb",
                 "me_site/index.html"):
        assert (work / made).exists(), made
    assert (work / "me_usd").exists() and any((work / "report").iterdir())
    # the motions are named as the later lines use them (render's script needs them)
    from dynsurf.data.dataset import Dataset

    assert sorted(Dataset.open(work / "data" / "me").motion_names) == ["jump", "run", "walk"]
