"""Reading the JSON manifest that heads every dynsurf artifact (dataset, model, graph,
character): one place decides what "not ours", "unreadable" and "wrong version" say."""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from dynsurf import __version__
from dynsurf.errors import FormatError


def read_manifest(
    directory: str | Path,
    filename: str,
    *,
    fmt: str,
    version: int,
    kind: str,
    rebuild: str,
    required: Iterable[str] = (),
) -> dict[str, Any]:
    """`directory/filename` parsed, with its `format` and `version` checked.

    `kind` names the artifact in messages ("dataset", "model", ...); `rebuild` is the command
    that makes a fresh one, suggested when the version is older than this dynsurf reads."""
    directory = Path(directory)
    jpath = directory / filename
    if not jpath.is_file():
        raise FormatError(f"{directory}: not a dynsurf {kind} (no {filename})")
    try:
        d = json.loads(jpath.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise FormatError(f"{jpath}: unreadable ({e})") from e
    if not isinstance(d, dict) or d.get("format") != fmt:
        got = d.get("format") if isinstance(d, dict) else None
        raise FormatError(f"{jpath}: not a dynsurf {kind} (format={got!r})")
    v = d.get("version")
    if v != version:
        by = f" (written by {d['written_by']})" if "written_by" in d else ""
        hint = (
            "upgrade dynsurf to read it"
            if isinstance(v, int) and v > version
            else f"rebuild it with `{rebuild}`"
        )
        raise FormatError(
            f"{jpath}: {kind} format version {v!r}{by} is not supported: this "
            f"dynsurf {__version__} reads version {version}; {hint}"
        )
    for key in required:
        if key not in d:
            raise FormatError(f"{jpath}: malformed {filename} (no {key!r})")
    return d
