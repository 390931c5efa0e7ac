"""Errors that reach the user: each names what is wrong and where."""

from __future__ import annotations

from pathlib import Path


class DynsurfError(Exception):
    """Base class for every error dynsurf reports to a user (the CLI prints it, no traceback)."""


class InputError(DynsurfError):
    """Bad input data; names the file and, where known, the frame at fault."""

    def __init__(self, message: str, *, path: str | Path | None = None, frame: int | None = None):
        self.path = None if path is None else Path(path)
        self.frame = frame
        where = []
        if path is not None:
            where.append(str(path))
        if frame is not None:
            where.append(f"frame {frame}")
        prefix = f"{', '.join(where)}: " if where else ""
        super().__init__(prefix + message)


class FormatError(DynsurfError):
    """A dynsurf artifact on disk (dataset, model, graph, bundle) is missing, corrupt or of
    an incompatible version."""


class TopologyMismatchError(InputError):
    """Two pieces of data that must share one mesh connectivity do not."""
