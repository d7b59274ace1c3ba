"""The optional compiled helper, simulate/_cast.c, for every module that uses it.

The package's install builds it where a C compiler is present (pyproject.toml marks the
extension optional). Without it, or with one built from an older _cast.c that lacks a
function a module needs, that module takes its numpy path, which gives the same numbers.
"""

from __future__ import annotations

from types import ModuleType

try:
    from simulate import _cast
except ImportError:  # pragma: no cover - a build without a C compiler
    _cast = None


def helper(*needs: str) -> ModuleType | None:
    """The compiled helper if it is built and has every function in `needs`, else None."""
    if _cast is None or not all(hasattr(_cast, name) for name in needs):
        return None
    return _cast
