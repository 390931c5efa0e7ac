"""Refresh the `--help` snapshots in docs/cli.md from the CLI itself.

Every `## dynsurf VERB` section's first fenced block is replaced by `dynsurf VERB --help` as
rich prints it 100 columns wide without colour; the prose around the blocks is kept.
Run: `.venv/bin/python scripts/cli_reference.py` (add `--check` to fail when out of date)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"
SECTION = re.compile(r"(^## dynsurf (\w+)\n\n```\n)(.*?)(^```$)", re.S | re.M)


def help_text(verb: str) -> str:
    env = {**os.environ, "COLUMNS": "100", "NO_COLOR": "1", "TERM": "dumb"}
    exe = Path(sys.executable).with_name("dynsurf")  # the console script, for its prog name
    out = subprocess.run([str(exe), verb, "--help"], env=env,
                         capture_output=True, text=True, check=True).stdout
    return "\n".join(line.rstrip() for line in out.splitlines()).strip("\n") + "\n"


def main() -> int:
    text = DOC.read_text()
    new = SECTION.sub(lambda m: m.group(1) + "\n" + help_text(m.group(2)) + "\n" + m.group(4),
                      text)
    if "--check" in sys.argv:
        if new != text:
            print(f"{DOC} is out of date: run scripts/cli_reference.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    print(f"refreshed {len(SECTION.findall(text))} verbs in {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
