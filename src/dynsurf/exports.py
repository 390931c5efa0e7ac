"""The front door's lazy exports (PEP 562): the module `__getattr__` and `__dir__` of a
package `__init__` that names its exports and the modules they live in, so that `import
dynsurf` (or any of its packages) loads no stage until one of those names is used."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def lazy_exports(package: str, homes: Mapping[str, str], names: Sequence[str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """`(__getattr__, __dir__)` for the package `package`: `homes` maps each exported name
    to the module that defines it (imported on first use, the value then cached in the
    package), `names` is the package's `__all__`."""

    def getattr_(name: str) -> Any:
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(home), name)
        setattr(sys.modules[package], name, value)
        return value

    def dir_() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(names))

    return getattr_, dir_
